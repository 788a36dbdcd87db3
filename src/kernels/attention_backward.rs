//! Backward of multi-head scaled dot-product attention ([`attention`](super::attention)): from
//! q, k, v and ∂L/∂out to ∂L/∂q, ∂L/∂k, ∂L/∂v, for the same [`AttentionDesc`] (layouts, heads,
//! scale, the [`Rows`] packing). The probabilities are recomputed, as FlashAttention does; the
//! forward's output is not needed.
//!
//! Both forward paths compute the same function, so one backward serves both; it comes on two
//! paths of its own, chosen like the forward's ([`AttentionPath::for_adapter`]):
//!
//! * [`AttentionPath::Fused`]: two kernels, one workgroup per query row (∂q, and each row's
//!   log-sum-exp and `D_t = Σ_s P_ts dP_ts`) and one per key row (∂k, ∂v); no scores in memory.
//! * [`AttentionPath::Matmul`]: scores, probabilities and `dP = dO Vᵀ` as `[B, H, T, S]`
//!   tensors with `matmul` (strided straight from the projections, whatever the Linear variant
//!   named), [`softmax_backward`](super::softmax_backward), two transposes, and three more
//!   matmuls writing ∂q, ∂k, ∂v in place.
//!
//! ∂L/∂out is laid out as the forward's output (`d.out`, offset ignored); each gradient has its
//! own [`Rows`] ([`GradRows`]), so the gradients of a packed `[q | k | v]` projection can go into
//! one tensor at the inputs' offsets. Every element a gradient's rows address is written (no
//! accumulation into existing values).

use super::attention::{AttentionDesc, AttentionPath, Rows, MAX_HEAD_DIM};
use super::matmul::{self, BLayout, MatmulDesc, Strides};
use super::{check_extent, check_f32, check_u32, layout, softmax, softmax_backward, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/attention_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/attention_backward.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};

const BACKWARD_Q: KernelSpec = KernelSpec {
    family: "attention_backward",
    source: SOURCE,
    entry: "attention_backward_q",
    bindings: &[U, W, W, X, X, R, R, R, R],
};
const BACKWARD_KV: KernelSpec = KernelSpec {
    family: "attention_backward",
    source: SOURCE,
    entry: "attention_backward_kv",
    bindings: &[U, X, X, W, W, R, R, R, R, R],
};

/// Where the gradients go: element `(b, t, h·dh + d)` of ∂q at
/// `dq.off + b·dq.batch_stride + t·dq.row_stride + h·dh + d`, and so on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GradRows {
    /// ∂L/∂q (T rows per batch item).
    pub dq: Rows,
    /// ∂L/∂k (S rows per batch item).
    pub dk: Rows,
    /// ∂L/∂v (S rows per batch item).
    pub dv: Rows,
}

impl GradRows {
    /// Gradients laid out as the inputs are: `dq = d.q`, `dk = d.k`, `dv = d.v`.
    pub fn like_inputs(d: &AttentionDesc) -> GradRows {
        GradRows {
            dq: d.q,
            dk: d.k,
            dv: d.v,
        }
    }
}

/// Records ∂L/∂q → `dq`, ∂L/∂k → `dk`, ∂L/∂v → `dv` for `out = attention(q, k, v)` described
/// by `d`, given `d_out` = ∂L/∂out, on the adapter's path.
#[allow(clippy::too_many_arguments)]
pub fn attention_backward(
    plan: &mut PlanBuilder,
    d: &AttentionDesc,
    g: &GradRows,
    q: Value,
    k: Value,
    v: Value,
    d_out: Value,
    dq: Value,
    dk: Value,
    dv: Value,
) -> Result<()> {
    let path = AttentionPath::for_adapter(plan, d);
    attention_backward_with(plan, path, d, g, q, k, v, d_out, dq, dk, dv)
}

/// [`attention_backward`] on an explicit path (the Linear variant of
/// [`AttentionPath::Matmul`] is not used: that path runs the `matmul` kernel).
#[allow(clippy::too_many_arguments)]
pub fn attention_backward_with(
    plan: &mut PlanBuilder,
    path: AttentionPath,
    d: &AttentionDesc,
    g: &GradRows,
    q: Value,
    k: Value,
    v: Value,
    d_out: Value,
    dq: Value,
    dk: Value,
    dv: Value,
) -> Result<()> {
    if d.batch == 0 || d.t == 0 || d.heads == 0 {
        return Ok(());
    }
    validate(plan, d, g, [q, k, v, d_out, dq, dk, dv])?;
    match path {
        AttentionPath::Fused => fused(plan, d, g, [q, k, v, d_out, dq, dk, dv]),
        AttentionPath::Matmul(_) => via_matmul(plan, d, g, [q, k, v, d_out, dq, dk, dv]),
    }
}

