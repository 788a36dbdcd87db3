use crate::common::*;
use hopgpu::kernels::elementwise::{self, cpu};

#[test]
fn add_mul_broadcast_and_layer_scaled_residual() {
    let mut rng = Rng::new(1);
    for &rows in AWKWARD {
        for &c in &[1usize, 7, 33, 257] {
            let n = rows * c;
            let a = rng.vec(n, 2.0);
            let b = rng.vec(c, 2.0);
            let full = rng.vec(n, 2.0);
            let s = rng.vec(c, 1.0);
            let (ta, tb, tf, ts) = (
                upload("a", &[rows, c], &a),
                upload("b", &[c], &b),
                upload("f", &[rows, c], &full),
                upload("s", &[c], &s),
            );
            let out = poisoned("out", &[rows, c]);
            let got = run_one(&out, |p, o| {
                let (x, y) = (p.external(&ta), p.external(&tb));
                elementwise::add(p, x, y, o)
            });
            assert_close(&format!("add {rows}x{c}"), &got, &cpu::add(&a, &b), 1e-6);
            let got = run_one(&out, |p, o| {
                let (x, y) = (p.external(&ta), p.external(&tb));
                elementwise::mul(p, x, y, o)
            });
            assert_close(&format!("mul {rows}x{c}"), &got, &cpu::mul(&a, &b), 1e-6);
            let got = run_one(&out, |p, o| {
                let (x, y, z) = (p.external(&ta), p.external(&tf), p.external(&ts));
                elementwise::add_scaled(p, x, y, z, o)
            });
            assert_close(
                &format!("add_scaled {rows}x{c}"),
                &got,
                &cpu::add_scaled(&a, &full, &s),
                1e-6,
            );
        }
    }
}

#[test]
fn a_period_that_does_not_divide_is_an_error() {
    let ta = upload("a", &[3, 5], &[0.0; 15]);
    let tb = upload("bias_of_4", &[4], &[0.0; 4]);
    let out = poisoned("out", &[3, 5]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let (x, y, o) = (plan.external(&ta), plan.external(&tb), plan.external(&out));
    let e = elementwise::add(&mut plan, x, y, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("bias_of_4"), "{e}");
}
