//! EC-fit's occlusion-aware mask loss on the GPU: soft IoU of the object's silhouette (minus the
//! hand mask, clamped at 0) against the target mask, both outside the occluder, plus λ times the
//! distance between the two masks' centroids (pixels); and its gradient with respect to α.
//!
//! Two forms, chosen by [`MaskLossForm`]: hopgpu's own ([`MaskLossForm::Hopgpu`], the default:
//! occluder multiplied out of both masks, product union, centroids at pixel centres, distance in
//! pixels) and published EC-fit's ([`MaskLossForm::EcFit`]: what its PyTorch code computes —
//! occluder subtracted from the silhouette only, clamped union, centroids at integer (row, col),
//! a constant centroid for an empty mask, distance divided by a length the caller gives).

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
const EC_SUMS: KernelSpec = KernelSpec {
    family: "mask_loss",
    source: SOURCE,
    entry: "mask_sums_ec_fit",
    bindings: &[U, W, X, R, R, R, R],
};
const EC_GRAD: KernelSpec = KernelSpec {
    family: "mask_loss",
    source: SOURCE,
    entry: "mask_grad_ec_fit",
    bindings: &[U, W, W, R, R, R, R, R],
};

/// Which definition of the mask loss [`mask_loss_batch`] computes. Both write (L_iou, L_c) into
/// the same two slots of the loss row and ∂(w_iou L_iou + w_c L_c)/∂α with the same
/// [`MaskWeights`]; they differ in what the masks mean and in the centroid term's units.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum MaskLossForm {
    /// hopgpu's form (the default; see `cpu::mask_loss`): a = max(α − hand, 0)·(1 − occ),
    /// b = target·(1 − occ), L_iou = 1 − Σab / Σ(a + b − ab), L_c = ‖centroid(a) −
    /// centroid(b)‖ in pixels with pixel centres at (x + ½, y + ½).
    #[default]
    Hopgpu,
    /// Published EC-fit's form (github ZJHTerry18/ec-fit, `phase2_image.py`
    /// `calculate_silhouette_loss_iou`; see `cpu::mask_loss_ec_fit`), with PyTorch's autograd
    /// semantics:
    /// cur = clamp(clamp(α − hand, min=0) − occ, min=0) (the target is *not* masked by the
    /// occluder), L_iou = 1 − Σ cur·target / Σ clamp(cur + target, 0, 1), and
    /// L_c = ‖centroid(target) − centroid(cur)‖ / `centroid_norm`, where centroid(m) =
    /// Σ m_p (row_p, col_p) / Σ m_p at integer pixel coordinates, row first, and an all-zero
    /// mask's centroid is `empty_centroid` (carrying no gradient). Where both masks are empty
    /// (PyTorch: 0/0 = NaN) the union is floored at 1e-12, giving L_iou = 1 and no gradient.
    EcFit {
        /// The length L_c is divided by; EC-fit uses the full frame's height H in pixels.
        /// Finite and > 0.
        centroid_norm: f32,
        /// (row, col) in this window's pixel coordinates of an empty mask's centroid; EC-fit
        /// uses (H/2, W/2) of the full frame, so a caller rendering a window at (row0, col0)
        /// of the frame passes (H/2 − row0, W/2 − col0). Finite.
        empty_centroid: [f32; 2],
    },
}

impl MaskLossForm {
    /// The form's entry points and its three extra parameter words (form-specific constants).
    fn kernels(self) -> Result<(&'static KernelSpec, &'static KernelSpec, [u32; 3])> {
        match self {
            MaskLossForm::Hopgpu => Ok((&SUMS, &GRAD, [0; 3])),
            MaskLossForm::EcFit {
                centroid_norm,
                empty_centroid,
            } => {
                let norm_ok = centroid_norm.is_finite() && centroid_norm > 0.0;
                if !norm_ok || !empty_centroid.iter().all(|x| x.is_finite()) {
                    return Err(Error::Invalid(format!(
                        "mask loss (EC-fit form): centroid norm {centroid_norm} must be finite \
                         and > 0 and the empty mask's centroid {empty_centroid:?} finite"
                    )));
                }
                Ok((
                    &EC_SUMS,
                    &EC_GRAD,
                    [
                        centroid_norm.to_bits(),
                        empty_centroid[0].to_bits(),
                        empty_centroid[1].to_bits(),
                    ],
                ))
            }
        }
    }
}

/// `alpha`, `target`, `hand`, `occluder` [H, W] → `g_alpha` [H, W] = ∂(L_iou + λ L_c)/∂α and
/// `losses` \[2\] = (L_iou, L_c), in the given [`MaskLossForm`]. Two dispatches; no readback.
#[allow(clippy::too_many_arguments)]
pub fn mask_loss(
    plan: &mut PlanBuilder,
    width: usize,
    height: usize,
    lambda: f32,
    form: MaskLossForm,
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
    mask_loss_batch(
        plan,
        shape,
        weights,
        form,
        alpha,
        masks,
        g_alpha,
        losses,
        (2, 0),
    )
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
    /// λ, of L_c (pixels in [`MaskLossForm::Hopgpu`], units of `centroid_norm` in
    /// [`MaskLossForm::EcFit`]).
    pub centroid: f32,
}