fn validate(plan: &PlanBuilder, d: &AttentionDesc, g: &GradRows, t: [Value; 7]) -> Result<()> {
    if d.s == 0 || d.head_dim == 0 || d.head_dim > MAX_HEAD_DIM {
        return Err(Error::Invalid(format!(
            "attention backward needs at least one key and a head dim in 1..={MAX_HEAD_DIM}; got {} keys, head dim {}",
            d.s, d.head_dim
        )));
    }
    let width = d.heads * d.head_dim;
    let last = |r: &Rows, tokens: usize| {
        r.off + (d.batch - 1) * r.batch_stride + (tokens - 1) * r.row_stride + width - 1
    };
    let out_rows = Rows { off: 0, ..d.out };
    let roles = [
        ("query", d.q, d.t),
        ("key", d.k, d.s),
        ("value", d.v, d.s),
        ("∂L/∂(attention output)", out_rows, d.t),
        ("∂L/∂query", g.dq, d.t),
        ("∂L/∂key", g.dk, d.s),
        ("∂L/∂value", g.dv, d.s),
    ];
    for (val, (role, rows, tokens)) in t.iter().zip(roles) {
        check_f32(plan, *val, role)?;
        check_extent(plan, *val, role, last(&rows, tokens))?;
    }
    let lim = plan.gpu().limits().max_compute_workgroups_per_dimension as usize;
    if d.t.max(d.s) > lim || d.heads > lim || d.batch > lim {
        return Err(Error::Invalid(format!(
            "attention backward grid {}×{}×{} exceeds the adapter's {lim} workgroups per dimension",
            d.t.max(d.s),
            d.heads,
            d.batch
        )));
    }
    Ok(())
}

fn fused(plan: &mut PlanBuilder, d: &AttentionDesc, g: &GradRows, t: [Value; 7]) -> Result<()> {
    let [q, k, v, d_out, dq, dk, dv] = t;
    let u = check_u32;
    let mut w = super::attention::desc_words(d)?;
    w.extend([
        u("dq offset", g.dq.off)?,
        u("dq batch stride", g.dq.batch_stride)?,
        u("dq row stride", g.dq.row_stride)?,
        u("dk offset", g.dk.off)?,
        u("dk batch stride", g.dk.batch_stride)?,
        u("dk row stride", g.dk.row_stride)?,
        u("dv offset", g.dv.off)?,
        u("dv batch stride", g.dv.batch_stride)?,
        u("dv row stride", g.dv.row_stride)?,
        0,
        0,
        0,
    ]);
    let p = words(&w);
    let stats = plan.temp("attention_backward.row_stats", &[d.batch, d.heads, d.t, 2])?;
    plan.dispatch(
        &BACKWARD_Q,
        &[],
        &p,
        &[dq, stats, q, k, v, d_out],
        [d.t as u32, d.heads as u32, d.batch as u32],
    )?;
    plan.dispatch(
        &BACKWARD_KV,
        &[],
        &p,
        &[dk, dv, q, k, v, d_out, stats],
        [d.s as u32, d.heads as u32, d.batch as u32],
    )
}

/// Strides of head `h` of batch item `b` of a projection's rows, for `matmul`.
fn head_strides(r: &Rows, dh: usize) -> Strides {
    Strides {
        off: r.off,
        row_stride: r.row_stride,
        batch_outer: r.batch_stride,
        batch_inner: dh,
    }
}

