//! Linear's backward: the twin against central differences of the f64 forward (itself checked
//! against `linear::cpu::linear`), the GPU against the twin at awkward sizes in both gradient
//! modes, with f16/bf16 weights for dx, past llvmpipe's 65,535-iteration loop limit for the row
//! reductions, with forced row splits, run to run bit for bit, and bad shapes as errors.

use crate::common::*;
use hopgpu::gpu::{bf16_to_f32, f16_to_f32, f32_to_bf16, f32_to_f16, DType, Tensor};
use hopgpu::kernels::linear;
use hopgpu::kernels::linear_backward::{self as lb, cpu, GradMode, LinearGrads};
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

#[test]
fn twin_matches_central_differences() {
    let mut rng = Rng::new(1401);
    let (m, n, k) = (5usize, 4usize, 3usize);
    let x = rng.vec(m * k, 1.0);
    let w = rng.vec(n * k, 1.0);
    let b = rng.vec(n, 1.0);
    let g = rng.vec(m * n, 1.0);
    // The f64 forward is the forward twin before rounding.
    let y64 = cpu::forward_f64(&f64s(&x), &f64s(&w), Some(&f64s(&b)), k);
    let y32 = linear::cpu::linear(&x, &w, Some(&b), k);
    let y64_32: Vec<f32> = y64.iter().map(|&v| v as f32).collect();
    assert_close("forward f64 vs forward twin", &y64_32, &y32, 1e-7);
    // L = Σ g ⊙ y(x, W, b).
    let loss = |x: &[f64], w: &[f64], b: &[f64]| -> f64 {
        cpu::forward_f64(x, w, Some(b), k)
            .iter()
            .zip(&g)
            .map(|(y, &g)| y * g as f64)
            .sum()
    };
    let (x0, w0, b0) = (f64s(&x), f64s(&w), f64s(&b));
    let eps = 1e-3;
    let fd = |which: usize, len: usize| -> Vec<f32> {
        (0..len)
            .map(|i| {
                let (mut xp, mut wp, mut bp) = (x0.clone(), w0.clone(), b0.clone());
                let (mut xm, mut wm, mut bm) = (x0.clone(), w0.clone(), b0.clone());
                match which {
                    0 => {
                        xp[i] += eps;
                        xm[i] -= eps
                    }
                    1 => {
                        wp[i] += eps;
                        wm[i] -= eps
                    }
                    _ => {
                        bp[i] += eps;
                        bm[i] -= eps
                    }
                }
                ((loss(&xp, &wp, &bp) - loss(&xm, &wm, &bm)) / (2.0 * eps)) as f32
            })
            .collect()
    };
    let checks = [
        ("dx", cpu::input_grad(&g, &w, n), fd(0, m * k)),
        ("dW", cpu::weight_grad(&g, &x, n, k, None), fd(1, n * k)),
        ("db", cpu::bias_grad(&g, n, None), fd(2, n)),
    ];
    for (what, twin, fd) in checks {
        let e = rel_err(&twin, &fd);
        eprintln!("linear backward twin {what} vs central differences: {e:.2e}");
        assert!(e <= 1e-6, "{what}: twin vs central differences {e:.3e}");
    }
    // Accumulation adds the previous contents.
    let prev = rng.vec(n, 1.0);
    let acc = cpu::bias_grad(&g, n, Some(&prev));
    let sum: Vec<f32> = cpu::bias_grad(&g, n, None)
        .iter()
        .zip(&prev)
        .map(|(a, b)| a + b)
        .collect();
    assert_close("bias_grad accumulate", &acc, &sum, 1e-6);
}

fn half_weights(w: &[f32], n: usize, k: usize, dtype: DType) -> (Tensor, Vec<f32>) {
    if dtype == DType::F32 {
        return (upload("w", &[n, k], w), w.to_vec());
    }
    let halves: Vec<u16> = w
        .iter()
        .map(|&v| {
            if dtype == DType::F16 {
                f32_to_f16(v)
            } else {
                f32_to_bf16(v)
            }
        })
        .collect();
    let bytes: Vec<u8> = halves.iter().flat_map(|h| h.to_le_bytes()).collect();
    let dec = halves
        .iter()
        .map(|&h| {
            if dtype == DType::F16 {
                f16_to_f32(h)
            } else {
                bf16_to_f32(h)
            }
        })
        .collect();
    (
        gpu().upload_raw("w half", &[n, k], dtype, &bytes).unwrap(),
        dec,
    )
}

