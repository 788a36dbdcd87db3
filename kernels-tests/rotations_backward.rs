use crate::common::*;
use hopgpu::kernels::rotations::cpu::rot6d_to_matrix;
use hopgpu::kernels::rotations_backward::{self, cpu};
use hopgpu::PlanBuilder;

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// ⟨g, R(d)⟩ — a loss whose ∂L/∂R is g.
fn loss(d: &[f64; 6], g: &[f64; 9]) -> f64 {
    rot6d_to_matrix(*d).iter().zip(g).map(|(a, b)| a * b).sum()
}

/// Central differences at steps h and h/2, Richardson-extrapolated (error O(h⁴)).
fn central(d: [f64; 6], g: &[f64; 9], h: f64) -> [f64; 6] {
    let at = |k: usize, h: f64| {
        let (mut a, mut b) = (d, d);
        a[k] += h;
        b[k] -= h;
        (loss(&a, g) - loss(&b, g)) / (2.0 * h)
    };
    std::array::from_fn(|k| (4.0 * at(k, h / 2.0) - at(k, h)) / 3.0)
}

/// ‖a2 − (b1·a2) b1‖, the scale of the near-parallel cases.
fn perp_norm(d: &[f64; 6]) -> f64 {
    let n1 = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let dot = (d[0] * d[3] + d[1] * d[4] + d[2] * d[5]) / n1;
    (0..3)
        .map(|i| (d[3 + i] - dot * d[i] / n1).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn max_rel(fd: &[f64; 6], an: &[f64; 6]) -> f64 {
    let n = fd.iter().map(|x| x * x).sum::<f64>().sqrt();
    let e = fd
        .iter()
        .zip(an)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    e / n.max(1e-300)
}

#[test]
fn twin_matches_central_differences() {
    let mut rng = Rng::new(1400);
    let mut worst = [0.0f64; 2];
    for trial in 0..200 {
        let g: [f64; 9] = std::array::from_fn(|_| rng.uniform() as f64);
        let mut d: [f64; 6] = std::array::from_fn(|_| rng.uniform() as f64 * 2.0);
        // Every fourth: a2 nearly parallel to a1 (orthogonal part 1e-3 of ‖a2‖), where the
        // third derivative ∝ 1/‖u‖³ asks for a smaller step.
        let near = trial % 4 == 3;
        if near {
            let k = rng.uniform() as f64 * 3.0;
            let e: [f64; 3] = std::array::from_fn(|_| rng.uniform() as f64 * 1e-3);
            for i in 0..3 {
                d[3 + i] = k * d[i] + e[i];
            }
        }
        let an = cpu::rot6d_to_matrix_backward(d, g);
        // The forward's own rounding (≈ 1e-16 / ‖u‖ in R) over the step, against the
        // truncation error (∝ (h / ‖u‖)⁴ after extrapolation): a step proportional to ‖u‖.
        let h = 1e-4 * perp_norm(&d).min(1.0);
        let e = max_rel(&central(d, &g, h), &an);
        worst[near as usize] = worst[near as usize].max(e);
        assert!(e <= 1e-6, "trial {trial} d6 {d:?}: relative error {e:.2e}");
    }
    eprintln!(
        "rot6d backward twin vs central differences: worst {:.2e}, near-parallel {:.2e}",
        worst[0], worst[1]
    );
    // The clamped region ‖a1‖ < 1e-12, where the forward is a1 / 1e-12 (steps stay inside it).
    let g: [f64; 9] = std::array::from_fn(|k| 0.3 - 0.1 * k as f64);
    let d = [3e-13, -2e-13, 1e-13, 0.4, 0.9, -0.2];
    let e = max_rel(&central(d, &g, 1e-16), &cpu::rot6d_to_matrix_backward(d, g));
    assert!(e <= 1e-6, "clamped a1: relative error {e:.2e}");
}

fn gpu_backward(d6: &[f32], g: &[f32]) -> Vec<f32> {
    let n = d6.len() / 6;
    let (td, tg) = (upload("d6", &[n, 6], d6), upload("grad_rot", &[n, 3, 3], g));
    let out = poisoned("grad_d6", &[n, 6]);
    run_one(&out, |p, o| {
        let (a, b) = (p.external(&td), p.external(&tg));
        rotations_backward::rot6d_to_matrix_backward(p, a, b, o)
    })
}

fn twin(d6: &[f32], g: &[f32]) -> Vec<f32> {
    d6.chunks_exact(6)
        .zip(g.chunks_exact(9))
        .flat_map(|(d, g)| {
            cpu::rot6d_to_matrix_backward(f64s(d).try_into().unwrap(), f64s(g).try_into().unwrap())
        })
        .map(|x| x as f32)
        .collect()
}

#[test]
fn gpu_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(1401);
    for &n in AWKWARD.iter().chain(&[4099usize]) {
        let d6 = rng.vec(6 * n, 2.0);
        let g = rng.vec(9 * n, 1.0);
        let got = gpu_backward(&d6, &g);
        assert_close(&format!("rot6d backward N={n}"), &got, &twin(&d6, &g), 1e-5);
    }
}

#[test]
fn gpu_degenerate_inputs_are_finite_and_match_forward_conventions() {
    // Row 0: a1 = 0 exactly (forward: b1 = 0, clamped); row 1: a2 = 2 a1 exactly (parallel);
    // row 2: a2 = 0; row 3: orthogonal part 5e-2 of ‖a2‖ (near-parallel, well inside f32).
    let d6 = [
        0.0, 0.0, 0.0, 0.4, 0.9, -0.2, //
        1.0, 2.0, 3.0, 2.0, 4.0, 6.0, //
        0.5, -0.7, 0.1, 0.0, 0.0, 0.0, //
        1.0, 2.0, 3.0, 2.05, 4.0, 6.0,
    ];
    let mut rng = Rng::new(1402);
    let g = rng.vec(9 * 4, 1.0);
    let got = gpu_backward(&d6, &g);
    assert!(got.iter().all(|x| x.is_finite()), "{got:?}");
    let want = twin(&d6, &g);
    // a1 = 0 and a2 = 0 are exact in f32 too: the twin's values.
    assert_close("rot6d backward, a1 = 0", &got[0..6], &want[0..6], 1e-5);
    assert_close("rot6d backward, a2 = 0", &got[12..18], &want[12..18], 1e-5);
    // Near-parallel: f32 cancellation in a2 − (b1·a2) b1 costs digits (∝ 1 / ‖u‖).
    assert_close(
        "rot6d backward, near-parallel",
        &got[18..24],
        &want[18..24],
        1e-4,
    );
}

#[test]
fn bad_shapes_name_the_tensor() {
    let g = gpu();
    let d = upload("my_d6", &[4, 5], &[0.0; 20]);
    let r = upload("my_grad_rot", &[4, 9], &[0.0; 36]);
    let o = upload("my_grad_d6", &[4, 6], &[0.0; 24]);
    let mut plan = PlanBuilder::new(g);
    let (vd, vr, vo) = (plan.external(&d), plan.external(&r), plan.external(&o));
    let e = rotations_backward::rot6d_to_matrix_backward(&mut plan, vd, vr, vo).unwrap_err();
    assert!(e.to_string().contains("my_d6"), "{e}");
    let d = upload("d6_ok", &[4, 6], &[0.0; 24]);
    let r = upload("my_grad_rot", &[3, 9], &[0.0; 27]);
    let mut plan = PlanBuilder::new(g);
    let (vd, vr, vo) = (plan.external(&d), plan.external(&r), plan.external(&o));
    let e = rotations_backward::rot6d_to_matrix_backward(&mut plan, vd, vr, vo).unwrap_err();
    assert!(e.to_string().contains("my_grad_rot"), "{e}");
}
