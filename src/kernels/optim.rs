//! Adam on the GPU for many hypotheses at once, with the step counter on the device so that
//! several optimisation steps can be recorded in one plan and run without readback.
//!
//! Semantics are PyTorch's `torch.optim.Adam` (no weight decay, no amsgrad): with t = step + 1,
//! `m ← β1 m + (1 − β1) g`, `v ← β2 v + (1 − β2) g²`,
//! `θ ← θ − (lr / (1 − β1ᵗ)) · m / (√v / √(1 − β2ᵗ) + ε)`.
//!
//! [`adamw`] is PyTorch's `torch.optim.AdamW` for training HOPformer: one flat parameter
//! tensor, decoupled weight decay `θ ← θ − lr·λ·θ` before the same update, per-parameter
//! learning-rate multipliers and decay ([`ParamGroup`]), the learning rate of a warm-up +
//! cosine [`Schedule`] computed on the device from the step counter, a gradient scale for
//! accumulation ([`zero_grads`] starts one) and optional global-norm clipping ([`grad_norm`]).

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/optim.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/optim.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const ADAM: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "adam",
    bindings: &[U, W, W, R, R, W],
};
const TICK: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "adam_tick",
    bindings: &[X, X, X, X, X, W],
};

fn check_step(plan: &PlanBuilder, step: Value) -> Result<()> {
    check_f32(plan, step, "Adam step counter")?;
    check_numel(plan, step, "Adam step counter [1] (a u32 bit pattern)", 1)
}

/// ln β for the shader's bias corrections, from f64; clamped so that β = 0 gives βᵗ = 0.
fn ln_beta(beta: f32) -> f32 {
    ((beta as f64).ln() as f32).max(-80.0)
}

/// One Adam step (PyTorch semantics, see the module docs) for `params` [B, P], updated in place
/// from `grads` [B, P]. `lr` \[P\] holds per-parameter learning rates (0 freezes a parameter);
/// `moments` [B, P, 2] holds (m, v), zeroed by the caller before the first step; `step` \[1\] is
/// the number of completed steps as a u32 bit pattern in an f32 tensor (zero it with the
/// moments), only read here — advance it with [`adam_tick`]. Requires 0 ≤ β1, β2 < 1 and ε ≥ 0.
#[allow(clippy::too_many_arguments)]
pub fn adam(
    plan: &mut PlanBuilder,
    batch: usize,
    beta1: f32,
    beta2: f32,
    eps: f32,
    params: Value,
    grads: Value,
    lr: Value,
    moments: Value,
    step: Value,
) -> Result<()> {
    for (b, name) in [(beta1, "beta1"), (beta2, "beta2")] {
        if !(0.0..1.0).contains(&b) {
            return Err(Error::Invalid(format!(
                "Adam {name} must lie in [0, 1), got {b}"
            )));
        }
    }
    if !(eps.is_finite() && eps >= 0.0) {
        return Err(Error::Invalid(format!(
            "Adam eps must be finite and non-negative, got {eps}"
        )));
    }
    if batch == 0 {
        return Err(Error::Invalid(
            "Adam: batch must be at least 1 hypothesis".into(),
        ));
    }
    for (v, role) in [
        (params, "Adam parameters"),
        (grads, "Adam gradients"),
        (lr, "Adam learning rates"),
        (moments, "Adam moments"),
    ] {
        check_f32(plan, v, role)?;
    }
    check_step(plan, step)?;
    let n = numel(plan, params);
    if n == 0 || n % batch != 0 {
        return Err(Error::shape(
            format!("Adam parameters `{}`", plan.name(params)),
            format!("[B = {batch}, P ≥ 1]"),
            format!("{:?}", plan.shape(params)),
        ));
    }
    let per = n / batch;
    check_numel(plan, lr, &format!("Adam learning rates [P = {per}]"), per)?;
    check_numel(plan, grads, "Adam gradients [B, P]", n)?;
    check_numel(plan, moments, "Adam moments [B, P, 2]", 2 * n)?;
    check_u32("Adam moments B·P·2", 2 * n)?;
    let p = words(&[
        n as u32,
        per as u32,
        beta1.to_bits(),
        beta2.to_bits(),
        eps.to_bits(),
        ln_beta(beta1).to_bits(),
        ln_beta(beta2).to_bits(),
        0,
    ]);
    let g = grid(plan, n, 64)?;
    plan.dispatch(&ADAM, &[], &p, &[params, moments, grads, lr, step], g)
}