/// Runs the full backward and returns (dx, dW, db).
#[allow(clippy::too_many_arguments)]
fn run_backward(
    tx: &Tensor,
    tw: &Tensor,
    tdy: &Tensor,
    dx: &Tensor,
    dw: &Tensor,
    db: &Tensor,
    mode: GradMode,
    splits: Option<usize>,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let g = gpu();
    let mut plan = PlanBuilder::new(g);
    let (x, w, dy) = (plan.external(tx), plan.external(tw), plan.external(tdy));
    let (dxv, dwv, dbv) = (plan.external(dx), plan.external(dw), plan.external(db));
    match splits {
        None => lb::linear_backward(
            &mut plan,
            x,
            w,
            dy,
            LinearGrads {
                dx: Some(dxv),
                dw: Some(dwv),
                db: Some(dbv),
            },
            mode,
        )
        .unwrap(),
        Some(s) => {
            lb::linear_backward_input(&mut plan, dy, w, dxv).unwrap();
            lb::linear_backward_weight_split(&mut plan, dy, x, dwv, mode, s).unwrap();
            lb::linear_backward_bias_split(&mut plan, dy, dbv, mode, s).unwrap();
        }
    }
    let plan = plan.build().unwrap();
    plan.run(g).unwrap();
    (
        g.download(dx).unwrap(),
        g.download(dw).unwrap(),
        g.download(db).unwrap(),
    )
}

#[allow(clippy::too_many_arguments)]
fn check_case(
    rng: &mut Rng,
    m: usize,
    n: usize,
    k: usize,
    dtype: DType,
    mode: GradMode,
    splits: Option<usize>,
    tol_reduce: f64,
) {
    let x = rng.vec(m * k, 1.0);
    let w = rng.vec(n * k, 1.0);
    let dy = rng.vec(m * n, 1.0);
    let (tw, wf) = half_weights(&w, n, k, dtype);
    let (tx, tdy) = (upload("x", &[m, k], &x), upload("dy", &[m, n], &dy));
    let dx = poisoned("dx", &[m, k]);
    let (prev_w, prev_b) = (rng.vec(n * k, 1.0), rng.vec(n, 1.0));
    let (dw, db) = match mode {
        GradMode::Write => (poisoned("dW", &[n, k]), poisoned("db", &[n])),
        GradMode::Accumulate => (upload("dW", &[n, k], &prev_w), upload("db", &[n], &prev_b)),
    };
    let (gx, gw, gb) = run_backward(&tx, &tw, &tdy, &dx, &dw, &db, mode, splits);
    let acc = mode == GradMode::Accumulate;
    let what = format!("{m}x{n}x{k} {dtype:?} {mode:?} splits={splits:?}");
    let want_w = cpu::weight_grad(&dy, &x, n, k, acc.then_some(&prev_w[..]));
    let want_b = cpu::bias_grad(&dy, n, acc.then_some(&prev_b[..]));
    if m >= 70_000 {
        eprintln!(
            "{what}: dW {:.2e}, db {:.2e}",
            rel_err(&gw, &want_w),
            rel_err(&gb, &want_b)
        );
    }
    assert_close(
        &format!("dx {what}"),
        &gx,
        &cpu::input_grad(&dy, &wf, n),
        1e-5,
    );
    assert_close(&format!("dW {what}"), &gw, &want_w, tol_reduce);
    assert_close(&format!("db {what}"), &gb, &want_b, tol_reduce);
}

#[test]
fn gpu_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1402);
    for &m in AWKWARD {
        for &(n, k) in &[(1usize, 1usize), (7, 33), (33, 7), (65, 40)] {
            for mode in [GradMode::Write, GradMode::Accumulate] {
                check_case(&mut rng, m, n, k, DType::F32, mode, None, 1e-5);
            }
        }
    }
}

#[test]
fn half_weights_and_forced_splits_match_twin() {
    let mut rng = Rng::new(1403);
    for dtype in [DType::F16, DType::BF16] {
        // Odd K: the last half of a row shares its word with the next row.
        check_case(&mut rng, 33, 7, 33, dtype, GradMode::Write, None, 1e-5);
    }
    for &s in &[2usize, 7, 257, 1000] {
        for mode in [GradMode::Write, GradMode::Accumulate] {
            check_case(&mut rng, 257, 33, 7, DType::F32, mode, Some(s), 1e-5);
        }
    }
}

#[test]
fn row_reductions_go_past_the_loop_limit() {
    // 70,000 rows: past llvmpipe's 65,535 iterations, whatever split the adapter picks; also
    // one split per 16,384 rows (the most one invocation takes).
    let mut rng = Rng::new(1404);
    for splits in [None, Some(70_000usize.div_ceil(lb::MAX_CHUNK))] {
        for mode in [GradMode::Write, GradMode::Accumulate] {
            check_case(&mut rng, 70_000, 3, 5, DType::F32, mode, splits, 1e-4);
        }
    }
}

