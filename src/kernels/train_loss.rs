//! HOPformer's training losses with their gradients, for a batch of B samples:
//! masked MSE (optionally root-relative, optionally of a difference to a reference tensor —
//! JointTransformer's relative translations), the geodesic rotation loss, cross-entropy of
//! class logits and JointTransformer's contact deviation. Each launch writes its term's
//! unweighted per-sample contributions into one column of a loss-row tensor [B, stride] (the
//! term's batch value is their sum) and writes or adds `weight · ∂term/∂prediction` into the
//! prediction's gradient ([`Grad::accumulate`]); [`loss_total`] sums the columns into a small
//! tensor [T + 1] (the terms, then Σ_t w_t term_t) for logging. No readback, no atomics.
//!
//! Masks are f32 [B]: a sample counts iff its mask is > 0.5. A term whose samples are all
//! masked is 0 with zero gradient (JointTransformer's `vector_loss` returns 0 then).

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/train_loss.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/train_loss.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const MSE: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "mse_term",
    bindings: &[U, W, W, W, X, R, R, R, R, R, R, R],
};
const GEODESIC: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "geodesic_term",
    bindings: &[U, W, W, X, X, R, R, X, X, R],
};
const CE: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "ce_term",
    bindings: &[U, W, W, X, X, R, R, X, X, R],
};
const CONTACT_STATS: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "contact_stats",
    bindings: &[U, X, X, X, W, R, R, R, R, R, R],
};
const CONTACT_HAND: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "contact_hand",
    bindings: &[U, W, W, X, W, R, R, R, R, R, R],
};
const CONTACT_OBJECT: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "contact_object",
    bindings: &[U, X, W, X, W, R, R, R, R, R, R],
};
const TOTAL: KernelSpec = KernelSpec {
    family: "train_loss",
    source: SOURCE,
    entry: "loss_total",
    bindings: &[U, W, X, X, X, R, R],
};

const REF: u32 = 1;
const ROWW: u32 = 2;
const ROOT: u32 = 4;
const ACC_A: u32 = 8;
const ACC_B: u32 = 16;

/// The largest batch, row count of a contact term and class count: every invocation loops
/// over them (lavapipe ends a loop after 65,535 iterations).
pub const MAX_LOOP: usize = 65_535;

/// A gradient output: the tensor and whether the term adds into it (`true`) or overwrites it
/// (`false`: the first term that touches it in a step).
#[derive(Clone, Copy, Debug)]
pub struct Grad {
    /// Same shape as the prediction.
    pub value: Value,
    /// Add into the tensor instead of overwriting it.
    pub accumulate: bool,
}

/// Where a term's per-sample contributions go: column `slot` of `rows` [B, stride].
#[derive(Clone, Copy, Debug)]
pub struct Slot {
    /// The loss rows, [B, stride].
    pub rows: Value,
    /// Row length.
    pub stride: usize,
    /// This term's column.
    pub slot: usize,
}

/// How an MSE term is normalised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Norm {
    /// By the valid samples' element count n_valid · K · D (JointTransformer's
    /// `vector_loss`: the mean over the valid samples' elements).
    ValidSamples,
    /// By B · K · D, masked elements counted as zeros (JointTransformer's `joints_loss`).
    Batch,
}

/// A reference subtracted from both prediction and label before the MSE (rows broadcast):
/// JointTransformer's relative translations `(pred_l − pred_r)` vs `(gt_l − gt_r)`.
#[derive(Clone, Copy, Debug)]
pub struct Reference {
    /// Predicted reference, [B, D].
    pub pred: Value,
    /// Label reference, [B, D].
    pub label: Value,
    /// Its gradient, [B, D].
    pub grad: Grad,
}

/// A masked MSE term over predictions [B, K, D].
#[derive(Clone, Copy, Debug)]
pub struct Mse {
    /// Rows per sample K.
    pub rows: usize,
    /// Components per row D.
    pub dim: usize,
    /// Prediction [B, K, D].
    pub pred: Value,
    /// Label [B, K, D].
    pub label: Value,
    /// Sample mask [B].
    pub mask: Value,
    /// A second sample mask [B] (the sample counts iff both are valid).
    pub mask2: Option<Value>,
    /// Per-row weights [B, K] (JointTransformer's `joints_valid`), multiplying the squares.
    pub row_weights: Option<Value>,
    /// Subtract row `root` of prediction and label from every row (root-relative keypoints).
    pub root: Option<usize>,
    /// Subtract a reference first.
    pub reference: Option<Reference>,
    /// Normalisation.
    pub norm: Norm,
}

