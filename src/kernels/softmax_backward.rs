//! Backward of [`softmax`](super::softmax) over the last axis: for `y = softmax(scale · x)`,
//! `dx = scale · y ⊙ (dy − Σ(dy ⊙ y))` row by row, from the forward's output `y`.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/softmax_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/softmax_backward.wgsl");

const BINDINGS: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
];
const SPEC: KernelSpec = KernelSpec {
    family: "softmax_backward",
    source: SOURCE,
    entry: "softmax_backward",
    bindings: BINDINGS,
};
const ROWS: KernelSpec = KernelSpec {
    family: "softmax_backward",
    source: SOURCE,
    entry: "softmax_backward_rows",
    bindings: BINDINGS,
};

/// Records `dx = scale · y ⊙ (dy − Σ(dy ⊙ y))` per row of the last axis; `y` is the forward's
/// output `softmax(scale · x)`, `dy` = ∂L/∂y, `dx` = ∂L/∂x, all of one element count.
pub fn softmax_backward(
    plan: &mut PlanBuilder,
    y: Value,
    dy: Value,
    scale: f32,
    dx: Value,
) -> Result<()> {
    let lanes = super::row_lanes(plan);
    softmax_backward_with_lanes(plan, y, dy, scale, dx, lanes as u32)
}

/// [`softmax_backward`] with an explicit number of lanes per row (a power of two in 1..=256).
pub fn softmax_backward_with_lanes(
    plan: &mut PlanBuilder,
    y: Value,
    dy: Value,
    scale: f32,
    dx: Value,
    lanes: u32,
) -> Result<()> {
    super::check_lanes(lanes)?;
    for (v, role) in [
        (y, "softmax output"),
        (dy, "∂L/∂(softmax output)"),
        (dx, "∂L/∂(softmax input)"),
    ] {
        check_f32(plan, v, role)?;
    }
    let cols = *plan.shape(y).last().unwrap_or(&0);
    if cols == 0 {
        return Err(Error::shape(
            format!("softmax output `{}`", plan.name(y)),
            "a non-empty last axis",
            format!("{:?}", plan.shape(y)),
        ));
    }
    let n = numel(plan, y);
    check_numel(plan, dy, "∂L/∂(softmax output)", n)?;
    check_numel(plan, dx, "∂L/∂(softmax input)", n)?;
    check_u32("softmax backward elements", n)?;
    let rows = n / cols;
    let p = words(&[
        check_u32("rows", rows)?,
        check_u32("cols", cols)?,
        scale.to_bits(),
        0,
    ]);
    if lanes == 1 {
        let g = grid(plan, rows, 64)?;
        return plan.dispatch(&ROWS, &[], &p, &[dx, y, dy], g);
    }
    let g = grid(plan, rows, 1)?;
    plan.dispatch(&SPEC, &[("WG", lanes as f64)], &p, &[dx, y, dy], g)
}

/// CPU twin, in f64.
pub mod cpu {
    /// `scale · y ⊙ (dy − Σ(dy ⊙ y))` for rows of `cols`.
    pub fn softmax_backward(y: &[f64], dy: &[f64], cols: usize, scale: f64) -> Vec<f64> {
        let mut dx = Vec::with_capacity(y.len());
        for (yr, gr) in y.chunks_exact(cols).zip(dy.chunks_exact(cols)) {
            let dot: f64 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
            dx.extend(yr.iter().zip(gr).map(|(a, b)| scale * a * (b - dot)));
        }
        dx
    }
}
