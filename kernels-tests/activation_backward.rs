//! Backward of the activations and of layer-scale: the twins against central differences of
//! the forward twin (`activation::cpu::apply`, f64), the GPU against the twins at awkward sizes
//! (and past llvmpipe's loop limit for dγ's row reduction), and bad shapes as errors.

use crate::common::*;
use hopgpu::kernels::activation::cpu::apply;
use hopgpu::kernels::activation_backward::{self as ab, cpu, Activation};
use hopgpu::kernels::linear_backward::GradMode;
use hopgpu::PlanBuilder;

const ACTS: [Activation; 3] = [Activation::Gelu, Activation::Relu, Activation::Silu];

/// Central difference of `f` at `v`.
fn cd(f: impl Fn(f64) -> f64, v: f64) -> f64 {
    let eps = 1e-5;
    (f(v + eps) - f(v - eps)) / (2.0 * eps)
}

#[test]
fn twins_match_central_differences() {
    let mut rng = Rng::new(1411);
    // Keep ReLU's inputs away from its kink at 0 (the differences straddle it within 1e-5).
    let x: Vec<f32> = rng
        .vec(400, 6.0)
        .into_iter()
        .map(|v| if v.abs() < 1e-3 { 0.5 } else { v })
        .collect();
    let dy = rng.vec(400, 1.0);
    for act in ACTS {
        let twin = cpu::activation_backward(act, &x, &dy);
        let fd: Vec<f32> = x
            .iter()
            .zip(&dy)
            .map(|(&v, &d)| (d as f64 * cd(|t| apply(act, t), v as f64)) as f32)
            .collect();
        let e = rel_err(&twin, &fd);
        eprintln!("{act:?} backward twin vs central differences: {e:.2e}");
        assert!(e <= 1e-6, "{act:?}: {e:.3e}");
    }
    // SwiGLU: L = Σ dy · silu(gate) · up over [rows, 2h].
    let (rows, h) = (5usize, 7usize);
    let xs = rng.vec(rows * 2 * h, 4.0);
    let dys = rng.vec(rows * h, 1.0);
    let twin = cpu::swiglu_backward(&xs, &dys, h);
    let loss = |x: &[f64]| -> f64 {
        (0..rows * h)
            .map(|i| {
                let (r, j) = (i / h, i % h);
                dys[i] as f64 * apply(Activation::Silu, x[r * 2 * h + j]) * x[r * 2 * h + h + j]
            })
            .sum()
    };
    let x64: Vec<f64> = xs.iter().map(|&v| v as f64).collect();
    let fd: Vec<f32> = (0..xs.len())
        .map(|i| {
            let f = |t: f64| {
                let mut xp = x64.clone();
                xp[i] = t;
                loss(&xp)
            };
            cd(f, x64[i]) as f32
        })
        .collect();
    let e = rel_err(&twin, &fd);
    eprintln!("SwiGLU backward twin vs central differences: {e:.2e}");
    assert!(e <= 1e-6, "SwiGLU: {e:.3e}");
    // Layer-scale: L = Σ dy ⊙ γ ⊙ x over [rows, C].
    let c = 6usize;
    let (xl, gl, dl) = (
        rng.vec(rows * c, 2.0),
        rng.vec(c, 1.0),
        rng.vec(rows * c, 1.0),
    );
    let (dx, dg) = cpu::layer_scale_backward(&xl, &gl, &dl, None);
    let loss = |x: &[f64], g: &[f64]| -> f64 {
        (0..rows * c).map(|i| dl[i] as f64 * g[i % c] * x[i]).sum()
    };
    let (x64, g64): (Vec<f64>, Vec<f64>) = (
        xl.iter().map(|&v| v as f64).collect(),
        gl.iter().map(|&v| v as f64).collect(),
    );
    let fdx: Vec<f32> = (0..xl.len())
        .map(|i| {
            let f = |t: f64| {
                let mut xp = x64.clone();
                xp[i] = t;
                loss(&xp, &g64)
            };
            cd(f, x64[i]) as f32
        })
        .collect();
    let fdg: Vec<f32> = (0..c)
        .map(|i| {
            let f = |t: f64| {
                let mut gp = g64.clone();
                gp[i] = t;
                loss(&x64, &gp)
            };
            cd(f, g64[i]) as f32
        })
        .collect();
    for (what, twin, fd) in [("dx", dx, fdx), ("dγ", dg, fdg)] {
        let e = rel_err(&twin, &fd);
        eprintln!("layer-scale {what} twin vs central differences: {e:.2e}");
        assert!(e <= 1e-6, "layer-scale {what}: {e:.3e}");
    }
}

