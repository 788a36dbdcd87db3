//! LayerNorm over the last axis, affine (torch semantics: biased variance, eps inside the root).

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/layernorm.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/layernorm.wgsl");

const BINDINGS: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
    Access::Read,
];
const SPEC: KernelSpec = KernelSpec {
    family: "layernorm",
    source: SOURCE,
    entry: "layernorm",
    bindings: BINDINGS,
};
const ROWS: KernelSpec = KernelSpec {
    family: "layernorm",
    source: SOURCE,
    entry: "layernorm_rows",
    bindings: BINDINGS,
};

/// `out = (x − mean) / sqrt(var + eps) · gamma + beta` per row; `gamma`, `beta` \[C\] f32.
pub fn layernorm(
    plan: &mut PlanBuilder,
    x: Value,
    gamma: Value,
    beta: Value,
    eps: f32,
    out: Value,
) -> Result<()> {
    let lanes = super::row_lanes(plan);
    layernorm_with_lanes(plan, x, gamma, beta, eps, out, lanes as u32)
}

/// [`layernorm`] with an explicit number of lanes per row (a power of two in 1..=256).
#[allow(clippy::too_many_arguments)]
pub fn layernorm_with_lanes(
    plan: &mut PlanBuilder,
    x: Value,
    gamma: Value,
    beta: Value,
    eps: f32,
    out: Value,
    lanes: u32,
) -> Result<()> {
    super::check_lanes(lanes)?;
    check_f32(plan, x, "input")?;
    check_f32(plan, gamma, "LayerNorm weight")?;
    check_f32(plan, beta, "LayerNorm bias")?;
    let cols = *plan.shape(x).last().unwrap_or(&0);
    if cols == 0 {
        return Err(Error::shape(
            format!("LayerNorm input `{}`", plan.name(x)),
            "a non-empty last axis",
            format!("{:?}", plan.shape(x)),
        ));
    }
    let n = numel(plan, x);
    check_numel(plan, gamma, "LayerNorm weight", cols)?;
    check_numel(plan, beta, "LayerNorm bias", cols)?;
    check_numel(plan, out, "output", n)?;
    let rows = n / cols;
    let p = words(&[
        check_u32("rows", rows)?,
        check_u32("cols", cols)?,
        eps.to_bits(),
        0,
    ]);
    if lanes == 1 {
        // One invocation per row (CPU adapters): no barriers, few workgroups.
        let g = grid(plan, rows, 64)?;
        return plan.dispatch(&ROWS, &[], &p, &[out, x, gamma, beta], g);
    }
    let g = grid(plan, rows, 1)?;
    plan.dispatch(
        &SPEC,
        &[("WG", lanes as f64)],
        &p,
        &[out, x, gamma, beta],
        g,
    )
}

/// CPU twin.
pub mod cpu {
    /// Row-wise LayerNorm for rows of `gamma.len()`.
    pub fn layernorm(x: &[f32], gamma: &[f32], beta: &[f32], eps: f32) -> Vec<f32> {
        let c = gamma.len();
        let mut out = Vec::with_capacity(x.len());
        for row in x.chunks_exact(c) {
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / c as f64;
            let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / c as f64;
            let inv = 1.0 / (var + eps as f64).sqrt();
            out.extend(
                row.iter()
                    .zip(gamma)
                    .zip(beta)
                    .map(|((&v, &g), &b)| ((v as f64 - mean) * inv * g as f64 + b as f64) as f32),
            );
        }
        out
    }
}
