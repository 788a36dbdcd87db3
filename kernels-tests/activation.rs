use crate::common::*;
use hopgpu::kernels::activation::{self, cpu, Activation};

#[test]
fn cpu_erf_matches_known_values() {
    // Reference values of erf from tables (Abramowitz & Stegun 7.1), to 1e-12.
    for (x, want) in [
        (0.0, 0.0),
        (0.5, 0.520_499_877_813_0),
        (1.0, 0.842_700_792_949_7),
        (2.0, 0.995_322_265_018_95),
        (3.5, 0.999_999_256_901_6),
        (-1.0, -0.842_700_792_949_7),
    ] {
        assert!(
            (cpu::erf(x) - want).abs() < 1e-12,
            "erf({x}) = {} want {want}",
            cpu::erf(x)
        );
    }
}

#[test]
fn gelu_relu_silu_match_twin() {
    let mut rng = Rng::new(2);
    for &n in &[1usize, 7, 33, 257, 70_001] {
        let x = rng.vec(n, 6.0);
        let tx = upload("x", &[n], &x);
        let out = poisoned("out", &[n]);
        for act in [Activation::Gelu, Activation::Relu, Activation::Silu] {
            let got = run_one(&out, |p, o| {
                let xv = p.external(&tx);
                activation::activation(p, act, xv, o)
            });
            assert_close(
                &format!("{act:?} n={n}"),
                &got,
                &cpu::activation(act, &x),
                1e-5,
            );
        }
    }
}

#[test]
fn swiglu_gates_first_half_with_second() {
    let mut rng = Rng::new(3);
    for &rows in AWKWARD {
        for &h in &[1usize, 7, 33] {
            let x = rng.vec(rows * 2 * h, 4.0);
            let tx = upload("x", &[rows, 2 * h], &x);
            let out = poisoned("out", &[rows, h]);
            let got = run_one(&out, |p, o| {
                let xv = p.external(&tx);
                activation::swiglu(p, xv, o)
            });
            assert_close(
                &format!("swiglu {rows}x{h}"),
                &got,
                &cpu::swiglu(&x, h),
                1e-5,
            );
        }
    }
}

#[test]
fn unknown_activation_name_is_an_error() {
    assert!(Activation::from_name("tanh")
        .unwrap_err()
        .to_string()
        .contains("tanh"));
    assert_eq!(Activation::from_name("gelu").unwrap(), Activation::Gelu);
}