/// Increments `step` \[1\] (a u32 bit pattern in an f32 tensor) on the device. Record it once per
/// optimisation step, after every [`adam`] of that step.
pub fn adam_tick(plan: &mut PlanBuilder, step: Value) -> Result<()> {
    check_step(plan, step)?;
    plan.dispatch(&TICK, &[], &[], &[step], [1, 1, 1])
}

/// The f32 bit pattern of a step count, for writing `step` from the host.
pub fn step_bits(step: u32) -> f32 {
    f32::from_bits(step)
}

const ADAMW: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "adamw",
    bindings: &[U, W, W, R, R, W, X, X],
};
const ADAMW_CLIPPED: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "adamw_clipped",
    bindings: &[U, W, W, R, R, W, W, X],
};
const NORM_PARTIAL: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "grad_norm_partial",
    bindings: &[U, X, X, R, X, X, X, W],
};
const NORM_FINAL: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "grad_norm_final",
    bindings: &[U, X, X, X, X, X, W, W],
};
const ZERO: KernelSpec = KernelSpec {
    family: "optim",
    source: SOURCE,
    entry: "zero_grads",
    bindings: &[U, W],
};

/// Elements per partial sum of the gradient norm's first pass (`NORM_CHUNK` in the shader).
pub const NORM_CHUNK: usize = 16384;

/// The learning-rate schedule of [`adamw`], evaluated on the device from the step counter:
/// linear warm-up from `lr_start` to `lr_max` over `warmup` steps, then cosine decay to `lr_min`
/// at step `total`, and `lr_min` after. Step s (0-based: the number of completed steps, as
/// torch's `LambdaLR` stepped after each `optimizer.step()`) uses
/// `lr_start + (lr_max − lr_start)·s/W` for s < W and
/// `lr_min + ½(lr_max − lr_min)(1 + cos(π (s − W)/(T − W)))` for W ≤ s < T.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Schedule {
    /// Learning rate at step 0.
    pub lr_start: f32,
    /// Learning rate at the end of the warm-up.
    pub lr_max: f32,
    /// Learning rate at the end of the cosine and after it.
    pub lr_min: f32,
    /// Warm-up steps W (0: the cosine starts at step 0 from `lr_max`).
    pub warmup: u32,
    /// Total steps T ≥ W ≥ 0, T ≥ 1.
    pub total: u32,
}

impl Schedule {
    /// The paper's schedule for `total` steps: 1e-7 → 5e-5 over the first 5 % of the steps,
    /// cosine back to 1e-7.
    pub fn paper(total: u32) -> Schedule {
        Schedule {
            lr_start: 1e-7,
            lr_max: 5e-5,
            lr_min: 1e-7,
            warmup: ((total as u64 * 5).div_ceil(100)) as u32,
            total,
        }
    }

    /// Checks the fields (finite, non-negative rates; W ≤ T; T ≥ 1).
    pub fn check(&self) -> Result<()> {
        for (v, name) in [
            (self.lr_start, "lr_start"),
            (self.lr_max, "lr_max"),
            (self.lr_min, "lr_min"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Invalid(format!(
                    "AdamW schedule {name} must be finite and non-negative, got {v}"
                )));
            }
        }
        if self.total == 0 || self.warmup > self.total {
            return Err(Error::Invalid(format!(
                "AdamW schedule needs total ≥ 1 and warmup ≤ total, got warmup {} total {}",
                self.warmup, self.total
            )));
        }
        Ok(())
    }
}

