//! EC-fit's occlusion-aware mask loss on the GPU: soft IoU of the object's silhouette (minus the
//! hand mask, clamped at 0) against the target mask, both outside the occluder, plus λ times the
//! distance between the two masks' centroids (pixels); and its gradient with respect to α.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::Result;
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/mask_loss.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/mask_loss.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const SUMS: KernelSpec = KernelSpec {
    family: "mask_loss",
    source: SOURCE,
    entry: "mask_sums",
    bindings: &[U, W, X, R, R, R, R],
};
const GRAD: KernelSpec = KernelSpec {
    family: "mask_loss",
    source: SOURCE,
    entry: "mask_grad",
    bindings: &[U, W, W, R, R, R, R, R],
};

/// `alpha`, `target`, `hand`, `occluder` [H, W] → `g_alpha` [H, W] = ∂(L_iou + λ L_c)/∂α and
/// `losses` [2] = (L_iou, L_c). Two dispatches; no readback.
#[allow(clippy::too_many_arguments)]
pub fn mask_loss(
    plan: &mut PlanBuilder,
    width: usize,
    height: usize,
    lambda: f32,
    alpha: Value,
    target: Value,
    hand: Value,
    occluder: Value,
    g_alpha: Value,
    losses: Value,
) -> Result<()> {
    let n = width * height;
    for (v, role) in [
        (alpha, "silhouette"),
        (target, "target mask"),
        (hand, "hand mask"),
        (occluder, "occluder mask"),
        (g_alpha, "∂L/∂α"),
    ] {
        check_f32(plan, v, role)?;
        check_numel(plan, v, role, n)?;
    }
    check_numel(plan, losses, "mask losses", 2)?;
    let p = words(&[
        check_u32("width", width)?,
        check_u32("height", height)?,
        lambda.to_bits(),
        0,
    ]);
    let sums = plan.temp("mask_loss.sums", &[8])?;
    plan.dispatch(
        &SUMS,
        &[],
        &p,
        &[sums, alpha, target, hand, occluder],
        [1, 1, 1],
    )?;
    let g = grid(plan, n, 64)?;
    plan.dispatch(
        &GRAD,
        &[],
        &p,
        &[g_alpha, losses, alpha, target, hand, occluder, sums],
        g,
    )
}

/// CPU twin (f64): (L_iou, L_c, ∂(L_iou + λ L_c)/∂α).
pub mod cpu {
    /// See the module docs; masks are [H × W] row-major.
    pub fn mask_loss(
        width: usize,
        lambda: f64,
        alpha: &[f64],
        target: &[f32],
        hand: &[f32],
        occ: &[f32],
    ) -> (f64, f64, Vec<f64>) {
        let n = alpha.len();
        let a: Vec<f64> = (0..n)
            .map(|i| (alpha[i] - hand[i] as f64).max(0.0) * (1.0 - occ[i] as f64))
            .collect();
        let b: Vec<f64> = (0..n)
            .map(|i| target[i] as f64 * (1.0 - occ[i] as f64))
            .collect();
        let pos = |i: usize| [(i % width) as f64 + 0.5, (i / width) as f64 + 0.5];
        let inter: f64 = (0..n).map(|i| a[i] * b[i]).sum();
        let uni: f64 = (0..n)
            .map(|i| a[i] + b[i] - a[i] * b[i])
            .sum::<f64>()
            .max(1e-12);
        let (sa, sb) = (
            a.iter().sum::<f64>().max(1e-12),
            b.iter().sum::<f64>().max(1e-12),
        );
        let ca = [
            (0..n).map(|i| a[i] * pos(i)[0]).sum::<f64>() / sa,
            (0..n).map(|i| a[i] * pos(i)[1]).sum::<f64>() / sa,
        ];
        let cb = [
            (0..n).map(|i| b[i] * pos(i)[0]).sum::<f64>() / sb,
            (0..n).map(|i| b[i] * pos(i)[1]).sum::<f64>() / sb,
        ];
        let dc = [ca[0] - cb[0], ca[1] - cb[1]];
        let dist = (dc[0] * dc[0] + dc[1] * dc[1]).sqrt();
        let grad = (0..n)
            .map(|i| {
                if alpha[i] - (hand[i] as f64) <= 0.0 {
                    return 0.0;
                }
                let mut g = -(b[i] * uni - inter * (1.0 - b[i])) / (uni * uni);
                if dist > 0.0 {
                    let x = pos(i);
                    g += lambda * (dc[0] / dist * (x[0] - ca[0]) + dc[1] / dist * (x[1] - ca[1]))
                        / sa;
                }
                g * (1.0 - occ[i] as f64)
            })
            .collect();
        (1.0 - inter / uni, dist, grad)
    }
}
