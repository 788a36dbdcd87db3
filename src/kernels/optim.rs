//! Adam on the GPU for many hypotheses at once, with the step counter on the device so that
//! several optimisation steps can be recorded in one plan and run without readback.
//!
//! Semantics are PyTorch's `torch.optim.Adam` (no weight decay, no amsgrad): with t = step + 1,
//! `m ← β1 m + (1 − β1) g`, `v ← β2 v + (1 − β2) g²`,
//! `θ ← θ − (lr / (1 − β1ᵗ)) · m / (√v / √(1 − β2ᵗ) + ε)`.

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
}