/// Hyper-parameters of [`adamw`] (torch's defaults: β = (0.9, 0.999), ε = 1e-8).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamWConfig {
    /// β1 in [0, 1).
    pub beta1: f32,
    /// β2 in [0, 1).
    pub beta2: f32,
    /// ε ≥ 0, added outside the square root as torch does.
    pub eps: f32,
    /// The learning-rate schedule.
    pub schedule: Schedule,
    /// Factor applied to every gradient before anything else (1 / accumulation steps when the
    /// gradient buffer holds a sum over micro-batches), > 0.
    pub grad_scale: f32,
    /// Global-norm clipping of the scaled gradient (`clip_grad_norm_(max_norm)`), > 0, or none.
    pub max_grad_norm: Option<f32>,
}

impl AdamWConfig {
    /// torch's defaults with `schedule`, no accumulation and no clipping.
    pub fn new(schedule: Schedule) -> AdamWConfig {
        AdamWConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            schedule,
            grad_scale: 1.0,
            max_grad_norm: None,
        }
    }

    /// Checks every field.
    pub fn check(&self) -> Result<()> {
        for (b, name) in [(self.beta1, "beta1"), (self.beta2, "beta2")] {
            if !(0.0..1.0).contains(&b) {
                return Err(Error::Invalid(format!(
                    "AdamW {name} must lie in [0, 1), got {b}"
                )));
            }
        }
        if !(self.eps.is_finite() && self.eps >= 0.0) {
            return Err(Error::Invalid(format!(
                "AdamW eps must be finite and non-negative, got {}",
                self.eps
            )));
        }
        if !(self.grad_scale.is_finite() && self.grad_scale > 0.0) {
            return Err(Error::Invalid(format!(
                "AdamW grad_scale must be finite and positive, got {}",
                self.grad_scale
            )));
        }
        if let Some(c) = self.max_grad_norm {
            if !(c.is_finite() && c > 0.0) {
                return Err(Error::Invalid(format!(
                    "AdamW max_grad_norm must be finite and positive, got {c}"
                )));
            }
        }
        self.schedule.check()
    }
}

/// A parameter group: `len` consecutive entries of the flat parameter tensor with their own
/// learning-rate multiplier and decoupled weight decay λ (0 for norms and biases).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ParamGroup {
    /// A name for error messages and checkpoints (e.g. `decoder.norms`).
    pub name: String,
    /// Number of consecutive parameters.
    pub len: usize,
    /// Multiplier of the scheduled learning rate (0 freezes the group).
    pub lr_scale: f32,
    /// Weight decay λ.
    pub weight_decay: f32,
}

/// The per-parameter table [P, 2] = (lr multiplier, λ) that [`adamw`] reads, from groups that
/// cover the parameters in order.
pub fn group_table(groups: &[ParamGroup]) -> Result<Vec<f32>> {
    let mut t = Vec::new();
    for g in groups {
        let ok = |x: f32| x.is_finite() && x >= 0.0;
        if !(ok(g.lr_scale) && ok(g.weight_decay)) {
            return Err(Error::Invalid(format!(
                "parameter group `{}`: lr_scale and weight_decay must be finite and \
                 non-negative, got {} and {}",
                g.name, g.lr_scale, g.weight_decay
            )));
        }
        for _ in 0..g.len {
            t.extend([g.lr_scale, g.weight_decay]);
        }
    }
    Ok(t)
}

