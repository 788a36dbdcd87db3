//! DINOv2's training forward on a [`Tape`] (the object backbone trained end to end): patch
//! embedding, `[CLS + pos₀ | patches + pos]`, pre-norm blocks with layer-scale (separate
//! query / key / value projections, GELU MLP or SwiGLU), the final LayerNorm — the same
//! computation as `hopformer::dinov2::Dinov2::forward` at the checkpoint's native position
//! grid (no interpolation: train at `image_size`), no register tokens. Weights are
//! [`Param`]s named as in the checkpoint, so a trained table saves to a file the inference
//! path loads unchanged. The twin for tests is `hopformer::dinov2::cpu_forward`.

use super::params::ParamTable;
use super::tape::{Param, ParamViews, Tape};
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
    let p = |plan: &mut PlanBuilder, name: &str| -> Result<Param> {
        views.whole(plan, &format!("{prefix}{name}"))
    };
    let pw_name = format!("{prefix}embeddings.patch_embeddings.projection.weight");
    let pw = views.whole(plan, &pw_name)?;
    let k = c.num_channels * c.patch_size * c.patch_size;
    let pw_grad = views.grad_as(plan, &pw_name, 0, &[d, k])?;
    let pb = p(plan, "embeddings.patch_embeddings.projection.bias")?;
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
    let pos = p(plan, "embeddings.position_embeddings")?;
    let pos0 = tape.param_rows(plan, pos, (0, 1, d), "dinov2.pos[0]")?;
    let pos_n = tape.param_rows(plan, pos, (1, n, d), "dinov2.pos[1:]")?;
    let cls = p(plan, "embeddings.cls_token")?;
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
        let linear =
            |plan: &mut PlanBuilder, tape: &mut Tape, x: Value, n: &str| -> Result<Value> {
                let w = p(plan, &format!("{l}{n}.weight"))?;
                let bias = p(plan, &format!("{l}{n}.bias"))?;
                tape.linear(plan, x, w, Some(bias), &format!("dinov2.{l}{n}"))
            };
        let norm = |plan: &mut PlanBuilder, tape: &mut Tape, x: Value, n: &str| -> Result<Value> {
            let gw = p(plan, &format!("{l}{n}.weight"))?;
            let gb = p(plan, &format!("{l}{n}.bias"))?;
            tape.layernorm(plan, x, gw, gb, eps, &format!("dinov2.{l}{n}"))
        };
        let h = norm(plan, tape, x, "norm1")?;
        let q = linear(plan, tape, h, "attention.attention.query")?;
        let k = linear(plan, tape, h, "attention.attention.key")?;
        let v = linear(plan, tape, h, "attention.attention.value")?;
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
        let a = linear(plan, tape, a, "attention.output.dense")?;
        let ls1 = p(plan, &format!("{l}layer_scale1.lambda1"))?;
        x = tape.add_scaled(plan, x, a, ls1, &format!("dinov2.{l}res1"))?;
        let h = norm(plan, tape, x, "norm2")?;
        let f = if c.use_swiglu_ffn {
            let gu = linear(plan, tape, h, "mlp.weights_in")?;
            let sw = tape.swiglu(plan, gu, &format!("dinov2.{l}swiglu"))?;
            linear(plan, tape, sw, "mlp.weights_out")?
        } else {
            let f = linear(plan, tape, h, "mlp.fc1")?;
            let f = tape.activation(plan, act, f, &format!("dinov2.{l}act"))?;
            linear(plan, tape, f, "mlp.fc2")?
        };
        let ls2 = p(plan, &format!("{l}layer_scale2.lambda1"))?;
        x = tape.add_scaled(plan, x, f, ls2, &format!("dinov2.{l}out"))?;
    }
    let gw = p(plan, "layernorm.weight")?;
    let gb = p(plan, "layernorm.bias")?;
    tape.layernorm(plan, x, gw, gb, eps, "dinov2.last_hidden_state")
}