fn params(w: &[u32; 12]) -> Vec<u8> {
    words(w)
}

fn check_slot(plan: &PlanBuilder, batch: usize, out: &Slot) -> Result<()> {
    if out.slot >= out.stride {
        return Err(Error::Invalid(format!(
            "loss slot {} does not fit loss rows of {}",
            out.slot, out.stride
        )));
    }
    check_f32(plan, out.rows, "loss rows")?;
    check_numel(plan, out.rows, "loss rows", batch * out.stride)
}

fn check_batch(batch: usize) -> Result<u32> {
    if batch == 0 || batch > MAX_LOOP {
        return Err(Error::Invalid(format!(
            "training loss batch {batch} is outside 1..={MAX_LOOP}"
        )));
    }
    Ok(batch as u32)
}

fn check_weight(what: &str, w: f32) -> Result<()> {
    if !(w.is_finite() && w >= 0.0) {
        return Err(Error::Invalid(format!(
            "loss weight of {what} = {w} must be finite and ≥ 0"
        )));
    }
    Ok(())
}

fn tensor(plan: &PlanBuilder, v: Value, role: &str, n: usize) -> Result<()> {
    check_f32(plan, v, role)?;
    check_numel(plan, v, role, n)
}

/// Records a masked MSE term (see [`Mse`] and `cpu::mse`).
pub fn mse(
    plan: &mut PlanBuilder,
    batch: usize,
    term: &Mse,
    weight: f32,
    grad: Grad,
    out: Slot,
) -> Result<()> {
    let bt = check_batch(batch)?;
    check_weight("an MSE term", weight)?;
    let (k, d) = (term.rows, term.dim);
    if k == 0 || d == 0 {
        return Err(Error::Invalid(format!(
            "MSE term on `{}` with {k} rows of {d}",
            plan.name(term.pred)
        )));
    }
    let n = batch * k * d;
    tensor(plan, term.pred, "MSE prediction", n)?;
    tensor(plan, term.label, "MSE label", n)?;
    tensor(plan, grad.value, "MSE gradient", n)?;
    tensor(plan, term.mask, "MSE mask", batch)?;
    if let Some(m) = term.mask2 {
        tensor(plan, m, "MSE second mask", batch)?;
    }
    if let Some(w) = term.row_weights {
        tensor(plan, w, "MSE row weights", batch * k)?;
    }
    if let Some(r) = term.root {
        if r >= k || d > 4 {
            return Err(Error::Invalid(format!(
                "MSE term on `{}`: root row {r} needs {r} < {k} rows and ≤ 4 components (D = {d})",
                plan.name(term.pred)
            )));
        }
    }
    if let Some(r) = &term.reference {
        if d > 4 {
            return Err(Error::Invalid(format!(
                "MSE term on `{}`: a reference needs ≤ 4 components (D = {d})",
                plan.name(term.pred)
            )));
        }
        tensor(plan, r.pred, "MSE reference prediction", batch * d)?;
        tensor(plan, r.label, "MSE reference label", batch * d)?;
        tensor(plan, r.grad.value, "MSE reference gradient", batch * d)?;
        if r.grad.value == grad.value {
            return Err(Error::Invalid(format!(
                "MSE term on `{}`: the reference's gradient is the prediction's",
                plan.name(term.pred)
            )));
        }
    }
    check_slot(plan, batch, &out)?;
    check_u32("MSE elements", n)?;
    let mut flags = 0;
    if term.reference.is_some() {
        flags |= REF;
    }
    if term.row_weights.is_some() {
        flags |= ROWW;
    }
    if term.root.is_some() {
        flags |= ROOT;
    }
    if grad.accumulate {
        flags |= ACC_A;
    }
    if term.reference.map(|r| r.grad.accumulate) == Some(true) {
        flags |= ACC_B;
    }
    let p = params(&[
        bt,
        k as u32,
        d as u32,
        check_u32("loss stride", out.stride)?,
        out.slot as u32,
        flags,
        term.root.unwrap_or(0) as u32,
        match term.norm {
            Norm::ValidSamples => 0,
            Norm::Batch => 1,
        },
        weight.to_bits(),
        0,
        0,
        0,
    ]);
    // Absent optional inputs are bound to tensors the kernel does not read; an absent
    // reference gradient to a one-element scratch it never writes.
    let (rp, rl, rg) = match &term.reference {
        Some(r) => (r.pred, r.label, r.grad.value),
        None => (
            term.pred,
            term.label,
            plan.temp("mse unused gradient", &[1])?,
        ),
    };
    plan.dispatch(
        &MSE,
        &[],
        &p,
        &[
            out.rows,
            grad.value,
            rg,
            term.pred,
            term.label,
            rp,
            rl,
            term.mask,
            term.mask2.unwrap_or(term.mask),
            term.row_weights.unwrap_or(term.mask),
        ],
        [bt, 1, 1],
    )
}