/// Records the global gradient norm of `grads` [any shape] times `scale` into `norm` \[2\] =
/// (‖scale·g‖₂, min(max_norm / (‖scale·g‖₂ + 1e-6), 1)) — torch's `clip_grad_norm_` factor —
/// in two passes with a fixed summation order (bit-identical run to run): partial sums of
/// squares over [`NORM_CHUNK`] elements into a temporary, then one workgroup over them.
pub fn grad_norm(
    plan: &mut PlanBuilder,
    grads: Value,
    scale: f32,
    max_norm: f32,
    norm: Value,
) -> Result<()> {
    check_f32(plan, grads, "gradients")?;
    check_f32(plan, norm, "gradient norm")?;
    check_numel(plan, norm, "gradient norm [2] = (norm, clip factor)", 2)?;
    let n = numel(plan, grads);
    if n == 0 {
        return Err(Error::Invalid(format!(
            "gradient norm of the empty tensor `{}`",
            plan.name(grads)
        )));
    }
    let n32 = check_u32("gradient elements", n)?;
    let parts = n.div_ceil(NORM_CHUNK);
    let partials = plan.temp("gradient norm partial sums", &[parts])?;
    let p = words(&[n32, scale.to_bits(), max_norm.to_bits(), parts as u32]);
    let g = grid(plan, parts, 1)?;
    plan.dispatch(&NORM_PARTIAL, &[], &p, &[grads, partials], g)?;
    plan.dispatch(&NORM_FINAL, &[], &p, &[norm, partials], [1, 1, 1])
}

/// Records `grads ← 0` (any shape, f32): the start of a gradient accumulation.
pub fn zero_grads(plan: &mut PlanBuilder, grads: Value) -> Result<()> {
    check_f32(plan, grads, "gradients to zero")?;
    let n = numel(plan, grads);
    let n32 = check_u32("gradient elements", n)?;
    let p = words(&[n32, 0, 0, 0]);
    let g = grid(plan, n, 64)?;
    plan.dispatch(&ZERO, &[], &p, &[grads], g)
}

/// One AdamW step (torch's `AdamW`, see `shaders/optim.wgsl`'s header for the formulas) on
/// `params` \[P\] (f32 master weights), updated in place from `grads` \[P\] scaled by
/// `cfg.grad_scale` and, with `cfg.max_grad_norm`, clipped by the global norm (two more
/// dispatches, [`grad_norm`]). `groups` [P, 2] = (lr multiplier, λ) per parameter
/// ([`group_table`]); `moments` [P, 2] = (m, v), zero before the first step; `step` \[1\] the
/// completed steps as a u32 bit pattern, which picks the scheduled learning rate and the bias
/// corrections — only read here: record [`adam_tick`] after it. Several steps recorded in one
/// plan run without readback.
pub fn adamw(
    plan: &mut PlanBuilder,
    cfg: &AdamWConfig,
    params: Value,
    grads: Value,
    groups: Value,
    moments: Value,
    step: Value,
) -> Result<()> {
    cfg.check()?;
    for (v, role) in [
        (params, "AdamW parameters"),
        (grads, "AdamW gradients"),
        (groups, "AdamW parameter groups"),
        (moments, "AdamW moments"),
    ] {
        check_f32(plan, v, role)?;
    }
    check_step(plan, step)?;
    let n = numel(plan, params);
    if n == 0 {
        return Err(Error::shape(
            format!("AdamW parameters `{}`", plan.name(params)),
            "[P ≥ 1]",
            format!("{:?}", plan.shape(params)),
        ));
    }
    check_numel(plan, grads, "AdamW gradients [P]", n)?;
    check_numel(plan, groups, "AdamW parameter groups [P, 2]", 2 * n)?;
    check_numel(plan, moments, "AdamW moments [P, 2]", 2 * n)?;
    check_u32("AdamW moments P·2", 2 * n)?;
    let s = &cfg.schedule;
    let p = words(&[
        n as u32,
        cfg.beta1.to_bits(),
        cfg.beta2.to_bits(),
        cfg.eps.to_bits(),
        ln_beta(cfg.beta1).to_bits(),
        ln_beta(cfg.beta2).to_bits(),
        s.lr_start.to_bits(),
        s.lr_max.to_bits(),
        s.lr_min.to_bits(),
        s.warmup,
        s.total,
        cfg.grad_scale.to_bits(),
        0,
        0,
        0,
        0,
    ]);
    let g = grid(plan, n, 64)?;
    match cfg.max_grad_norm {
        None => plan.dispatch(&ADAMW, &[], &p, &[params, moments, grads, groups, step], g),
        Some(max_norm) => {
            let norm = plan.temp("AdamW gradient norm", &[2])?;
            grad_norm(plan, grads, cfg.grad_scale, max_norm, norm)?;
            plan.dispatch(
                &ADAMW_CLIPPED,
                &[],
                &p,
                &[params, moments, grads, groups, step, norm],
                g,
            )
        }
    }
}