#[test]
fn results_are_identical_run_to_run() {
    let mut rng = Rng::new(1405);
    let (m, n, k) = (20_000usize, 9usize, 13usize);
    let (x, w, dy) = (
        rng.vec(m * k, 1.0),
        rng.vec(n * k, 1.0),
        rng.vec(m * n, 1.0),
    );
    let (tx, tw, tdy) = (
        upload("x", &[m, k], &x),
        upload("w", &[n, k], &w),
        upload("dy", &[m, n], &dy),
    );
    let run = || {
        let (dx, dw, db) = (
            poisoned("dx", &[m, k]),
            poisoned("dW", &[n, k]),
            poisoned("db", &[n]),
        );
        run_backward(&tx, &tw, &tdy, &dx, &dw, &db, GradMode::Write, Some(5))
    };
    let (a, b) = (run(), run());
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.0), bits(&b.0), "dx");
    assert_eq!(bits(&a.1), bits(&b.1), "dW");
    assert_eq!(bits(&a.2), bits(&b.2), "db");
    assert!(a.1.iter().all(|v| v.is_finite()) && a.2.iter().all(|v| v.is_finite()));
}

#[test]
fn zero_rows_give_zero_gradients() {
    let (n, k) = (3usize, 4usize);
    let (tx, tw, tdy) = (
        upload("x", &[0, k], &[]),
        upload("w", &[n, k], &[0.5; 12]),
        upload("dy", &[0, n], &[]),
    );
    let (dx, dw, db) = (
        poisoned("dx", &[0, k]),
        poisoned("dW", &[n, k]),
        poisoned("db", &[n]),
    );
    let (_, gw, gb) = run_backward(&tx, &tw, &tdy, &dx, &dw, &db, GradMode::Write, None);
    assert_eq!(gw, vec![0.0; n * k]);
    assert_eq!(gb, vec![0.0; n]);
}

#[test]
fn bad_shapes_are_errors_naming_the_tensor() {
    let g = gpu();
    let t = |name: &str, shape: &[usize]| {
        let n: usize = shape.iter().product();
        g.upload(name, shape, &vec![0.0; n]).unwrap()
    };
    let (x, w, dy) = (t("x", &[4, 3]), t("w", &[5, 3]), t("dy", &[4, 5]));
    let bad_w = t("w_bad", &[6, 3]);
    let bad_x = t("x_bad", &[5, 3]);
    let bad_dw = t("dW_bad", &[3, 5]);
    let bad_db = t("db_bad", &[4]);
    let bad_dx = t("dx_bad", &[4, 5]);
    type Rec<'a> = Box<dyn Fn(&mut PlanBuilder) -> hopgpu::Result<()> + 'a>;
    let cases: Vec<(&str, Rec)> = vec![
        (
            "w_bad",
            Box::new(|p: &mut PlanBuilder| {
                let (dyv, wv, dx) = (p.external(&dy), p.external(&bad_w), p.external(&x));
                lb::linear_backward_input(p, dyv, wv, dx)
            }),
        ),
        (
            "x_bad",
            Box::new(|p: &mut PlanBuilder| {
                let (dyv, xv, dw) = (p.external(&dy), p.external(&bad_x), p.external(&w));
                lb::linear_backward_weight(p, dyv, xv, dw, GradMode::Write)
            }),
        ),
        (
            "dW_bad",
            Box::new(|p: &mut PlanBuilder| {
                let (dyv, xv, dw) = (p.external(&dy), p.external(&x), p.external(&bad_dw));
                lb::linear_backward_weight(p, dyv, xv, dw, GradMode::Write)
            }),
        ),
        (
            "db_bad",
            Box::new(|p: &mut PlanBuilder| {
                let (dyv, db) = (p.external(&dy), p.external(&bad_db));
                lb::linear_backward_bias(p, dyv, db, GradMode::Accumulate)
            }),
        ),
        (
            "dx_bad",
            Box::new(|p: &mut PlanBuilder| {
                let (dyv, wv, dx) = (p.external(&dy), p.external(&w), p.external(&bad_dx));
                lb::linear_backward_input(p, dyv, wv, dx)
            }),
        ),
        (
            "x_bad",
            Box::new(|p: &mut PlanBuilder| {
                let (xv, wv, dyv) = (p.external(&bad_x), p.external(&w), p.external(&dy));
                lb::linear_backward(p, xv, wv, dyv, LinearGrads::default(), GradMode::Write)
            }),
        ),
    ];
    for (name, record) in cases {
        let mut plan = PlanBuilder::new(g);
        let e = record(&mut plan).expect_err(name).to_string();
        assert!(e.contains(name), "error does not name `{name}`: {e}");
    }
    // Too few splits for 70,000 rows (more than 16,384 rows per invocation).
    let (bx, bdy, bdw) = (
        t("x", &[70_000, 1]),
        t("dy", &[70_000, 1]),
        t("dW", &[1, 1]),
    );
    let mut plan = PlanBuilder::new(g);
    let (xv, dyv, dwv) = (plan.external(&bx), plan.external(&bdy), plan.external(&bdw));
    let e = lb::linear_backward_weight_split(&mut plan, dyv, xv, dwv, GradMode::Write, 2)
        .unwrap_err()
        .to_string();
    assert!(e.contains("16384"), "{e}");
}
