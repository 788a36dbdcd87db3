//! Numerically stable softmax over the last axis, with an optional pre-scale.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/softmax.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/softmax.wgsl");

const BINDINGS: &[Access] = &[Access::Uniform, Access::ReadWrite, Access::Read];
const SPEC: KernelSpec = KernelSpec {
    family: "softmax",
    source: SOURCE,
    entry: "softmax",
    bindings: BINDINGS,
};
const ROWS: KernelSpec = KernelSpec {
    family: "softmax",
    source: SOURCE,
    entry: "softmax_rows",
    bindings: BINDINGS,
};

/// `out[r, :] = softmax(scale · x[r, :])` over the last dimension of `x`.
pub fn softmax(plan: &mut PlanBuilder, x: Value, scale: f32, out: Value) -> Result<()> {
    let lanes = super::row_lanes(plan);
    softmax_with_lanes(plan, x, scale, out, lanes as u32)
}

/// [`softmax`] with an explicit number of lanes per row (a power of two in 1..=256).
pub fn softmax_with_lanes(
    plan: &mut PlanBuilder,
    x: Value,
    scale: f32,
    out: Value,
    lanes: u32,
) -> Result<()> {
    super::check_lanes(lanes)?;
    check_f32(plan, x, "input")?;
    let cols = *plan.shape(x).last().unwrap_or(&0);
    let n = numel(plan, x);
    if cols == 0 {
        return Err(Error::shape(
            format!("softmax input `{}`", plan.name(x)),
            "a non-empty last axis",
            format!("{:?}", plan.shape(x)),
        ));
    }
    check_numel(plan, out, "output", n)?;
    let rows = n / cols;
    let p = words(&[
        check_u32("rows", rows)?,
        check_u32("cols", cols)?,
        scale.to_bits(),
        0,
    ]);
    if lanes == 1 {
        // One invocation per row (CPU adapters): no barriers, few workgroups.
        let g = grid(plan, rows, 64)?;
        return plan.dispatch(&ROWS, &[], &p, &[out, x], g);
    }
    let g = grid(plan, rows, 1)?;
    plan.dispatch(&SPEC, &[("WG", lanes as f64)], &p, &[out, x], g)
}

/// CPU twin.
pub mod cpu {
    /// Row-wise softmax of `scale · x` for rows of `cols`.
    pub fn softmax(x: &[f32], cols: usize, scale: f32) -> Vec<f32> {
        let mut out = Vec::with_capacity(x.len());
        for row in x.chunks_exact(cols) {
            let m = row
                .iter()
                .map(|&v| scale as f64 * v as f64)
                .fold(f64::NEG_INFINITY, f64::max);
            let e: Vec<f64> = row
                .iter()
                .map(|&v| (scale as f64 * v as f64 - m).exp())
                .collect();
            let s: f64 = e.iter().sum();
            out.extend(e.iter().map(|v| (v / s) as f32));
        }
        out
    }
}