/// CPU twin (f64).
pub mod cpu {
    /// One Adam step over `params` [B, P] (see the module docs): `step` completed steps so
    /// far, `lr` \[P\], `moments` [B, P, 2] = (m, v), updated in place.
    #[allow(clippy::too_many_arguments)]
    pub fn adam(
        beta1: f64,
        beta2: f64,
        eps: f64,
        step: u32,
        params: &mut [f64],
        grads: &[f64],
        lr: &[f64],
        moments: &mut [f64],
    ) {
        let t = step as i32 + 1;
        let (bc1, bc2) = (1.0 - beta1.powi(t), 1.0 - beta2.powi(t));
        for i in 0..params.len() {
            let g = grads[i];
            let m = beta1 * moments[2 * i] + (1.0 - beta1) * g;
            let v = beta2 * moments[2 * i + 1] + (1.0 - beta2) * g * g;
            moments[2 * i] = m;
            moments[2 * i + 1] = v;
            let rate = lr[i % lr.len()];
            if rate != 0.0 {
                params[i] -= rate / bc1 * m / (v.sqrt() / bc2.sqrt() + eps);
            }
        }
    }
    /// The scheduled learning rate of step `s` (completed steps), as `optim::Schedule` states.
    pub fn scheduled_lr(s: &super::Schedule, step: u32) -> f64 {
        let (a, b, c) = (s.lr_start as f64, s.lr_max as f64, s.lr_min as f64);
        if step < s.warmup {
            a + (b - a) * step as f64 / s.warmup as f64
        } else if step < s.total {
            let prog = (step - s.warmup) as f64 / (s.total - s.warmup) as f64;
            c + 0.5 * (b - c) * (1.0 + (std::f64::consts::PI * prog).cos())
        } else {
            c
        }
    }

    /// (‖scale·g‖₂, min(max_norm / (‖scale·g‖₂ + 1e-6), 1)).
    pub fn grad_norm(grads: &[f64], scale: f64, max_norm: f64) -> (f64, f64) {
        let norm = grads
            .iter()
            .map(|g| (g * scale).powi(2))
            .sum::<f64>()
            .sqrt();
        (norm, (max_norm / (norm + 1e-6)).min(1.0))
    }

    /// One AdamW step over `params` \[P\]: `step` completed steps so far, `groups` [P, 2] =
    /// (lr multiplier, λ), `moments` [P, 2] = (m, v), updated in place.
    pub fn adamw(
        cfg: &super::AdamWConfig,
        step: u32,
        params: &mut [f64],
        grads: &[f64],
        groups: &[f64],
        moments: &mut [f64],
    ) {
        let (b1, b2, eps) = (cfg.beta1 as f64, cfg.beta2 as f64, cfg.eps as f64);
        let scale = cfg.grad_scale as f64;
        let coef = match cfg.max_grad_norm {
            Some(c) => grad_norm(grads, scale, c as f64).1,
            None => 1.0,
        };
        let lr = scheduled_lr(&cfg.schedule, step);
        let t = step as i32 + 1;
        let (bc1, bc2) = (1.0 - b1.powi(t), 1.0 - b2.powi(t));
        for i in 0..params.len() {
            let g = grads[i] * scale * coef;
            let m = b1 * moments[2 * i] + (1.0 - b1) * g;
            let v = b2 * moments[2 * i + 1] + (1.0 - b2) * g * g;
            moments[2 * i] = m;
            moments[2 * i + 1] = v;
            let rate = lr * groups[2 * i];
            params[i] *= 1.0 - rate * groups[2 * i + 1];
            params[i] -= rate / bc1 * m / (v.sqrt() / bc2.sqrt() + eps);
        }
    }
}
