//! LayerNorm backward: the twin against central differences (f64) of LayerNorm, the kernels
//! against the twin at awkward sizes (and past 65,535 rows), outputs poisoned with NaN.

use crate::common::*;
use hopgpu::kernels::layernorm;
use hopgpu::kernels::layernorm_backward::{self as lb, cpu};
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// LayerNorm written out from its definition in f64 (torch: biased variance, eps in the root).
fn layernorm_f64(x: &[f64], g: &[f64], b: &[f64], eps: f64) -> Vec<f64> {
    let c = g.len();
    let mut out = Vec::new();
    for row in x.chunks_exact(c) {
        let m = row.iter().sum::<f64>() / c as f64;
        let v = row.iter().map(|a| (a - m) * (a - m)).sum::<f64>() / c as f64;
        for i in 0..c {
            out.push((row[i] - m) / (v + eps).sqrt() * g[i] + b[i]);
        }
    }
    out
}

fn rel64(got: &[f64], want: &[f64]) -> f64 {
    assert_eq!(got.len(), want.len());
    let num: f64 = got.iter().zip(want).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = want.iter().map(|b| b * b).sum();
    if got.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    (num / den).sqrt()
}

/// ∂(Σ w ⊙ f(p)) / ∂p by central differences.
fn central(p: &[f64], f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    let mut p = p.to_vec();
    (0..p.len())
        .map(|i| {
            let h = 1e-5 * p[i].abs().max(1.0);
            let v = p[i];
            p[i] = v + h;
            let up = f(&p);
            p[i] = v - h;
            let down = f(&p);
            p[i] = v;
            (up - down) / (2.0 * h)
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[test]
fn layernorm_backward_twin_matches_central_differences() {
    let mut rng = Rng::new(1401);
    for &(rows, c) in &[(1usize, 2usize), (3, 7), (5, 33)] {
        let x: Vec<f32> = rng.vec(rows * c, 2.0).iter().map(|v| v + 3.0).collect();
        let (g, b) = (rng.vec(c, 1.5), rng.vec(c, 1.0));
        let w = f64s(&rng.vec(rows * c, 1.0));
        let eps = 1e-3f32;
        // The f64 forward used below is the forward twin's function.
        let fwd = layernorm_f64(&f64s(&x), &f64s(&g), &f64s(&b), eps as f64);
        let twin = f64s(&layernorm::cpu::layernorm(&x, &g, &b, eps));
        assert!(rel64(&fwd, &twin) < 1e-6, "f64 forward ≠ forward twin");
        let (x, g, b, e) = (f64s(&x), f64s(&g), f64s(&b), eps as f64);
        let (dx, dg, db) = cpu::layernorm_backward(&x, &g, e, &w);
        let nx = central(&x, |p| dot(&w, &layernorm_f64(p, &g, &b, e)));
        let ng = central(&g, |p| dot(&w, &layernorm_f64(&x, p, &b, e)));
        let nb = central(&b, |p| dot(&w, &layernorm_f64(&x, &g, p, e)));
        let errs = [rel64(&dx, &nx), rel64(&dg, &ng), rel64(&db, &nb)];
        eprintln!(
            "layernorm_backward FD {rows}x{c}: dx {:.1e} dγ {:.1e} dβ {:.1e}",
            errs[0], errs[1], errs[2]
        );
        for (e, what) in errs.iter().zip(["dx", "dγ", "dβ"]) {
            assert!(*e <= 1e-6, "{rows}x{c} {what}: {e:.3e}");
        }
    }
}

/// Runs the GPU backward; returns (dx, dγ, dβ).
fn gpu_backward(
    rows: usize,
    c: usize,
    x: &[f32],
    g: &[f32],
    dy: &[f32],
    eps: f32,
    lanes: u32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let gp = gpu();
    let ins = [
        upload("x", &[rows, c], x),
        upload("gamma", &[c], g),
        upload("dy", &[rows, c], dy),
    ];
    let outs = [
        poisoned("dx", &[rows, c]),
        poisoned("dgamma", &[c]),
        poisoned("dbeta", &[c]),
    ];
    let mut plan = PlanBuilder::new(gp);
    let i: Vec<_> = ins.iter().map(|t| plan.external(t)).collect();
    let o: Vec<_> = outs.iter().map(|t| plan.external(t)).collect();
    lb::layernorm_backward_with_lanes(&mut plan, i[0], i[1], eps, i[2], o[0], o[1], o[2], lanes)
        .expect("record");
    plan.build().expect("build").run(gp).expect("run");
    let d = |t| gp.download(t).expect("download");
    (d(&outs[0]), d(&outs[1]), d(&outs[2]))
}

fn check(rng: &mut Rng, rows: usize, c: usize, lanes: u32, offset: f32, worst: &mut [f64; 3]) {
    let x: Vec<f32> = rng.vec(rows * c, 3.0).iter().map(|v| v + offset).collect();
    let g = rng.vec(c, 1.0);
    let dy = rng.vec(rows * c, 1.0);
    let eps = 1e-5;
    let (dx, dg, db) = gpu_backward(rows, c, &x, &g, &dy, eps, lanes);
    let (wx, wg, wb) = cpu::layernorm_backward(&f64s(&x), &f64s(&g), eps as f64, &f64s(&dy));
    let what = format!("layernorm_backward {rows}x{c} lanes {lanes}");
    let errs = [
        rel_err(&dx, &f32s(&wx)),
        rel_err(&dg, &f32s(&wg)),
        rel_err(&db, &f32s(&wb)),
    ];
    for (w, e) in worst.iter_mut().zip(errs) {
        *w = w.max(e);
    }
    assert_close(&format!("{what} dx"), &dx, &f32s(&wx), 1e-5);
    assert_close(&format!("{what} dγ"), &dg, &f32s(&wg), 1e-4);
    assert_close(&format!("{what} dβ"), &db, &f32s(&wb), 1e-4);
}

#[test]
fn layernorm_backward_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1402);
    let mut worst = [0.0f64; 3];
    for lanes in [1u32, 8, 256] {
        for &rows in AWKWARD.iter().chain(&[1025usize, 2049]) {
            for &c in &[1usize, 7, 33, 257] {
                if rows * c > 300_000 {
                    continue;
                }
                check(&mut rng, rows, c, lanes, 10.0, &mut worst);
            }
        }
    }
    check(&mut rng, 3, 1536, 1, 10.0, &mut worst);
    check(&mut rng, 3, 1536, 256, 10.0, &mut worst);
    eprintln!(
        "layernorm_backward GPU vs twin, worst: dx {:.1e} dγ {:.1e} dβ {:.1e}",
        worst[0], worst[1], worst[2]
    );
}

#[test]
fn layernorm_backward_past_the_loop_limit() {
    // 70,000 rows: the column sums run over more rows than one lavapipe loop may. No offset
    // here: with three columns, rows of nearly equal values make dx ill-conditioned in f32
    // (measured 5e-5 with an offset of 10, 7e-6 without).
    let mut rng = Rng::new(1403);
    let mut worst = [0.0f64; 3];
    for &c in &[1usize, 3] {
        check(&mut rng, 70_000, c, 1, 0.0, &mut worst);
    }
    check(&mut rng, 70_000, 3, 64, 0.0, &mut worst);
    eprintln!(
        "layernorm_backward R = 70000, worst: dx {:.1e} dγ {:.1e} dβ {:.1e}",
        worst[0], worst[1], worst[2]
    );
}

#[test]
fn layernorm_backward_is_deterministic() {
    let mut rng = Rng::new(1404);
    let (rows, c) = (3000, 5);
    let x = rng.vec(rows * c, 1.0);
    let g = rng.vec(c, 1.0);
    let dy = rng.vec(rows * c, 1.0);
    let a = gpu_backward(rows, c, &x, &g, &dy, 1e-5, 1);
    let b = gpu_backward(rows, c, &x, &g, &dy, 1e-5, 1);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.1), bits(&b.1));
    assert_eq!(bits(&a.2), bits(&b.2));
    assert_eq!(bits(&a.0), bits(&b.0));
}

