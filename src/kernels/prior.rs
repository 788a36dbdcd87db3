//! Parameter priors of EC-fit over params [B, P]: a weighted quadratic term
//! Σ q_j (θ_j − r_j)² (EC-fit's scale term, on log-scale) and a weighted norm
//! sqrt(Σ n_j (θ_j − r_j)²) (the hand regulariser ‖Θ − Θ₀‖₂), added into the gradient.

use super::{check_f32, check_numel, check_u32, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/prior.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/prior.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U};
const PRIOR: KernelSpec = KernelSpec {
    family: "prior",
    source: SOURCE,
    entry: "param_prior",
    bindings: &[U, W, W, R, R, R, R],
};

/// The tensors of one prior: `reference` \[P\] or [B, P], `quad` and `norm` weights \[P\].
#[derive(Clone, Copy, Debug)]
pub struct Prior {
    /// Reference values r, \[P\] (shared) or [B, P] (per hypothesis).
    pub reference: Value,
    /// Weights q of the quadratic term, \[P\].
    pub quad: Value,
    /// Weights n of the norm term, \[P\].
    pub norm: Value,
}

/// Adds ∂(L_quad + L_norm)/∂params into `grads` [B, P] and writes (L_quad, L_norm) at
/// `losses`[b · stride + slot] and [… + 1] (`at` = (stride, slot)).
pub fn param_prior(
    plan: &mut PlanBuilder,
    batch: usize,
    params: Value,
    prior: &Prior,
    grads: Value,
    losses: Value,
    at: (usize, usize),
) -> Result<()> {
    check_f32(plan, params, "parameters")?;
    let count = prior_count(plan, prior)?;
    check_numel(plan, params, "parameters", batch * count)?;
    check_numel(plan, grads, "parameter gradients", batch * count)?;
    let per_batch = match numel(plan, prior.reference) {
        n if n == count => 0,
        n if n == batch * count => 1,
        _ => {
            return Err(Error::shape(
                format!("prior reference `{}`", plan.name(prior.reference)),
                format!("[{count}] or [{batch}, {count}]"),
                format!("{:?}", plan.shape(prior.reference)),
            ))
        }
    };
    let (stride, slot) = at;
    if slot + 2 > stride || batch == 0 {
        return Err(Error::Invalid(format!(
            "parameter prior: slots {slot}..{} do not fit a loss row of {stride} (batch {batch})",
            slot + 2
        )));
    }
    check_numel(plan, losses, "losses", batch * stride)?;
    let p = words(&[
        check_u32("parameters", count)?,
        per_batch,
        check_u32("loss stride", stride)?,
        check_u32("loss slot", slot)?,
    ]);
    plan.dispatch(
        &PRIOR,
        &[],
        &p,
        &[
            grads,
            losses,
            params,
            prior.reference,
            prior.quad,
            prior.norm,
        ],
        [check_u32("batch", batch)?, 1, 1],
    )
}

fn prior_count(plan: &PlanBuilder, prior: &Prior) -> Result<usize> {
    let count = numel(plan, prior.quad);
    if count == 0 {
        return Err(Error::Invalid("parameter prior with no parameters".into()));
    }
    check_numel(plan, prior.norm, "prior norm weights", count)?;
    Ok(count)
}

/// CPU twin (f64): (L_quad, L_norm, ∂(L_quad + L_norm)/∂θ) for one hypothesis.
pub mod cpu {
    /// (L_quad, L_norm, ∂(L_quad + L_norm)/∂θ) of one hypothesis; all slices have length P.
    pub fn param_prior(
        params: &[f64],
        reference: &[f64],
        quad: &[f64],
        norm: &[f64],
    ) -> (f64, f64, Vec<f64>) {
        let d: Vec<f64> = params.iter().zip(reference).map(|(a, b)| a - b).collect();
        let lq: f64 = d.iter().zip(quad).map(|(d, q)| q * d * d).sum();
        let ln: f64 = d
            .iter()
            .zip(norm)
            .map(|(d, n)| n * d * d)
            .sum::<f64>()
            .sqrt();
        let g = d
            .iter()
            .zip(quad.iter().zip(norm))
            .map(|(d, (q, n))| 2.0 * q * d + if ln > 0.0 { n * d / ln } else { 0.0 })
            .collect();
        (lq, ln, g)
    }
}
