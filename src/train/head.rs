//! The HOPformer head's training forward on a [`Tape`]: the same computation as
//! `hopformer::head::HopformerHead::forward` (hand MLP, W_o, the torch decoder, the residual,
//! aggregation over the token axis, LayerNorm, per-token MLP heads, the class head on the mean
//! residual token), with every weight a [`Param`](super::tape::Param) of the flat parameter tensor, named as in the
//! checkpoint (`weights-format/SPEC.md`), so a trained table saves to a file the inference path
//! loads unchanged. The head's twin for tests is `hopformer::head::cpu::forward`.

use super::params::ParamTable;
use super::tape::{ParamViews, Scope, Tape};
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Value};
use crate::hopformer::head::{self, HeadConfig, HeadOutputs, OUTPUT_TOKENS, TOKEN_HEADS};
use crate::kernels::activation::Activation;
use crate::kernels::attention::{AttentionDesc, Rows};

/// The head's trainable tensors under `prefix` (e.g. `head.`), in [`head::tensor_specs`]
/// order; each cross-attention `in_proj_weight`/`in_proj_bias` is cut into its query rows and
/// its key–value rows (two segments, so each binds as a view of its own).
pub fn head_table(c: &HeadConfig, prefix: &str, table: &mut ParamTable) -> Result<()> {
    c.validate()?;
    let w = c.width;
    for (name, shape) in head::tensor_specs(c) {
        let full = format!("{prefix}{name}");
        if name.contains("multihead_attn.in_proj") {
            table.add_rows(&full, &shape, &[0, w, 3 * w])?;
        } else {
            table.add(&full, &shape)?;
        }
    }
    Ok(())
}

/// Two Linear layers with a GELU between (`{name}.fc1`, `{name}.fc2`).
fn mlp(
    ctx: &Scope,
    plan: &mut PlanBuilder,
    tape: &mut Tape,
    x: Value,
    name: &str,
) -> Result<Value> {
    let h = ctx.linear(plan, tape, x, &format!("{name}.fc1"))?;
    let h = tape.activation(plan, Activation::Gelu, h, &format!("{name}.gelu"))?;
    ctx.linear(plan, tape, h, &format!("{name}.fc2"))
}

fn desc(c: &HeadConfig, b: usize, t: usize, s: usize, q: Rows, k: Rows, v: Rows) -> AttentionDesc {
    let dh = c.width / c.heads;
    AttentionDesc {
        batch: b,
        t,
        s,
        heads: c.heads,
        head_dim: dh,
        scale: 1.0 / (dh as f32).sqrt(),
        q,
        k,
        v,
        out: Rows::packed(0, t, c.width),
    }
}

/// One torch `TransformerDecoderLayer` (batch_first, dropout off), post-norm or pre-norm.
fn decoder_layer(
    ctx: &Scope,
    plan: &mut PlanBuilder,
    tape: &mut Tape,
    c: &HeadConfig,
    x: Value,
    mem: Value,
    i: usize,
) -> Result<Value> {
    let p = format!("decoder.layers.{i}");
    let (b, t, w) = (plan.shape(x)[0], plan.shape(x)[1], c.width);
    let s = plan.shape(mem)[1];
    let eps = c.layer_norm_eps;
    let act = Activation::from_name(&c.activation)?;
    let self_attn = |plan: &mut PlanBuilder, tape: &mut Tape, h: Value| -> Result<Value> {
        let wq = ctx.param(plan, &format!("{p}.self_attn.in_proj_weight"), 0)?;
        let bq = ctx.param(plan, &format!("{p}.self_attn.in_proj_bias"), 0)?;
        let qkv = tape.linear(plan, h, wq, Some(bq), &format!("{p}.self_attn.qkv"))?;
        let d = desc(
            c,
            b,
            t,
            t,
            Rows::packed(0, t, 3 * w),
            Rows::packed(w, t, 3 * w),
            Rows::packed(2 * w, t, 3 * w),
        );
        let a = tape.attention(plan, &d, (qkv, qkv, qkv), &format!("{p}.self_attn.context"))?;
        ctx.linear(plan, tape, a, &format!("{p}.self_attn.out_proj"))
    };
    let cross_attn = |plan: &mut PlanBuilder, tape: &mut Tape, h: Value| -> Result<Value> {
        let n = format!("{p}.multihead_attn");
        let wq = ctx.param(plan, &format!("{n}.in_proj_weight"), 0)?;
        let bq = ctx.param(plan, &format!("{n}.in_proj_bias"), 0)?;
        let wkv = ctx.param(plan, &format!("{n}.in_proj_weight"), w)?;
        let bkv = ctx.param(plan, &format!("{n}.in_proj_bias"), w)?;
        let q = tape.linear(plan, h, wq, Some(bq), &format!("{n}.q"))?;
        let kv = tape.linear(plan, mem, wkv, Some(bkv), &format!("{n}.kv"))?;
        let d = desc(
            c,
            b,
            t,
            s,
            Rows::packed(0, t, w),
            Rows::packed(0, s, 2 * w),
            Rows::packed(w, s, 2 * w),
        );
        let a = tape.attention(plan, &d, (q, kv, kv), &format!("{n}.context"))?;
        ctx.linear(plan, tape, a, &format!("{n}.out_proj"))
    };
    let ffn = |plan: &mut PlanBuilder, tape: &mut Tape, h: Value| -> Result<Value> {
        let h = ctx.linear(plan, tape, h, &format!("{p}.linear1"))?;
        let h = tape.activation(plan, act, h, &format!("{p}.act"))?;
        ctx.linear(plan, tape, h, &format!("{p}.linear2"))
    };
    let mut x = x;
    if c.norm_first {
        let h = ctx.layernorm(plan, tape, x, &format!("{p}.norm1"), eps)?;
        let a = self_attn(plan, tape, h)?;
        x = tape.add(plan, x, a, &format!("{p}.res1"))?;
        let h = ctx.layernorm(plan, tape, x, &format!("{p}.norm2"), eps)?;
        let a = cross_attn(plan, tape, h)?;
        x = tape.add(plan, x, a, &format!("{p}.res2"))?;
        let h = ctx.layernorm(plan, tape, x, &format!("{p}.norm3"), eps)?;
        let f = ffn(plan, tape, h)?;
        tape.add(plan, x, f, &format!("{p}.out"))
    } else {
        let a = self_attn(plan, tape, x)?;
        let r = tape.add(plan, x, a, &format!("{p}.res1"))?;
        x = ctx.layernorm(plan, tape, r, &format!("{p}.norm1"), eps)?;
        let a = cross_attn(plan, tape, x)?;
        let r = tape.add(plan, x, a, &format!("{p}.res2"))?;
        x = ctx.layernorm(plan, tape, r, &format!("{p}.norm2"), eps)?;
        let f = ffn(plan, tape, x)?;
        let r = tape.add(plan, x, f, &format!("{p}.res3"))?;
        ctx.layernorm(plan, tape, r, &format!("{p}.norm3"), eps)
    }
}