#[test]
fn layernorm_backward_bad_shapes_name_the_tensor() {
    let gp = gpu();
    let x = upload("the_x", &[4, 6], &[0.0; 24]);
    let g5 = upload("short_gamma", &[5], &[0.0; 5]);
    let g6 = upload("gamma", &[6], &[0.0; 6]);
    let dy_bad = upload("bad_dy", &[4, 5], &[0.0; 20]);
    let dy = upload("dy", &[4, 6], &[0.0; 24]);
    let dx = poisoned("dx", &[4, 6]);
    let db_bad = poisoned("bad_dbeta", &[4]);
    let db = poisoned("dbeta", &[6]);
    let dg = poisoned("dgamma", &[6]);
    let cases: [(&_, &_, &_, &_, &str); 3] = [
        (&g5, &dy, &dg, &db, "short_gamma"),
        (&g6, &dy_bad, &dg, &db, "bad_dy"),
        (&g6, &dy, &dg, &db_bad, "bad_dbeta"),
    ];
    for (g, d, dgv, dbv, name) in cases {
        let mut plan = PlanBuilder::new(gp);
        let v: Vec<_> = [&x, g, d, &dx, dgv, dbv]
            .iter()
            .map(|t| plan.external(t))
            .collect();
        let e = lb::layernorm_backward(&mut plan, v[0], v[1], 1e-5, v[2], v[3], v[4], v[5])
            .unwrap_err()
            .to_string();
        assert!(e.contains(name), "{e}");
    }
}
