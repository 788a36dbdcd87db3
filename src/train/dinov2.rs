//! DINOv2's training forward on a [`Tape`] (the object backbone trained end to end): patch
//! embedding, `[CLS + pos₀ | patches + pos]`, pre-norm blocks with layer-scale (separate
//! query / key / value projections, GELU MLP or SwiGLU), the final LayerNorm — the same
//! computation as `hopformer::dinov2::Dinov2::forward` at the checkpoint's native position
//! grid (no interpolation: train at `image_size`), no register tokens. Weights are
//! [`Param`](super::tape::Param)s named as in the checkpoint, so a trained table saves to a file the inference
//! path loads unchanged. The twin for tests is `hopformer::dinov2::cpu_forward`.

use super::params::ParamTable;
use super::tape::{ParamViews, Scope, Tape};
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Value};
use crate::hopformer::dinov2::Dinov2Config;
use crate::kernels::activation::Activation;
use crate::kernels::attention::{AttentionDesc, Rows};

/// DINOv2's trainable tensors under `prefix` (every tensor but `embeddings.mask_token`, which
/// inference never reads).
pub fn dinov2_table(c: &Dinov2Config, prefix: &str, table: &mut ParamTable) -> Result<()> {
    c.validate()?;
    for (name, shape) in c.tensor_specs() {
        if name != "embeddings.mask_token" {
            table.add(&format!("{prefix}{name}"), &shape)?;
        }
    }
    Ok(())
}

/// Records DINOv2's forward on `tape`: `pixels` [B, C, S, S] (normalised, no gradient) →
/// `last_hidden_state` [B, 1 + N, D]. `S` must be the config's `image_size` and the model
/// must have no register tokens (what training supports; the error says so otherwise).
pub fn record_dinov2(
    plan: &mut PlanBuilder,
    tape: &mut Tape,
    views: &ParamViews,
    c: &Dinov2Config,
    prefix: &str,
    pixels: Value,
) -> Result<Value> {
    let s = plan.shape(pixels).to_vec();
    if s.len() != 4 || s[1] != c.num_channels || s[2] != c.image_size || s[3] != c.image_size {
        return Err(Error::shape(
            format!("DINOv2 training input `{}`", plan.name(pixels)),
            format!(
                "[B, {}, {i}, {i}] (training runs at the native position grid, image_size)",
                c.num_channels,
                i = c.image_size
            ),
            format!("{s:?}"),
        ));
    }
    if c.num_register_tokens != 0 {
        return Err(Error::Invalid(
            "training DINOv2 with register tokens is not supported".into(),
        ));
    }
    let (b, d) = (s[0], c.hidden_size);
    let g = c.native_grid();
    let n = g * g;
    let scope = Scope { views, prefix };
    let pw_name = format!("{prefix}embeddings.patch_embeddings.projection.weight");
    let pw = views.whole(plan, &pw_name)?;
    let k = c.num_channels * c.patch_size * c.patch_size;
    let pw_grad = views.grad_as(plan, &pw_name, 0, &[d, k])?;
    let pb = scope.whole(plan, "embeddings.patch_embeddings.projection.bias")?;
    let patches = tape.patch_embed(
        plan,
        pixels,
        pw,
        pw_grad,
        pb,
        c.patch_size,
        0,
        "dinov2.patches",
    )?;
    let pos = scope.whole(plan, "embeddings.position_embeddings")?;
    let pos0 = tape.param_rows(plan, pos, (0, 1, d), "dinov2.pos[0]")?;
    let pos_n = tape.param_rows(plan, pos, (1, n, d), "dinov2.pos[1:]")?;
    let cls = scope.whole(plan, "embeddings.cls_token")?;
    let cls = tape.param_rows(plan, cls, (0, 1, d), "dinov2.cls")?;
    let cls = tape.add(plan, cls, pos0, "dinov2.cls+pos")?;
    let patches = tape.add_broadcast(plan, patches, pos_n, "dinov2.patches+pos")?;
    let mut x = tape.prepend_row(plan, cls, patches, "dinov2.tokens")?;
    let t = 1 + n;
    let heads = c.num_attention_heads;
    let dh = d / heads;
    let eps = c.layer_norm_eps;
    let act = Activation::from_name(&c.hidden_act)?;
    for i in 0..c.num_hidden_layers {
        let l = format!("encoder.layer.{i}.");
        let h = scope.layernorm(plan, tape, x, &format!("{l}norm1"), eps)?;
        let q = scope.linear(plan, tape, h, &format!("{l}attention.attention.query"))?;
        let k = scope.linear(plan, tape, h, &format!("{l}attention.attention.key"))?;
        let v = scope.linear(plan, tape, h, &format!("{l}attention.attention.value"))?;
        let desc = AttentionDesc {
            batch: b,
            t,
            s: t,
            heads,
            head_dim: dh,
            scale: 1.0 / (dh as f32).sqrt(),
            q: Rows::packed(0, t, d),
            k: Rows::packed(0, t, d),
            v: Rows::packed(0, t, d),
            out: Rows::packed(0, t, d),
        };
        let a = tape.attention(plan, &desc, (q, k, v), &format!("dinov2.{l}context"))?;
        let a = scope.linear(plan, tape, a, &format!("{l}attention.output.dense"))?;
        let ls1 = scope.whole(plan, &format!("{l}layer_scale1.lambda1"))?;
        x = tape.add_scaled(plan, x, a, ls1, &format!("dinov2.{l}res1"))?;
        let h = scope.layernorm(plan, tape, x, &format!("{l}norm2"), eps)?;
        let f = if c.use_swiglu_ffn {
            let gu = scope.linear(plan, tape, h, &format!("{l}mlp.weights_in"))?;
            let sw = tape.swiglu(plan, gu, &format!("dinov2.{l}swiglu"))?;
            scope.linear(plan, tape, sw, &format!("{l}mlp.weights_out"))?
        } else {
            let f = scope.linear(plan, tape, h, &format!("{l}mlp.fc1"))?;
            let f = tape.activation(plan, act, f, &format!("dinov2.{l}act"))?;
            scope.linear(plan, tape, f, &format!("{l}mlp.fc2"))?
        };
        let ls2 = scope.whole(plan, &format!("{l}layer_scale2.lambda1"))?;
        x = tape.add_scaled(plan, x, f, ls2, &format!("dinov2.{l}out"))?;
    }
    scope.layernorm(plan, tape, x, "layernorm", eps)
}
