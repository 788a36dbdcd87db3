//! Fused multi-head scaled dot-product attention (self or cross), any token counts, head dim
//! up to 256; q, k, v may be separate tensors or slices of one packed projection.

use super::layout::{self, Block, CopyDesc};
use super::linear::{self, LinearVariant};
use super::{check_extent, check_f32, check_u32, softmax, words};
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
    /// Element offset of column 0 of token 0 of batch 0.
    pub off: usize,
    /// Elements between consecutive batch items.
    pub batch_stride: usize,
    /// Elements between consecutive tokens.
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
    /// Batch size B.
    pub batch: usize,
    /// Query tokens.
    pub t: usize,
    /// Key/value tokens.
    pub s: usize,
    /// Number of heads H.
    pub heads: usize,
    /// Channels per head dh (at most [`MAX_HEAD_DIM`]).
    pub head_dim: usize,
    /// Multiplies q·k before the softmax (usually 1/√head_dim).
    pub scale: f32,
    /// Where the queries are.
    pub q: Rows,
    /// Where the keys are.
    pub k: Rows,
    /// Where the values are.
    pub v: Rows,
    /// Output `(b, t, h·dh + d)` at `b·batch_stride + t·row_stride + h·dh + d` (`off` ignored).
    pub out: Rows,
}

/// How attention is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttentionPath {
    /// One fused kernel with an online softmax (any key count; no scores in memory).
    Fused,
    /// Per-head copies, scores = Q·Kᵀ and context = P·V with the given Linear variant, and a
    /// row softmax: on CPU adapters the fast Linear kernels make this far faster than the
    /// fused kernel, whose per-lane gathers and barriers llvmpipe executes slowly.
    Matmul(LinearVariant),
}

impl AttentionPath {
    /// Matmul on CPU adapters when the scores fit one binding; fused otherwise.
    pub fn for_adapter(plan: &PlanBuilder, d: &AttentionDesc) -> AttentionPath {
        let gpu = plan.gpu();
        let scores = (d.batch * d.heads * d.t * d.s * 4) as u64;
        if gpu.adapter_info().device_type == wgpu::DeviceType::Cpu
            && gpu.check_binding_size("scores", scores).is_ok()
        {
            AttentionPath::Matmul(LinearVariant::for_adapter(gpu))
        } else {
            AttentionPath::Fused
        }
    }
}

/// Records `out = softmax(scale · q kᵀ) v` per batch and head, on the adapter's path.
pub fn attention(
    plan: &mut PlanBuilder,
    d: &AttentionDesc,
    q: Value,
    k: Value,
    v: Value,
    out: Value,
) -> Result<()> {
    let path = AttentionPath::for_adapter(plan, d);
    attention_with(plan, path, d, q, k, v, out)
}

/// [`attention`] on an explicit path.
pub fn attention_with(
    plan: &mut PlanBuilder,
    path: AttentionPath,
    d: &AttentionDesc,
    q: Value,
    k: Value,
    v: Value,
    out: Value,
) -> Result<()> {
    if d.batch == 0 || d.t == 0 || d.heads == 0 {
        return Ok(());
    }
    validate(plan, d, q, k, v, out)?;
    match path {
        AttentionPath::Fused => fused(plan, d, q, k, v, out),
        AttentionPath::Matmul(variant) => via_matmul(plan, variant, d, q, k, v, out),
    }
}

/// Per-head layout [B·H, tokens, dh] ← the rows of a projection.
fn gather_heads(
    plan: &mut PlanBuilder,
    d: &AttentionDesc,
    src: Value,
    rows: &Rows,
    tokens: usize,
    dst: Value,
) -> Result<()> {
    for b in 0..d.batch {
        let cd = CopyDesc {
            batch: d.heads,
            rows: tokens,
            cols: d.head_dim,
            from: Block {
                off: rows.off + b * rows.batch_stride,
                batch_stride: d.head_dim,
                row_stride: rows.row_stride,
            },
            to: Block {
                off: b * d.heads * tokens * d.head_dim,
                batch_stride: tokens * d.head_dim,
                row_stride: d.head_dim,
            },
        };
        layout::copy2d(plan, &cd, src, dst)?;
    }
    Ok(())
}

fn via_matmul(
    plan: &mut PlanBuilder,
    variant: LinearVariant,
    d: &AttentionDesc,
    q: Value,
    k: Value,
    v: Value,
    out: Value,
) -> Result<()> {
    let (bh, dh) = (d.batch * d.heads, d.head_dim);
    let qh = plan.temp("attention.q_heads", &[bh, d.t, dh])?;
    let kh = plan.temp("attention.k_heads", &[bh, d.s, dh])?;
    let vh = plan.temp("attention.v_heads", &[bh, d.s, dh])?;
    let vt = plan.temp("attention.v_heads_t", &[bh, dh, d.s])?;
    gather_heads(plan, d, q, &d.q, d.t, qh)?;
    gather_heads(plan, d, k, &d.k, d.s, kh)?;
    gather_heads(plan, d, v, &d.v, d.s, vh)?;
    layout::transpose(plan, bh, d.s, dh, vh, vt)?;
    let scores = plan.temp("attention.scores", &[bh, d.t, d.s])?;
    linear::batched_nt(plan, variant, bh, d.t, d.s, dh, qh, kh, scores)?;
    let probs = plan.temp("attention.probs", &[bh, d.t, d.s])?;
    softmax::softmax(plan, scores, d.scale, probs)?;
    let ctx = plan.temp("attention.context_heads", &[bh, d.t, dh])?;
    linear::batched_nt(plan, variant, bh, d.t, dh, d.s, probs, vt, ctx)?;
    for b in 0..d.batch {
        let cd = CopyDesc {
            batch: d.heads,
            rows: d.t,
            cols: dh,
            from: Block {
                off: b * d.heads * d.t * dh,
                batch_stride: d.t * dh,
                row_stride: dh,
            },
            to: Block {
                off: b * d.out.batch_stride,
                batch_stride: dh,
                row_stride: d.out.row_stride,
            },
        };
        layout::copy2d(plan, &cd, ctx, out)?;
    }
    Ok(())
}

fn validate(
    plan: &PlanBuilder,
    d: &AttentionDesc,
    q: Value,
    k: Value,
    v: Value,
    out: Value,
) -> Result<()> {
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
    Ok(())
}

/// The fused kernel.
fn fused(
    plan: &mut PlanBuilder,
    d: &AttentionDesc,
    q: Value,
    k: Value,
    v: Value,
    out: Value,
) -> Result<()> {
    let p = words(&desc_words(d)?);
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

/// The fused kernels' first 16 parameter words for `d` (sizes, the q/k/v/out layouts, the
/// scale), shared with `attention_backward`, whose kernels read the same block first.
pub(crate) fn desc_words(d: &AttentionDesc) -> Result<Vec<u32>> {
    let u = check_u32;
    Ok(vec![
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
    ])
}
