//! MANO parameters of a posed 778-vertex hand mesh — a hand given only as a mesh (a WiLoR PLY
//! without its pickle, another tool's output) — so that EC-fit's stage 3, which refines MANO
//! parameters, can run on it.
//!
//! Minimises the mean squared vertex distance ‖MANO(θ, β, R, t) − V‖² on the CPU in f64 (778
//! vertices and 61 numbers: small next to a fit, and run once before it): a Kabsch alignment
//! of the rest hand starts the global orientation and translation; then rounds of Adam on
//! orientation, the 45 pose angles and translation (gradient from [`backward_cpu`]) alternate
//! with an exact least-squares step on β — with the pose fixed, the posed vertices are affine
//! in β (blend shapes and joints are linear in it, the skinning rotations do not depend on
//! it), so ten forward passes give the map and a 10 × 10 solve its optimum.

use super::mano::{backward_cpu, forward_cpu_f64, HandPose};
use super::model::{ManoModel, NUM_VERTS};
use crate::error::{Error, Result};
use crate::fit::ManoParams;
use crate::kernels::rotations::cpu as rot;

/// The result of [`fit_mano_to_mesh`].
#[derive(Clone, Debug)]
pub struct MeshFit {
    /// The parameters (axis-angle, flat hand mean; translation in the mesh's frame, metres).
    pub params: ManoParams,
    /// Root-mean-square vertex distance of the fitted hand to the mesh, metres.
    pub rms_m: f64,
    /// Largest vertex distance, metres.
    pub max_m: f64,
}

/// Adam rounds, steps per round, and the learning rates (radians, metres).
const ROUNDS: usize = 6;
const STEPS: usize = 150;
const LR_ANGLE: f64 = 0.02;
const LR_TRANSL: f64 = 0.002;
/// Ridge on β (per squared unit): keeps the solve defined when a mesh says nothing of a shape
/// direction, without pulling a hand that does.
const BETA_RIDGE: f64 = 1e-8;

fn posed(m: &ManoModel, betas: &[f64], x: &[f64; 51]) -> Vec<f64> {
    forward_cpu_f64(
        m,
        HandPose::AxisAngle,
        true,
        betas,
        &x[0..3],
        &x[3..48],
        [x[48], x[49], x[50]],
    )
    .vertices
}

fn mean3(v: &[f64]) -> [f64; 3] {
    let n = (v.len() / 3) as f64;
    let mut c = [0.0; 3];
    for q in v.chunks_exact(3) {
        for k in 0..3 {
            c[k] += q[k] / n;
        }
    }
    c
}

/// The rotation R (row-major) minimising Σ‖R(a − ā) − (b − b̄)‖² (Kabsch, by the polar
/// decomposition of the cross-covariance through Newton's iteration).
fn kabsch(a: &[f64], b: &[f64]) -> [f64; 9] {
    let (ca, cb) = (mean3(a), mean3(b));
    // H = Σ (b − b̄)(a − ā)ᵀ; R = polar(H).
    let mut h = [0.0f64; 9];
    for (p, q) in a.chunks_exact(3).zip(b.chunks_exact(3)) {
        for i in 0..3 {
            for j in 0..3 {
                h[i * 3 + j] += (q[i] - cb[i]) * (p[j] - ca[j]);
            }
        }
    }
    let mut r = h;
    for _ in 0..100 {
        let Some(inv_t) = inverse3(&transpose3(&r)) else {
            break;
        };
        let next: [f64; 9] = std::array::from_fn(|k| 0.5 * (r[k] + inv_t[k]));
        let diff: f64 = next.iter().zip(&r).map(|(a, b)| (a - b).abs()).sum();
        r = next;
        if diff < 1e-14 {
            break;
        }
    }
    if det3(&r) < 0.0 {
        // A reflection is no hand's orientation: start from the identity instead.
        return [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    }
    r
}

fn transpose3(m: &[f64; 9]) -> [f64; 9] {
    std::array::from_fn(|k| m[(k % 3) * 3 + k / 3])
}

fn det3(m: &[f64; 9]) -> f64 {
    m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
        + m[2] * (m[3] * m[7] - m[4] * m[6])
}

fn inverse3(m: &[f64; 9]) -> Option<[f64; 9]> {
    let d = det3(m);
    if d.abs() < 1e-300 || !d.is_finite() {
        return None;
    }
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        m[r0 * 3 + c0] * m[r1 * 3 + c1] - m[r0 * 3 + c1] * m[r1 * 3 + c0]
    };
    // inverse = adjugate / det, adjugate = cofactor matrix transposed.
    Some(std::array::from_fn(|k| c(k % 3, k / 3) / d))
}

