use crate::common::*;
use hopgpu::kernels::softmax::{self, cpu};

#[test]
fn softmax_matches_twin_and_is_stable() {
    let mut rng = Rng::new(4);
    for lanes in [1u32, 8, 256] {
        for &rows in AWKWARD {
            for &cols in &[1usize, 7, 33, 257, 1000] {
                // Large logits: a naive exp would overflow.
                let x: Vec<f32> = rng
                    .vec(rows * cols, 50.0)
                    .iter()
                    .map(|v| v + 80.0)
                    .collect();
                let tx = upload("x", &[rows, cols], &x);
                let out = poisoned("out", &[rows, cols]);
                let got = run_one(&out, |p, o| {
                    let xv = p.external(&tx);
                    softmax::softmax_with_lanes(p, xv, 0.7, o, lanes)
                });
                assert_close(
                    &format!("softmax {rows}x{cols}"),
                    &got,
                    &cpu::softmax(&x, cols, 0.7),
                    1e-5,
                );
            }
        }
    }
}
