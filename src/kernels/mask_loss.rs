//! EC-fit's occlusion-aware mask loss on the GPU: soft IoU of the object's silhouette (minus the
//! hand mask, clamped at 0) against the target mask, both outside the occluder, plus λ times the
//! distance between the two masks' centroids (pixels); and its gradient with respect to α.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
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
/// `losses` \[2\] = (L_iou, L_c). Two dispatches; no readback.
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
    let shape = MaskShape {
        batch: 1,
        width,
        height,
    };
    let masks = Masks {
        target,
        hand,
        occluder,
    };
    let weights = MaskWeights {
        iou: 1.0,
        centroid: lambda,
    };
    mask_loss_batch(plan, shape, weights, alpha, masks, g_alpha, losses, (2, 0))
}

/// Batch and image size of [`mask_loss_batch`].
#[derive(Clone, Copy, Debug)]
pub struct MaskShape {
    /// Silhouettes B.
    pub batch: usize,
    /// Image width W in pixels.
    pub width: usize,
    /// Image height H in pixels.
    pub height: usize,
}

/// The target masks [H, W], shared by every silhouette of the batch (values in [0, 1]).
#[derive(Clone, Copy, Debug)]
pub struct Masks {
    /// The mask the silhouette should match.
    pub target: Value,
    /// Subtracted from the silhouette (clamped at 0): zeros when rendering the hand itself.
    pub hand: Value,
    /// Pixels excluded from both masks.
    pub occluder: Value,
}

/// Weights of the two terms in the gradient.
#[derive(Clone, Copy, Debug)]
pub struct MaskWeights {
    /// Of L_iou.
    pub iou: f32,
    /// λ, of L_c (pixels).
    pub centroid: f32,
}

/// `alpha` [B, H, W] → `g_alpha` [B, H, W] = ∂(w L_iou + λ L_c)/∂α and, per silhouette b, the
/// unweighted (L_iou, L_c) at `losses`[b · stride + slot] and [… + 1] (`at` = (stride, slot)).
/// Two dispatches; no readback.
#[allow(clippy::too_many_arguments)]
pub fn mask_loss_batch(
    plan: &mut PlanBuilder,
    shape: MaskShape,
    weights: MaskWeights,
    alpha: Value,
    masks: Masks,
    g_alpha: Value,
    losses: Value,
    at: (usize, usize),
) -> Result<()> {
    let MaskShape {
        batch,
        width,
        height,
    } = shape;
    let n = width * height;
    for (v, role, count) in [
        (alpha, "silhouette", batch * n),
        (masks.target, "target mask", n),
        (masks.hand, "hand mask", n),
        (masks.occluder, "occluder mask", n),
        (g_alpha, "∂L/∂α", batch * n),
    ] {
        check_f32(plan, v, role)?;
        check_numel(plan, v, role, count)?;
    }
    let (stride, slot) = at;
    if slot + 2 > stride || batch == 0 {
        return Err(Error::Invalid(format!(
            "mask loss: slots {slot}..{} do not fit a loss row of {stride} (batch {batch})",
            slot + 2
        )));
    }
    check_numel(plan, losses, "losses", batch * stride)?;
    let p = words(&[
        check_u32("width", width)?,
        check_u32("height", height)?,
        weights.centroid.to_bits(),
        weights.iou.to_bits(),
        check_u32("loss stride", stride)?,
        check_u32("loss slot", slot)?,
        0,
        0,
    ]);
    let sums = plan.temp("mask_loss.sums", &[batch * 8])?;
    plan.dispatch(
        &SUMS,
        &[],
        &p,
        &[sums, alpha, masks.target, masks.hand, masks.occluder],
        [check_u32("batch", batch)?, 1, 1],
    )?;
    let mut g = grid(plan, n, 64)?;
    if g[2] != 1 {
        return Err(Error::Invalid(format!("mask loss: {n} pixels is too many")));
    }
    g[2] = check_u32("batch", batch)?;
    plan.dispatch(
        &GRAD,
        &[],
        &p,
        &[
            g_alpha,
            losses,
            alpha,
            masks.target,
            masks.hand,
            masks.occluder,
            sums,
        ],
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