/// Solves the symmetric positive-definite `a` [n × n] x = `b` by Cholesky; `None` if `a` is
/// not positive definite.
fn solve_spd(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = (0..j).map(|k| l[i * n + k] * l[j * n + k]).sum();
            if i == j {
                let d = a[i * n + i] - s;
                if d <= 0.0 || !d.is_finite() {
                    return None;
                }
                l[i * n + i] = d.sqrt();
            } else {
                l[i * n + j] = (a[i * n + j] - s) / l[j * n + j];
            }
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        y[i] = (b[i] - (0..i).map(|k| l[i * n + k] * y[k]).sum::<f64>()) / l[i * n + i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        x[i] = (y[i] - (i + 1..n).map(|k| l[k * n + i] * x[k]).sum::<f64>()) / l[i * n + i];
    }
    Some(x)
}

/// The β minimising ‖MANO(θ, β) − V‖² for the pose in `x` (exact: the map is affine in β).
fn best_betas(m: &ManoModel, x: &[f64; 51], target: &[f64], nb: usize) -> Option<Vec<f64>> {
    let zero = vec![0.0; nb];
    let v0 = posed(m, &zero, x);
    let cols: Vec<Vec<f64>> = (0..nb)
        .map(|k| {
            let mut e = zero.clone();
            e[k] = 1.0;
            let vk = posed(m, &e, x);
            vk.iter().zip(&v0).map(|(a, b)| a - b).collect()
        })
        .collect();
    let mut ata = vec![0.0; nb * nb];
    let mut atb = vec![0.0; nb];
    for i in 0..nb {
        for j in 0..nb {
            ata[i * nb + j] = cols[i].iter().zip(&cols[j]).map(|(a, b)| a * b).sum();
        }
        ata[i * nb + i] += BETA_RIDGE;
        atb[i] = cols[i]
            .iter()
            .zip(target.iter().zip(&v0))
            .map(|(a, (t, v))| a * (t - v))
            .sum();
    }
    solve_spd(&ata, &atb, nb)
}