#[allow(clippy::too_many_arguments)]
/// Records the geodesic loss mean_b θ_b between predicted and label rotation matrices
/// [B, 3, 3] (row-major), θ = atan2(‖vee(M − Mᵀ)‖, tr M − 1), M = R_labelᵀ R̂ (see
/// `cpu::geodesic`).
pub fn geodesic(
    plan: &mut PlanBuilder,
    batch: usize,
    pred: Value,
    label: Value,
    mask: Value,
    weight: f32,
    grad: Grad,
    out: Slot,
) -> Result<()> {
    let bt = check_batch(batch)?;
    check_weight("the geodesic term", weight)?;
    tensor(plan, pred, "predicted rotation", batch * 9)?;
    tensor(plan, label, "label rotation", batch * 9)?;
    tensor(plan, grad.value, "rotation gradient", batch * 9)?;
    tensor(plan, mask, "rotation mask", batch)?;
    check_slot(plan, batch, &out)?;
    let p = params(&[
        bt,
        1,
        9,
        out.stride as u32,
        out.slot as u32,
        if grad.accumulate { ACC_A } else { 0 },
        0,
        0,
        weight.to_bits(),
        0,
        0,
        0,
    ]);
    plan.dispatch(
        &GEODESIC,
        &[],
        &p,
        &[out.rows, grad.value, pred, label, mask],
        grid(plan, batch, 64)?,
    )
}

#[allow(clippy::too_many_arguments)]
/// Records cross-entropy −log softmax(z_b)[y_b] of logits [B, C] against class labels [B]
/// (integral floats), mean over the samples whose mask is valid and whose label lies in
/// 0..C (others contribute nothing; see `cpu::cross_entropy`).
pub fn cross_entropy(
    plan: &mut PlanBuilder,
    batch: usize,
    logits: Value,
    labels: Value,
    mask: Value,
    weight: f32,
    grad: Grad,
    out: Slot,
) -> Result<()> {
    let bt = check_batch(batch)?;
    check_weight("the class term", weight)?;
    let c = numel(plan, logits) / batch;
    if c == 0 || c > MAX_LOOP {
        return Err(Error::Invalid(format!(
            "class logits `{}`: {c} classes is outside 1..={MAX_LOOP}",
            plan.name(logits)
        )));
    }
    tensor(plan, logits, "class logits", batch * c)?;
    tensor(plan, labels, "class labels", batch)?;
    tensor(plan, grad.value, "class logit gradient", batch * c)?;
    tensor(plan, mask, "class mask", batch)?;
    check_slot(plan, batch, &out)?;
    let p = params(&[
        bt,
        1,
        c as u32,
        out.stride as u32,
        out.slot as u32,
        if grad.accumulate { ACC_A } else { 0 },
        0,
        0,
        weight.to_bits(),
        0,
        c as u32,
        0,
    ]);
    plan.dispatch(
        &CE,
        &[],
        &p,
        &[out.rows, grad.value, logits, labels, mask],
        grid(plan, batch, 64)?,
    )
}

