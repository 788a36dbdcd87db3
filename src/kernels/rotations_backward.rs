//! Backward of [`rotations::rot6d_to_matrix`](super::rotations::rot6d_to_matrix): ∂L/∂d6 from
//! ∂L/∂R through PyTorch3D's Gram–Schmidt (rows convention).
//!
//! Degenerate inputs: the forward normalises by `max(‖x‖, 1e-12)` (torch's `F.normalize`), so a
//! zero `a1`, or an `a2` parallel to `a1`, gives zero rows instead of NaN; there the forward is
//! `x / 1e-12` and the backward is its exact derivative (`g / 1e-12`, what torch's autograd
//! gives too). Near-parallel inputs give large but finite gradients, ∝ 1 / ‖a2 − (b1·a2) b1‖.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/rotations_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/rotations_backward.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "rotations_backward",
    source: SOURCE,
    entry: "rot6d_to_matrix_backward",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
    ],
};

/// `d6` [N, 6] (the forward's input) and `grad_rot` [N, 3, 3] = ∂L/∂R (row-major) →
/// `grad_d6` [N, 6] = ∂L/∂d6 (overwritten).
pub fn rot6d_to_matrix_backward(
    plan: &mut PlanBuilder,
    d6: Value,
    grad_rot: Value,
    grad_d6: Value,
) -> Result<()> {
    check_f32(plan, d6, "6D rotations")?;
    let n_in = numel(plan, d6);
    if n_in == 0 || n_in % 6 != 0 {
        return Err(Error::shape(
            format!(
                "6D rotations `{}` of rot6d_to_matrix_backward",
                plan.name(d6)
            ),
            "[N ≥ 1, 6]",
            format!("{:?}", plan.shape(d6)),
        ));
    }
    let n = n_in / 6;
    check_f32(plan, grad_rot, "∂L/∂R")?;
    check_numel(plan, grad_rot, "∂L/∂R [N, 3, 3]", n * 9)?;
    check_f32(plan, grad_d6, "∂L/∂d6")?;
    check_numel(plan, grad_d6, "∂L/∂d6 [N, 6]", n * 6)?;
    let g = grid(plan, n, 64)?;
    plan.dispatch(
        &SPEC,
        &[],
        &words(&[check_u32("rotations", n)?, 0, 0, 0]),
        &[grad_d6, d6, grad_rot],
        g,
    )
}

/// CPU twin (f64).
pub mod cpu {
    type V = [f64; 3];
    const EPS: f64 = 1e-12;

    fn dot(a: V, b: V) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }
    fn cross(a: V, b: V) -> V {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }
    fn axpy(a: V, s: f64, b: V) -> V {
        [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
    }
    fn scale(a: V, s: f64) -> V {
        [a[0] * s, a[1] * s, a[2] * s]
    }
    /// Backward of y = x / max(‖x‖, ε) with y given.
    fn normalize_back(n: f64, y: V, g: V) -> V {
        if n > EPS {
            scale(axpy(g, -dot(y, g), y), 1.0 / n)
        } else {
            scale(g, 1.0 / EPS)
        }
    }

    /// ∂L/∂d6 of one rotation from ∂L/∂R (row-major) — the adjoint of
    /// [`rot6d_to_matrix`](crate::kernels::rotations::cpu::rot6d_to_matrix).
    pub fn rot6d_to_matrix_backward(d: [f64; 6], g: [f64; 9]) -> [f64; 6] {
        let a1: V = [d[0], d[1], d[2]];
        let a2: V = [d[3], d[4], d[5]];
        let n1 = dot(a1, a1).sqrt();
        let b1 = scale(a1, 1.0 / n1.max(EPS));
        let u = axpy(a2, -dot(b1, a2), b1);
        let n2 = dot(u, u).sqrt();
        let b2 = scale(u, 1.0 / n2.max(EPS));
        let row = |k: usize| [g[3 * k], g[3 * k + 1], g[3 * k + 2]];
        let (g1, g2, g3) = (row(0), row(1), row(2));
        let gb1 = axpy(g1, 1.0, cross(b2, g3));
        let gb2 = axpy(g2, 1.0, cross(g3, b1));
        let gu = normalize_back(n2, b2, gb2);
        let ga2 = axpy(gu, -dot(b1, gu), b1);
        let gb1 = axpy(axpy(gb1, -dot(b1, a2), gu), -dot(b1, gu), a2);
        let ga1 = normalize_back(n1, b1, gb1);
        [ga1[0], ga1[1], ga1[2], ga2[0], ga2[1], ga2[2]]
    }
}