/// MANO parameters of `model` whose hand matches the posed mesh `vertices` [778 × 3]
/// (module docs). Errors on a mesh that is not 778 finite vertices.
pub fn fit_mano_to_mesh(model: &ManoModel, vertices: &[f32]) -> Result<MeshFit> {
    if vertices.len() != NUM_VERTS * 3 {
        return Err(Error::shape(
            "hand mesh",
            format!("[{NUM_VERTS}, 3]"),
            format!("{} values", vertices.len()),
        ));
    }
    if let Some(i) = vertices.iter().position(|v| !v.is_finite()) {
        return Err(Error::Invalid(format!(
            "hand mesh: vertex {} has a non-finite coordinate",
            i / 3
        )));
    }
    let target: Vec<f64> = vertices.iter().map(|&v| v as f64).collect();
    let nb = model.shapedirs.len() / (NUM_VERTS * 3);
    let mut betas = vec![0.0; nb];
    let mut x = [0.0f64; 51];
    // Orientation by Kabsch of the flat rest hand, then translation by the centroids.
    let rest = posed(model, &betas, &x);
    let r = kabsch(&rest, &target);
    let aa = rot::matrix_to_axis_angle(r);
    x[..3].copy_from_slice(&aa);
    let turned = posed(model, &betas, &x);
    let (ct, cm) = (mean3(&turned), mean3(&target));
    for k in 0..3 {
        x[48 + k] = cm[k] - ct[k];
    }
    let n = NUM_VERTS as f64;
    let (mut m1, mut m2) = ([0.0f64; 51], [0.0f64; 51]);
    let mut t = 0;
    for round in 0..ROUNDS {
        for _ in 0..STEPS {
            let v = posed(model, &betas, &x);
            let g_v: Vec<f64> = v
                .iter()
                .zip(&target)
                .map(|(a, b)| 2.0 * (a - b) / n)
                .collect();
            let g = backward_cpu(
                model,
                HandPose::AxisAngle,
                true,
                &betas,
                &x[0..3],
                &x[3..48],
                [x[48], x[49], x[50]],
                &g_v,
                None,
            )?;
            let grad: Vec<f64> = g
                .global_orient
                .iter()
                .chain(&g.hand_pose)
                .chain(&g.transl)
                .copied()
                .collect();
            t += 1;
            let (b1, b2) = (0.9f64, 0.999f64);
            for k in 0..51 {
                m1[k] = b1 * m1[k] + (1.0 - b1) * grad[k];
                m2[k] = b2 * m2[k] + (1.0 - b2) * grad[k] * grad[k];
                let mh = m1[k] / (1.0 - b1.powi(t));
                let vh = m2[k] / (1.0 - b2.powi(t));
                let lr = if k >= 48 { LR_TRANSL } else { LR_ANGLE };
                x[k] -= lr * mh / (vh.sqrt() + 1e-12);
            }
        }
        // The last round refines the pose for the last β.
        if round + 1 < ROUNDS {
            if let Some(b) = best_betas(model, &x, &target, nb) {
                betas = b;
            }
        }
    }
    let v = posed(model, &betas, &x);
    let d: Vec<f64> = v
        .chunks_exact(3)
        .zip(target.chunks_exact(3))
        .map(|(a, b)| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .collect();
    let rms_m = (d.iter().map(|x| x * x).sum::<f64>() / n).sqrt();
    let max_m = d.iter().copied().fold(0.0, f64::max);
    if !rms_m.is_finite() {
        return Err(Error::Invalid(
            "fitting MANO to the hand mesh diverged (non-finite parameters)".into(),
        ));
    }
    let f32s = |v: &[f64]| v.iter().map(|&a| a as f32).collect::<Vec<f32>>();
    Ok(MeshFit {
        params: ManoParams {
            global_orient: f32s(&x[0..3]),
            hand_pose: f32s(&x[3..48]),
            betas: f32s(&betas),
            transl: f32s(&x[48..51]),
            flat_hand_mean: true,
        },
        rms_m,
        max_m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::{synthetic_hand, Side};

    #[test]
    fn a_mano_mesh_gives_back_parameters_that_rebuild_it() {
        let m = synthetic_hand(Side::Left);
        let nb = m.shapedirs.len() / (NUM_VERTS * 3);
        let betas: Vec<f64> = (0..nb).map(|k| 0.8 * ((k as f64 * 1.7).sin())).collect();
        let mut x = [0.0f64; 51];
        x[..3].copy_from_slice(&[0.4, -1.1, 0.3]);
        for k in 0..45 {
            x[3 + k] = 0.25 * ((k as f64 * 0.9).cos());
        }
        x[48..].copy_from_slice(&[0.05, -0.02, 0.6]);
        let target: Vec<f32> = posed(&m, &betas, &x).iter().map(|&v| v as f32).collect();
        let fit = fit_mano_to_mesh(&m, &target).unwrap();
        assert!(
            fit.rms_m < 1e-3 && fit.max_m < 3e-3,
            "rms {} max {}",
            fit.rms_m,
            fit.max_m
        );
        // The shape carries part of the match (the stand-in's shape directions are not all
        // separable from the pose, so β itself is not compared): without it the hand is far.
        let mut y = [0.0f64; 51];
        for (k, v) in fit
            .params
            .global_orient
            .iter()
            .chain(&fit.params.hand_pose)
            .chain(&fit.params.transl)
            .enumerate()
        {
            y[k] = *v as f64;
        }
        let flat = posed(&m, &vec![0.0; nb], &y);
        let rms0 = (flat
            .iter()
            .zip(&target)
            .map(|(a, b)| (a - *b as f64).powi(2))
            .sum::<f64>()
            / NUM_VERTS as f64)
            .sqrt();
        assert!(
            rms0 > 5.0 * fit.rms_m,
            "shape unused: {rms0} vs {}",
            fit.rms_m
        );
    }

    #[test]
    fn a_mesh_that_is_no_mano_hand_is_an_error() {
        let m = synthetic_hand(Side::Right);
        let e = fit_mano_to_mesh(&m, &[0.0; 777 * 3])
            .unwrap_err()
            .to_string();
        assert!(e.contains("778"), "{e}");
        let mut v = vec![0.1f32; 778 * 3];
        v[40] = f32::NAN;
        let e = fit_mano_to_mesh(&m, &v).unwrap_err().to_string();
        assert!(e.contains("vertex 13"), "{e}");
    }
}
