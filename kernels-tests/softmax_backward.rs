//! Softmax backward: the twin against central differences (f64) of softmax, the kernel
//! against the twin at awkward sizes, outputs poisoned with NaN.

use crate::common::*;
use hopgpu::kernels::softmax;
use hopgpu::kernels::softmax_backward::{self as sb, cpu};
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// Softmax of `scale · x` by rows, from its definition in f64.
fn softmax_f64(x: &[f64], cols: usize, scale: f64) -> Vec<f64> {
    let mut out = Vec::new();
    for row in x.chunks_exact(cols) {
        let m = row
            .iter()
            .map(|v| v * scale)
            .fold(f64::NEG_INFINITY, f64::max);
        let e: Vec<f64> = row.iter().map(|v| (v * scale - m).exp()).collect();
        let z: f64 = e.iter().sum();
        out.extend(e.iter().map(|v| v / z));
    }
    out
}

fn rel64(got: &[f64], want: &[f64]) -> f64 {
    let num: f64 = got.iter().zip(want).map(|(a, b)| (a - b).powi(2)).sum();
    let den: f64 = want.iter().map(|b| b * b).sum();
    if got.len() != want.len() || got.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    (num / den).sqrt()
}

#[test]
fn softmax_backward_twin_matches_central_differences() {
    let mut rng = Rng::new(1411);
    for &(rows, cols, scale) in &[(1usize, 2usize, 1.0f32), (3, 7, 0.7), (4, 33, 2.5)] {
        let x = rng.vec(rows * cols, 2.0);
        let w = f64s(&rng.vec(rows * cols, 1.0));
        let fwd = softmax_f64(&f64s(&x), cols, scale as f64);
        let twin = f64s(&softmax::cpu::softmax(&x, cols, scale));
        assert!(rel64(&fwd, &twin) < 1e-6, "f64 forward ≠ forward twin");
        let x = f64s(&x);
        let got = cpu::softmax_backward(&fwd, &w, cols, scale as f64);
        let loss = |p: &[f64]| -> f64 {
            softmax_f64(p, cols, scale as f64)
                .iter()
                .zip(&w)
                .map(|(a, b)| a * b)
                .sum()
        };
        let mut p = x.clone();
        let num: Vec<f64> = (0..p.len())
            .map(|i| {
                let h = 1e-5;
                let v = p[i];
                p[i] = v + h;
                let up = loss(&p);
                p[i] = v - h;
                let down = loss(&p);
                p[i] = v;
                (up - down) / (2.0 * h)
            })
            .collect();
        let e = rel64(&got, &num);
        eprintln!("softmax_backward FD {rows}x{cols} scale {scale}: {e:.1e}");
        assert!(e <= 1e-6, "{rows}x{cols}: {e:.3e}");
    }
}

#[test]
fn softmax_backward_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1412);
    let mut worst = 0.0f64;
    for lanes in [1u32, 8, 256] {
        for &rows in AWKWARD {
            for &cols in &[1usize, 7, 33, 257, 1000] {
                let scale = 0.7;
                let x = rng.vec(rows * cols, 4.0);
                let y = softmax::cpu::softmax(&x, cols, scale);
                let dy = rng.vec(rows * cols, 1.0);
                let (ty, tdy) = (
                    upload("y", &[rows, cols], &y),
                    upload("dy", &[rows, cols], &dy),
                );
                let out = poisoned("dx", &[rows, cols]);
                let got = run_one(&out, |p, o| {
                    let (yv, dv) = (p.external(&ty), p.external(&tdy));
                    sb::softmax_backward_with_lanes(p, yv, dv, scale, o, lanes)
                });
                let want = f32s(&cpu::softmax_backward(
                    &f64s(&y),
                    &f64s(&dy),
                    cols,
                    scale as f64,
                ));
                worst = worst.max(rel_err(&got, &want));
                assert_close(
                    &format!("softmax_backward {rows}x{cols} lanes {lanes}"),
                    &got,
                    &want,
                    1e-5,
                );
            }
        }
    }
    eprintln!("softmax_backward GPU vs twin, worst {worst:.1e}");
}

#[test]
fn softmax_backward_bad_shapes_name_the_tensor() {
    let gp = gpu();
    let y = upload("probs", &[3, 4], &[0.25; 12]);
    let dy = upload("short_dy", &[3, 3], &[0.0; 9]);
    let dx = poisoned("dx", &[3, 4]);
    let mut plan = PlanBuilder::new(gp);
    let (yv, dv, o) = (plan.external(&y), plan.external(&dy), plan.external(&dx));
    let e = sb::softmax_backward(&mut plan, yv, dv, 1.0, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("short_dy"), "{e}");
    let dx_bad = poisoned("long_dx", &[13]);
    let dy = upload("dy", &[3, 4], &[0.0; 12]);
    let mut plan = PlanBuilder::new(gp);
    let (yv, dv, o) = (
        plan.external(&y),
        plan.external(&dy),
        plan.external(&dx_bad),
    );
    let e = sb::softmax_backward(&mut plan, yv, dv, 1.0, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("long_dx"), "{e}");
}