#[test]
fn elementwise_backward_matches_twin() {
    let mut rng = Rng::new(1412);
    for &n in &[1usize, 7, 33, 257, 70_001] {
        let mut x = rng.vec(n, 6.0);
        if n > 2 {
            x[1] = 0.0; // ReLU's kink: torch's gradient is 0 there
        }
        let dy = rng.vec(n, 1.0);
        let (tx, tdy) = (upload("x", &[n], &x), upload("dy", &[n], &dy));
        let dx = poisoned("dx", &[n]);
        for act in ACTS {
            let got = run_one(&dx, |p, o| {
                let (xv, dyv) = (p.external(&tx), p.external(&tdy));
                ab::activation_backward(p, act, xv, dyv, o)
            });
            let want = cpu::activation_backward(act, &x, &dy);
            let e = rel_err(&got, &want);
            assert!(e <= 1e-5, "{act:?} n={n}: {e:.3e}");
            if n == 70_001 {
                eprintln!("{act:?} backward n={n}: GPU vs twin {e:.2e}");
            }
        }
    }
}

#[test]
fn swiglu_backward_matches_twin() {
    let mut rng = Rng::new(1413);
    for &rows in AWKWARD {
        for &h in &[1usize, 7, 33] {
            let x = rng.vec(rows * 2 * h, 4.0);
            let dy = rng.vec(rows * h, 1.0);
            let (tx, tdy) = (
                upload("x", &[rows, 2 * h], &x),
                upload("dy", &[rows, h], &dy),
            );
            let dx = poisoned("dx", &[rows, 2 * h]);
            let got = run_one(&dx, |p, o| {
                let (xv, dyv) = (p.external(&tx), p.external(&tdy));
                ab::swiglu_backward(p, xv, dyv, o)
            });
            assert_close(
                &format!("swiglu backward {rows}x{h}"),
                &got,
                &cpu::swiglu_backward(&x, &dy, h),
                1e-5,
            );
        }
    }
}

fn layer_scale_case(rng: &mut Rng, rows: usize, c: usize, mode: GradMode, splits: Option<usize>) {
    let (x, gamma, dy) = (
        rng.vec(rows * c, 2.0),
        rng.vec(c, 1.0),
        rng.vec(rows * c, 1.0),
    );
    let prev = rng.vec(c, 1.0);
    let (tx, tg, tdy) = (
        upload("x", &[rows, c], &x),
        upload("gamma", &[c], &gamma),
        upload("dy", &[rows, c], &dy),
    );
    let dx = poisoned("dx", &[rows, c]);
    let dg = match mode {
        GradMode::Write => poisoned("dgamma", &[c]),
        GradMode::Accumulate => upload("dgamma", &[c], &prev),
    };
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let (xv, gv, dyv) = (plan.external(&tx), plan.external(&tg), plan.external(&tdy));
    let (dxv, dgv) = (plan.external(&dx), plan.external(&dg));
    match splits {
        None => ab::layer_scale_backward(&mut plan, xv, gv, dyv, Some(dxv), Some(dgv), mode),
        Some(s) => ab::layer_scale_grad_split(&mut plan, xv, gv, dyv, dgv, mode, s),
    }
    .unwrap();
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    let acc = mode == GradMode::Accumulate;
    let (want_dx, want_dg) = cpu::layer_scale_backward(&x, &gamma, &dy, acc.then_some(&prev[..]));
    let what = format!("layer-scale {rows}x{c} {mode:?} splits={splits:?}");
    if splits.is_none() {
        assert_close(
            &format!("{what} dx"),
            &g.download(&dx).unwrap(),
            &want_dx,
            1e-5,
        );
    }
    let got = g.download(&dg).unwrap();
    let e = rel_err(&got, &want_dg);
    assert!(e <= 1e-4, "{what} dγ: {e:.3e}");
    if rows >= 70_000 {
        eprintln!("{what}: dγ GPU vs twin {e:.2e}");
    }
}