/// JointTransformer's contact deviation between one hand and the object (see
/// `cpu::contact_deviation`).
#[derive(Clone, Copy, Debug)]
pub struct Contact {
    /// Hand vertices [B, V, 3] (camera frame).
    pub hand: Value,
    /// Object vertices [B, O, 3].
    pub object: Value,
    /// Label distance of each hand vertex to the object [B, V] (metres).
    pub dist: Value,
    /// Label object vertex nearest each hand vertex [B, V] (integral floats).
    pub index: Value,
    /// Object mask [B] (`is_valid`).
    pub mask: Value,
    /// Hand mask [B] (`right_valid` / `left_valid`).
    pub hand_mask: Value,
    /// A vertex is in contact when its label distance is ≤ this (JointTransformer: 3 mm).
    pub threshold: f32,
}

/// Records a contact deviation term: gradients into `grad_hand` [B, V, 3] and `grad_object`
/// [B, O, 3].
pub fn contact_deviation(
    plan: &mut PlanBuilder,
    batch: usize,
    c: &Contact,
    weight: f32,
    grad_hand: Grad,
    grad_object: Grad,
    out: Slot,
) -> Result<()> {
    let bt = check_batch(batch)?;
    check_weight("the contact term", weight)?;
    if !c.threshold.is_finite() {
        return Err(Error::Invalid(format!(
            "contact threshold {} is not finite",
            c.threshold
        )));
    }
    let v = numel(plan, c.hand) / (3 * batch);
    let o = numel(plan, c.object) / (3 * batch);
    if v == 0 || v > MAX_LOOP || o == 0 {
        return Err(Error::Invalid(format!(
            "contact term: hand `{}` has {v} vertices (1..={MAX_LOOP}), object `{}` {o}",
            plan.name(c.hand),
            plan.name(c.object)
        )));
    }
    tensor(plan, c.hand, "contact hand vertices", batch * v * 3)?;
    tensor(plan, c.object, "contact object vertices", batch * o * 3)?;
    tensor(plan, c.dist, "contact distances", batch * v)?;
    tensor(plan, c.index, "contact indices", batch * v)?;
    tensor(plan, c.mask, "contact object mask", batch)?;
    tensor(plan, c.hand_mask, "contact hand mask", batch)?;
    tensor(plan, grad_hand.value, "hand vertex gradient", batch * v * 3)?;
    tensor(
        plan,
        grad_object.value,
        "object vertex gradient",
        batch * o * 3,
    )?;
    check_slot(plan, batch, &out)?;
    check_u32("contact elements", batch * o.max(v) * 3)?;
    let stats = plan.temp("contact stats", &[batch, 2])?;
    let mk = |acc: bool| {
        params(&[
            bt,
            v as u32,
            3,
            out.stride as u32,
            out.slot as u32,
            if acc { ACC_A } else { 0 },
            0,
            0,
            weight.to_bits(),
            c.threshold.to_bits(),
            o as u32,
            0,
        ])
    };
    let ins = [c.hand, c.object, c.dist, c.index, c.mask, c.hand_mask];
    let mut vals = vec![stats];
    vals.extend_from_slice(&ins);
    plan.dispatch(
        &CONTACT_STATS,
        &[],
        &mk(false),
        &vals,
        grid(plan, batch, 64)?,
    )?;
    let mut vals = vec![out.rows, grad_hand.value, stats];
    vals.extend_from_slice(&ins);
    plan.dispatch(
        &CONTACT_HAND,
        &[],
        &mk(grad_hand.accumulate),
        &vals,
        grid(plan, batch * v, 64)?,
    )?;
    let mut vals = vec![grad_object.value, stats];
    vals.extend_from_slice(&ins);
    plan.dispatch(
        &CONTACT_OBJECT,
        &[],
        &mk(grad_object.accumulate),
        &vals,
        grid(plan, batch * o, 64)?,
    )
}

/// Sums the loss rows [B, stride] column by column into `terms` [T + 1] (T = `weights`'
/// length ≤ stride) and writes Σ_t w_t terms_t at T.
pub fn loss_total(
    plan: &mut PlanBuilder,
    batch: usize,
    rows: Value,
    stride: usize,
    weights: Value,
    terms: Value,
) -> Result<()> {
    let bt = check_batch(batch)?;
    let t = numel(plan, weights);
    if t == 0 || t > stride {
        return Err(Error::Invalid(format!(
            "loss weights `{}`: {t} terms for loss rows of {stride}",
            plan.name(weights)
        )));
    }
    tensor(plan, rows, "loss rows", batch * stride)?;
    tensor(plan, weights, "loss weights", t)?;
    tensor(plan, terms, "loss terms", t + 1)?;
    let p = params(&[
        bt,
        0,
        0,
        check_u32("loss stride", stride)?,
        0,
        0,
        0,
        0,
        0,
        0,
        t as u32,
        0,
    ]);
    plan.dispatch(&TOTAL, &[], &p, &[terms, rows, weights], [1, 1, 1])
}

