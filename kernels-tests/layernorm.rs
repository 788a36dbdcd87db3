use crate::common::*;
use hopgpu::kernels::layernorm::{self, cpu};

#[test]
fn layernorm_matches_twin_with_offset_rows() {
    let mut rng = Rng::new(5);
    for lanes in [1u32, 8, 256] {
        for &rows in AWKWARD {
            for &c in &[1usize, 7, 33, 257, 1536] {
                // A large common offset tests that the variance is computed around the mean.
                let x: Vec<f32> = rng.vec(rows * c, 3.0).iter().map(|v| v + 100.0).collect();
                let g = rng.vec(c, 1.0);
                let b = rng.vec(c, 1.0);
                let (tx, tg, tb) = (
                    upload("x", &[rows, c], &x),
                    upload("g", &[c], &g),
                    upload("b", &[c], &b),
                );
                let out = poisoned("out", &[rows, c]);
                let got = run_one(&out, |p, o| {
                    let (xv, gv, bv) = (p.external(&tx), p.external(&tg), p.external(&tb));
                    layernorm::layernorm_with_lanes(p, xv, gv, bv, 1e-5, o, lanes)
                });
                assert_close(
                    &format!("layernorm {rows}x{c} lanes {lanes}"),
                    &got,
                    &cpu::layernorm(&x, &g, &b, 1e-5),
                    1e-4,
                );
            }
        }
    }
}