#[test]
fn layer_scale_backward_matches_twin() {
    let mut rng = Rng::new(1414);
    for &rows in AWKWARD {
        for &c in &[1usize, 7, 33] {
            for mode in [GradMode::Write, GradMode::Accumulate] {
                layer_scale_case(&mut rng, rows, c, mode, None);
            }
        }
    }
    for &s in &[2usize, 7, 257] {
        layer_scale_case(&mut rng, 257, 7, GradMode::Accumulate, Some(s));
    }
    // Past llvmpipe's 65,535 loop iterations.
    for mode in [GradMode::Write, GradMode::Accumulate] {
        layer_scale_case(&mut rng, 70_000, 3, mode, None);
        layer_scale_case(&mut rng, 70_000, 3, mode, Some(5));
    }
}

#[test]
fn bad_shapes_are_errors_naming_the_tensor() {
    let g = gpu();
    let t = |name: &str, shape: &[usize]| {
        let n: usize = shape.iter().product();
        g.upload(name, shape, &vec![0.0; n]).unwrap()
    };
    let (x, dy_short, dx) = (t("x", &[4, 6]), t("dy_short", &[4, 5]), t("dx", &[4, 6]));
    let odd = t("x_odd", &[4, 5]);
    let swi_dy = t("dy_swiglu", &[4, 4]);
    let swi_dx = t("dx_small", &[4, 3]);
    let dy3 = t("dy3", &[4, 3]);
    let gamma_bad = t("gamma_bad", &[5]);
    let dy = t("dy", &[4, 6]);
    let dg_bad = t("dgamma_bad", &[7]);
    let gamma = t("gamma", &[6]);
    type Rec<'a> = Box<dyn Fn(&mut PlanBuilder) -> hopgpu::Result<()> + 'a>;
    let cases: Vec<(&str, Rec)> = vec![
        (
            "dy_short",
            Box::new(|p| {
                let (a, b, c) = (p.external(&x), p.external(&dy_short), p.external(&dx));
                ab::activation_backward(p, Activation::Gelu, a, b, c)
            }),
        ),
        (
            "x_odd",
            Box::new(|p| {
                let (a, b, c) = (p.external(&odd), p.external(&swi_dy), p.external(&dx));
                ab::swiglu_backward(p, a, b, c)
            }),
        ),
        (
            "dy_swiglu",
            Box::new(|p| {
                let (a, b, c) = (p.external(&x), p.external(&swi_dy), p.external(&dx));
                ab::swiglu_backward(p, a, b, c)
            }),
        ),
        (
            "dx_small",
            Box::new(|p| {
                let (a, b, c) = (p.external(&x), p.external(&dy3), p.external(&swi_dx));
                ab::swiglu_backward(p, a, b, c)
            }),
        ),
        (
            "gamma_bad",
            Box::new(|p| {
                let (a, gv, d) = (p.external(&x), p.external(&gamma_bad), p.external(&dy));
                ab::layer_scale_backward(p, a, gv, d, None, None, GradMode::Write)
            }),
        ),
        (
            "dgamma_bad",
            Box::new(|p| {
                let (a, gv, d) = (p.external(&x), p.external(&gamma), p.external(&dy));
                let dg = p.external(&dg_bad);
                ab::layer_scale_backward(p, a, gv, d, None, Some(dg), GradMode::Write)
            }),
        ),
    ];
    for (name, record) in cases {
        let mut plan = PlanBuilder::new(g);
        let e = record(&mut plan).expect_err(name).to_string();
        assert!(e.contains(name), "error does not name `{name}`: {e}");
    }
}