/// `alpha` [B, H, W] → `g_alpha` [B, H, W] = ∂(w L_iou + λ L_c)/∂α and, per silhouette b, the
/// unweighted (L_iou, L_c) at `losses`[b · stride + slot] and [… + 1] (`at` = (stride, slot)),
/// both as defined by `form` (see [`MaskLossForm`]). Two dispatches; no readback.
#[allow(clippy::too_many_arguments)]
pub fn mask_loss_batch(
    plan: &mut PlanBuilder,
    shape: MaskShape,
    weights: MaskWeights,
    form: MaskLossForm,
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
    let (sums_spec, grad_spec, extra) = form.kernels()?;
    let p = words(&[
        check_u32("width", width)?,
        check_u32("height", height)?,
        weights.centroid.to_bits(),
        weights.iou.to_bits(),
        check_u32("loss stride", stride)?,
        check_u32("loss slot", slot)?,
        0,
        extra[0],
        extra[1],
        extra[2],
        0,
        0,
    ]);
    let sums = plan.temp("mask_loss.sums", &[batch * 8])?;
    plan.dispatch(
        sums_spec,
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
        grad_spec,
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

/// CPU twins (f64): (L_iou, L_c, ∂(…)/∂α) of each [`MaskLossForm`].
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

    /// Published EC-fit's form ([`MaskLossForm::EcFit`](super::MaskLossForm::EcFit)), masks
    /// [H × W] row-major: (L_iou, L_c, ∂(w_iou L_iou + w_c L_c)/∂α) with `weights` = (w_iou,
    /// w_c), `norm` the length L_c is divided by and `empty` the (row, col) centroid of an
    /// all-zero mask. Gradients follow PyTorch's autograd: a clamp passes gradient where
    /// min ≤ x ≤ max (inclusive), an empty mask's centroid is a constant, the centroid of a
    /// non-empty mask gathers only its non-zero pixels, and ‖·‖ at 0 has gradient 0.
    #[allow(clippy::too_many_arguments)]
    pub fn mask_loss_ec_fit(
        width: usize,
        weights: (f64, f64),
        norm: f64,
        empty: [f64; 2],
        alpha: &[f64],
        target: &[f32],
        hand: &[f32],
        occ: &[f32],
    ) -> (f64, f64, Vec<f64>) {
        let n = alpha.len();
        let x1: Vec<f64> = (0..n).map(|i| alpha[i] - hand[i] as f64).collect();
        let x2: Vec<f64> = (0..n).map(|i| x1[i].max(0.0) - occ[i] as f64).collect();
        let cur: Vec<f64> = x2.iter().map(|&x| x.max(0.0)).collect();
        let t: Vec<f64> = target.iter().map(|&x| x as f64).collect();
        let pos = |i: usize| [(i / width) as f64, (i % width) as f64];
        let inter: f64 = (0..n).map(|i| cur[i] * t[i]).sum();
        let uni: f64 = (0..n)
            .map(|i| (cur[i] + t[i]).clamp(0.0, 1.0))
            .sum::<f64>()
            .max(1e-12);
        let centroid = |m: &[f64]| -> (f64, [f64; 2]) {
            let s: f64 = m.iter().filter(|&&v| v != 0.0).sum();
            if m.iter().all(|&v| v == 0.0) {
                return (0.0, empty);
            }
            let mut c = [0.0; 2];
            for (i, &v) in m.iter().enumerate().filter(|(_, &v)| v != 0.0) {
                c[0] += v * pos(i)[0];
                c[1] += v * pos(i)[1];
            }
            (s, [c[0] / s, c[1] / s])
        };
        let (_, ct) = centroid(&t);
        let (sc, cc) = centroid(&cur);
        let dc = [ct[0] - cc[0], ct[1] - cc[1]];
        let len = (dc[0] * dc[0] + dc[1] * dc[1]).sqrt();
        let grad = (0..n)
            .map(|i| {
                // ∂cur/∂α: both clamps pass (inclusive at 0).
                if x1[i] < 0.0 || x2[i] < 0.0 {
                    return 0.0;
                }
                let u = f64::from(u8::from((0.0..=1.0).contains(&(cur[i] + t[i]))));
                let mut g = -weights.0 * (t[i] * uni - inter * u) / (uni * uni);
                // ∂L_c/∂cur_i = (cc − ct)/(‖·‖ norm) · (pos_i − cc)/Σcur, on non-zero pixels
                // of a non-empty cur.
                if cur[i] != 0.0 && sc > 0.0 && len > 0.0 {
                    let x = pos(i);
                    g -= weights.1 * (dc[0] * (x[0] - cc[0]) + dc[1] * (x[1] - cc[1]))
                        / (len * norm * sc);
                }
                g
            })
            .collect();
        (1.0 - inter / uni, len / norm, grad)
    }
}