/// CPU twin (f64). Each function returns the per-sample contributions (their sum is the
/// term) and the gradients of the term (unweighted) with respect to its predictions.
pub mod cpu {
    use super::Norm;

    /// The MSE term of [`super::Mse`] on flat [B, K, D] slices: (rows, ∂/∂pred, ∂/∂ref).
    /// `reference` = (pred_ref, label_ref), each [B, D]; masks [B]; row weights [B, K].
    #[allow(clippy::too_many_arguments)]
    pub fn mse(
        batch: usize,
        k: usize,
        d: usize,
        pred: &[f64],
        label: &[f64],
        mask: &[f64],
        mask2: Option<&[f64]>,
        row_weights: Option<&[f64]>,
        root: Option<usize>,
        reference: Option<(&[f64], &[f64])>,
        norm: Norm,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let valid = |b: usize| mask[b] > 0.5 && mask2.is_none_or(|m| m[b] > 0.5);
        let n = match norm {
            Norm::ValidSamples => (0..batch).filter(|&b| valid(b)).count(),
            Norm::Batch => batch,
        };
        let mut rows = vec![0.0; batch];
        let mut g = vec![0.0; batch * k * d];
        let mut gr = vec![0.0; batch * d];
        for b in 0..batch {
            if !valid(b) || n == 0 {
                continue;
            }
            let s = 1.0 / (n * k * d) as f64;
            let x = |kk: usize, dd: usize| {
                let i = (b * k + kk) * d + dd;
                let mut r = pred[i] - label[i];
                if let Some((rp, rl)) = reference {
                    r -= rp[b * d + dd] - rl[b * d + dd];
                }
                r
            };
            for kk in 0..k {
                let w = row_weights.map_or(1.0, |w| w[b * k + kk]);
                for dd in 0..d {
                    let mut r = x(kk, dd);
                    if let Some(rt) = root {
                        r -= x(rt, dd);
                    }
                    rows[b] += s * w * r * r;
                    let gv = 2.0 * s * w * r;
                    g[(b * k + kk) * d + dd] += gv;
                    if let Some(rt) = root {
                        g[(b * k + rt) * d + dd] -= gv;
                    }
                }
            }
            // With the root taken off the reference cancels: its gradient is exactly 0.
            if reference.is_some() && root.is_none() {
                for dd in 0..d {
                    gr[b * d + dd] = -(0..k).map(|kk| g[(b * k + kk) * d + dd]).sum::<f64>();
                }
            }
        }
        (rows, g, gr)
    }

