//! Backward of [`layernorm`](super::layernorm) over the last axis: from x, γ, eps and ∂L/∂y to
//! ∂L/∂x (per row), ∂L/∂γ and ∂L/∂β (column sums over every row, deterministic: per-chunk
//! partial sums of [`CHUNK_ROWS`] rows, then the chunks in order; no atomics). β does not
//! enter the backward, so it is not an argument.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/layernorm_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/layernorm_backward.wgsl");

/// Rows summed by one invocation of the column reduction (below lavapipe's 65,535-iteration
/// loop limit); the chunks are then summed in order.
pub const CHUNK_ROWS: usize = 1024;

/// Most chunks the final column sum loops over (the loop limit): R ≤ 65,535 · [`CHUNK_ROWS`].
const MAX_CHUNKS: usize = 65_535;

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};

const fn spec(entry: &'static str, bindings: &'static [Access]) -> KernelSpec {
    KernelSpec {
        family: "layernorm_backward",
        source: SOURCE,
        entry,
        bindings,
    }
}
const DX: KernelSpec = spec("layernorm_backward", &[U, W, W, X, X, X, R, R, R]);
const DX_ROWS: KernelSpec = spec("layernorm_backward_rows", &[U, W, W, X, X, X, R, R, R]);
const PARTIAL: KernelSpec = spec(
    "layernorm_backward_partial",
    &[U, X, X, W, X, X, R, X, R, R],
);
const FINISH: KernelSpec = spec(
    "layernorm_backward_finish",
    &[U, X, X, X, W, W, X, X, X, X, R],
);

/// Records ∂L/∂x → `dx` (the shape of `x`), ∂L/∂γ → `dgamma` \[C\] and ∂L/∂β → `dbeta` \[C\]
/// for `y = layernorm(x, γ, β, eps)` over the last axis C of `x`, given `dy` = ∂L/∂y.
#[allow(clippy::too_many_arguments)]
pub fn layernorm_backward(
    plan: &mut PlanBuilder,
    x: Value,
    gamma: Value,
    eps: f32,
    dy: Value,
    dx: Value,
    dgamma: Value,
    dbeta: Value,
) -> Result<()> {
    let lanes = super::row_lanes(plan);
    layernorm_backward_with_lanes(plan, x, gamma, eps, dy, dx, dgamma, dbeta, lanes as u32)
}

/// [`layernorm_backward`] with an explicit number of lanes per row for ∂L/∂x (a power of two
/// in 1..=256; 1 is one row per invocation).
#[allow(clippy::too_many_arguments)]
pub fn layernorm_backward_with_lanes(
    plan: &mut PlanBuilder,
    x: Value,
    gamma: Value,
    eps: f32,
    dy: Value,
    dx: Value,
    dgamma: Value,
    dbeta: Value,
    lanes: u32,
) -> Result<()> {
    super::check_lanes(lanes)?;
    for (v, role) in [
        (x, "LayerNorm input"),
        (gamma, "LayerNorm weight"),
        (dy, "∂L/∂(LayerNorm output)"),
        (dx, "∂L/∂(LayerNorm input)"),
        (dgamma, "∂L/∂(LayerNorm weight)"),
        (dbeta, "∂L/∂(LayerNorm bias)"),
    ] {
        check_f32(plan, v, role)?;
    }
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
    check_numel(plan, dy, "∂L/∂(LayerNorm output)", n)?;
    check_numel(plan, dx, "∂L/∂(LayerNorm input)", n)?;
    check_numel(plan, dgamma, "∂L/∂(LayerNorm weight)", cols)?;
    check_numel(plan, dbeta, "∂L/∂(LayerNorm bias)", cols)?;
    let rows = n / cols;
    if rows == 0 {
        return Err(Error::shape(
            format!("LayerNorm input `{}`", plan.name(x)),
            "at least one row",
            format!("{:?}", plan.shape(x)),
        ));
    }
    let chunks = rows.div_ceil(CHUNK_ROWS);
    if chunks > MAX_CHUNKS {
        return Err(Error::Invalid(format!(
            "LayerNorm backward over {rows} rows exceeds the supported {}",
            MAX_CHUNKS * CHUNK_ROWS
        )));
    }
    check_u32("LayerNorm backward elements", n)?;
    check_u32("LayerNorm backward partial sums", 2 * chunks * cols)?;
    let p = words(&[
        check_u32("rows", rows)?,
        check_u32("cols", cols)?,
        eps.to_bits(),
        CHUNK_ROWS as u32,
        chunks as u32,
        0,
        0,
        0,
    ]);
    let stats = plan.temp("layernorm_backward.stats", &[rows, 2])?;
    if lanes == 1 {
        let g = grid(plan, rows, 64)?;
        plan.dispatch(&DX_ROWS, &[], &p, &[dx, stats, x, gamma, dy], g)?;
    } else {
        let g = grid(plan, rows, 1)?;
        plan.dispatch(
            &DX,
            &[("WG", lanes as f64)],
            &p,
            &[dx, stats, x, gamma, dy],
            g,
        )?;
    }
    let partial = plan.temp("layernorm_backward.partial", &[chunks, 2, cols])?;
    let g = grid(plan, chunks * cols, 64)?;
    plan.dispatch(&PARTIAL, &[], &p, &[partial, x, dy, stats], g)?;
    let g = grid(plan, cols, 64)?;
    plan.dispatch(&FINISH, &[], &p, &[dgamma, dbeta, partial], g)
}

/// CPU twin, in f64.
pub mod cpu {
    /// LayerNorm's gradients for rows of `gamma.len()`: `(dx, dgamma, dbeta)`.
    pub fn layernorm_backward(
        x: &[f64],
        gamma: &[f64],
        eps: f64,
        dy: &[f64],
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let c = gamma.len();
        let n = c as f64;
        let mut dx = Vec::with_capacity(x.len());
        let mut dgamma = vec![0.0; c];
        let mut dbeta = vec![0.0; c];
        for (row, g_row) in x.chunks_exact(c).zip(dy.chunks_exact(c)) {
            let mean = row.iter().sum::<f64>() / n;
            let var = row.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            let r = 1.0 / (var + eps).sqrt();
            let xh: Vec<f64> = row.iter().map(|v| (v - mean) * r).collect();
            let g: Vec<f64> = g_row.iter().zip(gamma).map(|(d, w)| d * w).collect();
            let mg = g.iter().sum::<f64>() / n;
            let mgx = g.iter().zip(&xh).map(|(a, b)| a * b).sum::<f64>() / n;
            for i in 0..c {
                dx.push(r * (g[i] - mg - xh[i] * mgx));
                dgamma[i] += g_row[i] * xh[i];
                dbeta[i] += g_row[i];
            }
        }
        (dx, dgamma, dbeta)
    }
}
