//! Fused multi-head scaled dot-product attention (self or cross), any token counts, head dim
//! up to 256; q, k, v may be separate tensors or slices of one packed projection.

use super::{check_extent, check_f32, check_u32, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/attention.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/attention.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "attention",
    source: SOURCE,
    entry: "attention",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
        Access::Read,
    ],
};

/// Largest head dimension the kernel holds per workgroup (4 values × 64 threads).
pub const MAX_HEAD_DIM: usize = 256;

/// Where a projection's rows are: element `(b, t, h·dh + d)` is at
/// `off + b·batch_stride + t·row_stride + h·dh + d`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rows {
    pub off: usize,
    pub batch_stride: usize,
    pub row_stride: usize,
}

impl Rows {
    /// Rows of width `width` starting at column `col` of a contiguous `[B, T, row_width]` tensor.
    pub fn packed(col: usize, tokens: usize, row_width: usize) -> Rows {
        Rows {
            off: col,
            batch_stride: tokens * row_width,
            row_stride: row_width,
        }
    }
}

/// Shapes of one attention call.
#[derive(Clone, Copy, Debug)]
pub struct AttentionDesc {
    pub batch: usize,
    /// Query tokens.
    pub t: usize,
    /// Key/value tokens.
    pub s: usize,
    pub heads: usize,
    pub head_dim: usize,
    /// Multiplies q·k before the softmax (usually 1/√head_dim).
    pub scale: f32,
    pub q: Rows,
    pub k: Rows,
    pub v: Rows,
    /// Output `(b, t, h·dh + d)` at `b·batch_stride + t·row_stride + h·dh + d` (`off` ignored).
    pub out: Rows,
}

/// Records `out = softmax(scale · q kᵀ) v` per batch and head.
pub fn attention(
    plan: &mut PlanBuilder,
    d: &AttentionDesc,
    q: Value,
    k: Value,
    v: Value,
    out: Value,
) -> Result<()> {
    if d.batch == 0 || d.t == 0 || d.heads == 0 {
        return Ok(());
    }
    if d.s == 0 || d.head_dim == 0 || d.head_dim > MAX_HEAD_DIM {
        return Err(Error::Invalid(format!(
            "attention needs at least one key and a head dim in 1..={MAX_HEAD_DIM}; got {} keys, head dim {}",
            d.s, d.head_dim
        )));
    }
    for (val, role) in [
        (q, "query"),
        (k, "key"),
        (v, "value"),
        (out, "attention output"),
    ] {
        check_f32(plan, val, role)?;
    }
    let width = d.heads * d.head_dim;
    let last = |r: &Rows, tokens: usize| {
        r.off + (d.batch - 1) * r.batch_stride + (tokens - 1) * r.row_stride + width - 1
    };
    check_extent(plan, q, "query", last(&d.q, d.t))?;
    check_extent(plan, k, "key", last(&d.k, d.s))?;
    check_extent(plan, v, "value", last(&d.v, d.s))?;
    check_extent(
        plan,
        out,
        "attention output",
        last(&Rows { off: 0, ..d.out }, d.t),
    )?;
    let lim = plan.gpu().limits().max_compute_workgroups_per_dimension as usize;
    if d.t > lim || d.heads > lim || d.batch > lim {
        return Err(Error::Invalid(format!(
            "attention grid {}×{}×{} exceeds the adapter's {lim} workgroups per dimension",
            d.t, d.heads, d.batch
        )));
    }
    let u = check_u32;
    let p = words(&[
        u("query tokens", d.t)?,
        u("key tokens", d.s)?,
        u("heads", d.heads)?,
        u("head dim", d.head_dim)?,
        u("q offset", d.q.off)?,
        u("q batch stride", d.q.batch_stride)?,
        u("q row stride", d.q.row_stride)?,
        u("k offset", d.k.off)?,
        u("k batch stride", d.k.batch_stride)?,
        u("k row stride", d.k.row_stride)?,
        u("v offset", d.v.off)?,
        u("v batch stride", d.v.batch_stride)?,
        u("v row stride", d.v.row_stride)?,
        u("out batch stride", d.out.batch_stride)?,
        u("out row stride", d.out.row_stride)?,
        d.scale.to_bits(),
    ]);
    plan.dispatch(
        &SPEC,
        &[],
        &p,
        &[out, q, k, v],
        [d.t as u32, d.heads as u32, d.batch as u32],
    )
}

/// CPU twin.
pub mod cpu {
    use super::AttentionDesc;

    /// Writes the attention output elements that `d` addresses into `out`.
    pub fn attention(d: &AttentionDesc, q: &[f32], k: &[f32], v: &[f32], out: &mut [f32]) {
        let dh = d.head_dim;
        for b in 0..d.batch {
            for h in 0..d.heads {
                for t in 0..d.t {
                    let qb = d.q.off + b * d.q.batch_stride + t * d.q.row_stride + h * dh;
                    let scores: Vec<f64> = (0..d.s)
                        .map(|s| {
                            let kb = d.k.off + b * d.k.batch_stride + s * d.k.row_stride + h * dh;
                            d.scale as f64
                                * (0..dh)
                                    .map(|i| q[qb + i] as f64 * k[kb + i] as f64)
                                    .sum::<f64>()
                        })
                        .collect();
                    let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let e: Vec<f64> = scores.iter().map(|x| (x - m).exp()).collect();
                    let z: f64 = e.iter().sum();
                    let ob = b * d.out.batch_stride + t * d.out.row_stride + h * dh;
                    for i in 0..dh {
                        let acc: f64 = (0..d.s)
                            .map(|s| {
                                e[s] * v[d.v.off
                                    + b * d.v.batch_stride
                                    + s * d.v.row_stride
                                    + h * dh
                                    + i] as f64
                            })
                            .sum();
                        out[ob + i] = (acc / z) as f32;
                    }
                }
            }
        }
    }
}
