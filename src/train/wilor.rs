//! WiLoR's ViT (the hand backbone) trained end to end on a [`Tape`]: the padded patch
//! embedding, `patches + pos_embed[1:] + pos_embed[0]`, the MANO query tokens prepended, the
//! pre-norm timm blocks (packed `attn.qkv`, GELU MLP, no layer-scale), `last_norm`, and the
//! patch tokens after the query tokens — the computation of `hopformer::wilor::WilorVit::
//! forward` (its twin: `hopformer::wilor::cpu_forward`).
//!
//! The MANO query tokens (`pose_emb(init_hand_pose)`, `shape_emb(init_betas)`,
//! `cam_emb(init_cam)`) depend on weights only; they stay **frozen** at the loaded model's
//! values: those embeddings, the `init_*` buffers and WiLoR's own MANO heads (`decpose`,
//! `decshape`, `deccam`, which HOPformer does not read) are not in the trained table, so a
//! saved checkpoint keeps the base model's and inference computes the same query tokens.
//! Every other tensor is a [`Param`](super::tape::Param) named as in the checkpoint.

use super::params::ParamTable;
use super::tape::{ParamViews, Scope, Tape};
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Value};
use crate::hopformer::wilor::WilorVitConfig;
use crate::kernels::activation::Activation;
use crate::kernels::attention::{AttentionDesc, Rows};

/// Tensors of WiLoR's ViT that training leaves frozen (see the module documentation).
fn frozen(name: &str) -> bool {
    [
        "pose_emb.",
        "shape_emb.",
        "cam_emb.",
        "init_",
        "decpose.",
        "decshape.",
        "deccam.",
    ]
    .iter()
    .any(|p| name.starts_with(p))
}

/// The hand backbone's trainable tensors under `prefix` (e.g. `hand_backbone.`), in
/// `WilorVitConfig::tensor_specs` order, without the frozen MANO-token tensors.
pub fn wilor_table(c: &WilorVitConfig, prefix: &str, table: &mut ParamTable) -> Result<()> {
    c.validate()?;
    for (name, shape) in c.tensor_specs() {
        if !frozen(&name) {
            table.add(&format!("{prefix}{name}"), &shape)?;
        }
    }
    Ok(())
}

/// Records the hand backbone's forward on `tape`: `pixels` [B, 3, img_h, img_w] (normalised
/// hand views, no gradient) → the hand tokens [B, gh·gw, D] after `last_norm`.
/// `mano_tokens` is the frozen [R, D] of query tokens (`WilorVit::mano_query_tokens`), which
/// a config with `mano_tokens: true` needs and one without must not get.
pub fn record_wilor(
    plan: &mut PlanBuilder,
    tape: &mut Tape,
    views: &ParamViews,
    c: &WilorVitConfig,
    prefix: &str,
    pixels: Value,
    mano_tokens: Option<Value>,
) -> Result<Value> {
    let s = plan.shape(pixels).to_vec();
    if s.len() != 4 || s[1] != 3 || s[2] != c.img_h || s[3] != c.img_w {
        return Err(Error::shape(
            format!("WiLoR training input `{}`", plan.name(pixels)),
            format!("[B, 3, {}, {}]", c.img_h, c.img_w),
            format!("{s:?}"),
        ));
    }
    let (b, d, n) = (s[0], c.dim, c.tokens());
    let pre = c.mano_token_count();
    match (pre, mano_tokens) {
        (0, None) => {}
        (r, Some(v)) if r > 0 && plan.shape(v).iter().product::<usize>() == r * d => {}
        (r, v) => {
            return Err(Error::shape(
                "WiLoR training: MANO query tokens",
                if r == 0 {
                    "none (mano_tokens: false)".to_string()
                } else {
                    format!("[{r}, {d}]")
                },
                format!("{:?}", v.map(|v| plan.shape(v).to_vec())),
            ))
        }
    }
    let scope = Scope { views, prefix };
    let pw_name = format!("{prefix}patch_embed.proj.weight");
    let pw = views.whole(plan, &pw_name)?;
    let pw_grad = views.grad_as(plan, &pw_name, 0, &[d, 3 * c.patch * c.patch])?;
    let pb = scope.whole(plan, "patch_embed.proj.bias")?;
    let patches = tape.patch_embed(
        plan,
        pixels,
        pw,
        pw_grad,
        pb,
        c.patch,
        c.padding,
        "wilor.patches",
    )?;
    let pos = scope.whole(plan, "pos_embed")?;
    let pos0 = tape.param_rows(plan, pos, (0, 1, d), "wilor.pos[0]")?;
    let pos_n = tape.param_rows(plan, pos, (1, n, d), "wilor.pos[1:]")?;
    let x = tape.add_broadcast(plan, patches, pos_n, "wilor.patches+pos[1:]")?;
    let x = tape.add_broadcast(plan, x, pos0, "wilor.patches+pos")?;
    let mut x = match mano_tokens {
        Some(m) => tape.prepend_row(plan, m, x, "wilor.tokens")?,
        None => x,
    };
    let t = pre + n;
    let heads = c.heads;
    let dh = d / heads;
    for i in 0..c.depth {
        let l = format!("blocks.{i}.");
        let h = scope.layernorm(plan, tape, x, &format!("{l}norm1"), c.eps)?;
        let qkv = scope.linear(plan, tape, h, &format!("{l}attn.qkv"))?;
        let desc = AttentionDesc {
            batch: b,
            t,
            s: t,
            heads,
            head_dim: dh,
            scale: 1.0 / (dh as f32).sqrt(),
            q: Rows::packed(0, t, 3 * d),
            k: Rows::packed(d, t, 3 * d),
            v: Rows::packed(2 * d, t, 3 * d),
            out: Rows::packed(0, t, d),
        };
        let a = tape.attention(plan, &desc, (qkv, qkv, qkv), &format!("wilor.{l}context"))?;
        let a = scope.linear(plan, tape, a, &format!("{l}attn.proj"))?;
        x = tape.add(plan, x, a, &format!("wilor.{l}res1"))?;
        let h = scope.layernorm(plan, tape, x, &format!("{l}norm2"), c.eps)?;
        let f = scope.linear(plan, tape, h, &format!("{l}mlp.fc1"))?;
        let f = tape.activation(plan, Activation::Gelu, f, &format!("wilor.{l}gelu"))?;
        let f = scope.linear(plan, tape, f, &format!("{l}mlp.fc2"))?;
        x = tape.add(plan, x, f, &format!("wilor.{l}res2"))?;
    }
    let y = scope.layernorm(plan, tape, x, "last_norm", c.eps)?;
    if pre == 0 {
        return Ok(y);
    }
    tape.slice_tokens(plan, y, pre, n, "wilor.hand_tokens")
}