fn via_matmul(
    plan: &mut PlanBuilder,
    d: &AttentionDesc,
    g: &GradRows,
    t: [Value; 7],
) -> Result<()> {
    let [q, k, v, d_out, dq, dk, dv] = t;
    let (bh, dh) = (d.batch * d.heads, d.head_dim);
    let shape = [d.batch, d.heads, d.t, d.s];
    let scores_strides = Strides {
        off: 0,
        row_stride: d.s,
        batch_outer: d.heads * d.t * d.s,
        batch_inner: d.t * d.s,
    };
    let st_strides = Strides {
        off: 0,
        row_stride: d.t,
        batch_outer: d.heads * d.t * d.s,
        batch_inner: d.t * d.s,
    };
    let desc = |m, n, kk, b_layout, a, b, c| MatmulDesc {
        m,
        n,
        k: kk,
        batch_outer: d.batch,
        batch_inner: d.heads,
        b_layout,
        a,
        b,
        c,
        bias_off: 0,
    };
    let (sq, sk, sv) = (
        head_strides(&d.q, dh),
        head_strides(&d.k, dh),
        head_strides(&d.v, dh),
    );
    let so = head_strides(&Rows { off: 0, ..d.out }, dh);
    let scores = plan.temp("attention_backward.scores", &shape)?;
    let sd = desc(d.t, d.s, dh, BLayout::NK, sq, sk, scores_strides);
    matmul::matmul(plan, &sd, q, k, None, scores)?;
    let probs = plan.temp("attention_backward.probs", &shape)?;
    softmax::softmax(plan, scores, d.scale, probs)?;
    let dp = plan.temp("attention_backward.d_probs", &shape)?;
    let pd = desc(d.t, d.s, dh, BLayout::NK, so, sv, scores_strides);
    matmul::matmul(plan, &pd, d_out, v, None, dp)?;
    // ∂L/∂(q·kᵀ), the scale included.
    let ds = plan.temp("attention_backward.d_scores", &shape)?;
    softmax_backward::softmax_backward(plan, probs, dp, d.scale, ds)?;
    let qd = desc(
        d.t,
        dh,
        d.s,
        BLayout::KN,
        scores_strides,
        sk,
        head_strides(&g.dq, dh),
    );
    matmul::matmul(plan, &qd, ds, k, None, dq)?;
    let ds_t = plan.temp(
        "attention_backward.d_scores_t",
        &[d.batch, d.heads, d.s, d.t],
    )?;
    layout::transpose(plan, bh, d.t, d.s, ds, ds_t)?;
    let kd = desc(
        d.s,
        dh,
        d.t,
        BLayout::KN,
        st_strides,
        sq,
        head_strides(&g.dk, dh),
    );
    matmul::matmul(plan, &kd, ds_t, q, None, dk)?;
    let probs_t = plan.temp("attention_backward.probs_t", &[d.batch, d.heads, d.s, d.t])?;
    layout::transpose(plan, bh, d.t, d.s, probs, probs_t)?;
    let vd = desc(
        d.s,
        dh,
        d.t,
        BLayout::KN,
        st_strides,
        so,
        head_strides(&g.dv, dh),
    );
    matmul::matmul(plan, &vd, probs_t, d_out, None, dv)
}

/// CPU twin, in f64.
pub mod cpu {
    use super::{AttentionDesc, GradRows};

    /// Writes the elements of ∂q, ∂k, ∂v that `g` addresses; `d_out` is laid out as `d.out`
    /// (offset ignored). Other elements of `dq`, `dk`, `dv` are untouched.
    #[allow(clippy::too_many_arguments)]
    pub fn attention_backward(
        d: &AttentionDesc,
        g: &GradRows,
        q: &[f64],
        k: &[f64],
        v: &[f64],
        d_out: &[f64],
        dq: &mut [f64],
        dk: &mut [f64],
        dv: &mut [f64],
    ) {
        let dh = d.head_dim;
        let scale = d.scale as f64;
        for b in 0..d.batch {
            for h in 0..d.heads {
                let at = |r: &crate::kernels::attention::Rows, i: usize| {
                    r.off + b * r.batch_stride + i * r.row_stride + h * dh
                };
                let ob = |t: usize| b * d.out.batch_stride + t * d.out.row_stride + h * dh;
                let mut gk = vec![0.0; d.s * dh];
                let mut gv = vec![0.0; d.s * dh];
                for t in 0..d.t {
                    let (qb, o) = (at(&d.q, t), ob(t));
                    let scores: Vec<f64> = (0..d.s)
                        .map(|s| {
                            let kb = at(&d.k, s);
                            scale * (0..dh).map(|i| q[qb + i] * k[kb + i]).sum::<f64>()
                        })
                        .collect();
                    let m = scores.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
                    let e: Vec<f64> = scores.iter().map(|x| (x - m).exp()).collect();
                    let z: f64 = e.iter().sum();
                    let pr: Vec<f64> = e.iter().map(|x| x / z).collect();
                    let dp: Vec<f64> = (0..d.s)
                        .map(|s| {
                            let vb = at(&d.v, s);
                            (0..dh).map(|i| d_out[o + i] * v[vb + i]).sum::<f64>()
                        })
                        .collect();
                    let dd: f64 = pr.iter().zip(&dp).map(|(a, b)| a * b).sum();
                    let dqb = at(&g.dq, t);
                    for i in 0..dh {
                        dq[dqb + i] = 0.0;
                    }
                    for s in 0..d.s {
                        let ds = pr[s] * (dp[s] - dd) * scale;
                        let kb = at(&d.k, s);
                        for i in 0..dh {
                            dq[dqb + i] += ds * k[kb + i];
                            gk[s * dh + i] += ds * q[qb + i];
                            gv[s * dh + i] += pr[s] * d_out[o + i];
                        }
                    }
                }
                for s in 0..d.s {
                    let (kb, vb) = (at(&g.dk, s), at(&g.dv, s));
                    dk[kb..kb + dh].copy_from_slice(&gk[s * dh..(s + 1) * dh]);
                    dv[vb..vb + dh].copy_from_slice(&gv[s * dh..(s + 1) * dh]);
                }
            }
        }
    }
}