    /// θ = atan2(‖vee(M − Mᵀ)‖, tr M − 1) for M = Gᵀ P (3×3 row-major).
    pub fn geodesic_angle(p: &[f64], g: &[f64]) -> f64 {
        let m = |i: usize, j: usize| (0..3).map(|k| g[k * 3 + i] * p[k * 3 + j]).sum::<f64>();
        let u = [m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)];
        let s = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        s.atan2(m(0, 0) + m(1, 1) + m(2, 2) - 1.0)
    }

    /// The geodesic term over [B, 9] rotations: (rows, ∂/∂pred); the gradient is 0 where
    /// ‖vee(M − Mᵀ)‖ = 0 (θ = 0 or π exactly, where the direction is undefined).
    pub fn geodesic(
        batch: usize,
        pred: &[f64],
        label: &[f64],
        mask: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let n = mask.iter().filter(|&&m| m > 0.5).count();
        let mut rows = vec![0.0; batch];
        let mut grad = vec![0.0; batch * 9];
        for b in 0..batch {
            if mask[b] <= 0.5 || mask[b].is_nan() {
                continue;
            }
            let s = 1.0 / n as f64;
            let (p, gm) = (&pred[b * 9..b * 9 + 9], &label[b * 9..b * 9 + 9]);
            rows[b] = s * geodesic_angle(p, gm);
            let m = |i: usize, j: usize| (0..3).map(|k| gm[k * 3 + i] * p[k * 3 + j]).sum::<f64>();
            let u = [m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1)];
            let sn = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            let c = m(0, 0) + m(1, 1) + m(2, 2) - 1.0;
            let q = sn * sn + c * c;
            if q == 0.0 {
                continue;
            }
            // dθ/dM
            let mut dm = [0.0; 9];
            for i in 0..3 {
                dm[i * 3 + i] = -sn / q;
            }
            if sn > 0.0 {
                let gu: Vec<f64> = u.iter().map(|x| c / q * x / sn).collect();
                dm[7] += gu[0];
                dm[5] -= gu[0];
                dm[2] += gu[1];
                dm[6] -= gu[1];
                dm[3] += gu[2];
                dm[1] -= gu[2];
            }
            for r in 0..3 {
                for j in 0..3 {
                    grad[b * 9 + r * 3 + j] =
                        s * (0..3).map(|k| gm[r * 3 + k] * dm[k * 3 + j]).sum::<f64>();
                }
            }
        }
        (rows, grad)
    }

    /// Cross-entropy over logits [B, C] and labels [B]: (rows, ∂/∂logits).
    pub fn cross_entropy(
        batch: usize,
        c: usize,
        logits: &[f64],
        labels: &[f64],
        mask: &[f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let label = |b: usize| {
            let y = labels[b];
            (mask[b] > 0.5 && y >= 0.0 && y < c as f64 && y.fract() == 0.0).then_some(y as usize)
        };
        let n = (0..batch).filter(|&b| label(b).is_some()).count();
        let mut rows = vec![0.0; batch];
        let mut grad = vec![0.0; batch * c];
        for b in 0..batch {
            let Some(y) = label(b) else { continue };
            let z = &logits[b * c..(b + 1) * c];
            let mx = z.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            let lse = mx + z.iter().map(|v| (v - mx).exp()).sum::<f64>().ln();
            let s = 1.0 / n as f64;
            rows[b] = s * (lse - z[y]);
            for j in 0..c {
                grad[b * c + j] = s * ((z[j] - lse).exp() - if j == y { 1.0 } else { 0.0 });
            }
        }
        (rows, grad)
    }

    /// The contact deviation: (rows, ∂/∂hand [B, V, 3], ∂/∂object [B, O, 3]).
    #[allow(clippy::too_many_arguments)]
    pub fn contact_deviation(
        batch: usize,
        v: usize,
        o: usize,
        hand: &[f64],
        object: &[f64],
        dist: &[f64],
        index: &[f64],
        mask: &[f64],
        hand_mask: &[f64],
        threshold: f64,
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let on = |b: usize, i: usize| {
            let j = index[b * v + i];
            mask[b] > 0.5
                && hand_mask[b] > 0.5
                && dist[b * v + i] <= threshold
                && j >= 0.0
                && j < o as f64
                && j.fract() == 0.0
        };
        let disp = |b: usize, i: usize| {
            let j = index[b * v + i] as usize;
            let mut e = [0.0; 3];
            for (d, e) in e.iter_mut().enumerate() {
                *e = object[(b * o + j) * 3 + d] - hand[(b * v + i) * 3 + d];
            }
            e
        };
        let norm = |e: [f64; 3]| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
        let counts: Vec<usize> = (0..batch)
            .map(|b| (0..v).filter(|&i| on(b, i)).count())
            .collect();
        let ns = counts.iter().filter(|&&c| c > 0).count();
        let mut rows = vec![0.0; batch];
        let mut gh = vec![0.0; batch * v * 3];
        let mut go = vec![0.0; batch * o * 3];
        for b in 0..batch {
            if counts[b] == 0 {
                continue;
            }
            let s = 1.0 / (ns * counts[b]) as f64;
            for i in 0..v {
                if !on(b, i) {
                    continue;
                }
                let e = disp(b, i);
                let l = norm(e);
                rows[b] += s * l;
                if l > 0.0 {
                    let j = index[b * v + i] as usize;
                    for d in 0..3 {
                        gh[(b * v + i) * 3 + d] -= s * e[d] / l;
                        go[(b * o + j) * 3 + d] += s * e[d] / l;
                    }
                }
            }
        }
        (rows, gh, go)
    }
}