/// Records the head's forward on `tape`: `object_tokens` [B, T, object_dim] and
/// `hand_tokens` [B, S, hand_dim] (inputs, no gradient) → the raw outputs; `mean_weights`
/// holds 1/T, \[T\].
#[allow(clippy::too_many_arguments)]
pub fn record_head(
    plan: &mut PlanBuilder,
    tape: &mut Tape,
    views: &ParamViews,
    c: &HeadConfig,
    prefix: &str,
    object_tokens: Value,
    hand_tokens: Value,
    mean_weights: Value,
) -> Result<HeadOutputs> {
    let b = match plan.shape(object_tokens) {
        [b, t, d] if *t == c.object_tokens && *d == c.object_dim => *b,
        s => {
            return Err(Error::shape(
                format!("object tokens `{}`", plan.name(object_tokens)),
                format!("[B, {}, {}]", c.object_tokens, c.object_dim),
                format!("{s:?}"),
            ))
        }
    };
    match plan.shape(hand_tokens) {
        [hb, _, d] if *hb == b && *d == c.hand_dim => {}
        s => {
            return Err(Error::shape(
                format!("hand tokens `{}`", plan.name(hand_tokens)),
                format!("[{b}, S, {}]", c.hand_dim),
                format!("{s:?}"),
            ))
        }
    }
    let ctx = Scope { views, prefix };
    let x_h = mlp(&ctx, plan, tape, hand_tokens, "hand_mlp")?;
    let x_o = ctx.linear(plan, tape, object_tokens, "w_o")?;
    let mut x = x_o;
    for i in 0..c.layers {
        x = decoder_layer(&ctx, plan, tape, c, x, x_h, i)?;
    }
    let res = tape.add(plan, x, x_o, "head.residual")?;
    let rt = tape.transpose(plan, res, "head.residual_t")?;
    let mut a = ctx.linear(plan, tape, rt, "aggregation.fc1")?;
    if c.aggregation_hidden.is_some() {
        let g = tape.activation(plan, Activation::Gelu, a, "head.aggregation.gelu")?;
        a = ctx.linear(plan, tape, g, "aggregation.fc2")?;
    }
    let z = tape.transpose(plan, a, "head.aggregated")?;
    debug_assert_eq!(plan.shape(z)[1], OUTPUT_TOKENS);
    let z = ctx.layernorm(plan, tape, z, "norm", c.layer_norm_eps)?;
    let names: Vec<String> = TOKEN_HEADS
        .iter()
        .map(|h| format!("head.{}.tokens", h.0))
        .collect();
    let counts: Vec<(usize, &str)> = TOKEN_HEADS
        .iter()
        .zip(&names)
        .map(|(h, n)| (h.2, n.as_str()))
        .collect();
    let parts = tape.split_tokens(plan, z, &counts)?;
    let mut tokens = Vec::with_capacity(TOKEN_HEADS.len());
    for ((name, ..), sel) in TOKEN_HEADS.iter().zip(parts) {
        tokens.push(mlp(&ctx, plan, tape, sel, &format!("heads.{name}"))?);
    }
    let mean = tape.mean_tokens(plan, res, mean_weights, "head.object_mean")?;
    let class_logits = mlp(&ctx, plan, tape, mean, "class_head")?;
    let tokens: [Value; 9] = tokens
        .try_into()
        .map_err(|_| Error::Invalid("head count".into()))?;
    Ok(HeadOutputs {
        tokens,
        class_logits,
    })
}
