//! DINOv2 (the object backbone) with the transformers implementation's semantics:
//! patch embedding, CLS and register tokens, bicubic position-embedding interpolation for other
//! input sizes, pre-norm blocks with layer-scale, GELU MLP or SwiGLU, final LayerNorm.
//! Output = `last_hidden_state` [B, 1 + R + gh·gw, D]: CLS, registers, then patch tokens
//! (HOPformer's object tokens are the normalised patch tokens).
//!
//! Loads the model hub's checkpoint names (`encoder.layer.N.attention.attention.query`, SwiGLU
//! fused as `mlp.weights_in` = [gate; up], `mlp.weights_out`) and the names transformers ≥ 5
//! saves (`attention.q_proj/k_proj/v_proj/o_proj`, `mlp.gate_proj/up_proj/down_proj`).

use serde::{Deserialize, Serialize};

use super::bounds::{MAX_IMAGE_SIDE, MAX_LAYERS, MAX_PATCH, MAX_TOKENS, MAX_WIDTH};
use crate::error::{Error, FieldCheck, Result};
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::activation::Activation;
use crate::kernels::attention::MAX_HEAD_DIM;
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::resize::{self, ResizeDesc};
use crate::kernels::{elementwise, patch_embed};
use crate::nn::vit::{FeedForward, VitBlock};
use crate::nn::weights::{concat_rows, Loader};
use crate::nn::{LayerNorm, Linear, Mlp, MultiHeadAttention};

/// The `config.json` keys that matter (transformers' names).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Dinov2Config {
    /// Token width D (`hidden_size`).
    pub hidden_size: usize,
    /// Number of transformer blocks (`num_hidden_layers`).
    pub num_hidden_layers: usize,
    /// Attention heads per block (`num_attention_heads`); must divide `hidden_size`.
    pub num_attention_heads: usize,
    #[serde(default = "default_ratio")]
    /// Feed-forward width over D before SwiGLU rounding (`mlp_ratio`, default 4); see
    /// [`Dinov2Config::ffn_hidden`].
    pub mlp_ratio: f64,
    /// Patch side in pixels (`patch_size`, 14 for the released models).
    pub patch_size: usize,
    /// Input side in pixels the position embeddings were trained for (`image_size`).
    pub image_size: usize,
    #[serde(default = "default_channels")]
    /// Input image channels (`num_channels`, default 3).
    pub num_channels: usize,
    #[serde(default = "default_eps")]
    /// ε of every LayerNorm (`layer_norm_eps`, default 1e-6).
    pub layer_norm_eps: f32,
    #[serde(default)]
    /// SwiGLU feed-forward instead of the MLP (`use_swiglu_ffn`; DINOv2-g uses it).
    pub use_swiglu_ffn: bool,
    #[serde(default = "default_act")]
    /// Activation of the MLP (`hidden_act`, default `"gelu"`).
    pub hidden_act: String,
    #[serde(default = "default_true")]
    /// Whether the query, key and value projections have biases (`qkv_bias`, default true).
    pub qkv_bias: bool,
    #[serde(default)]
    /// Register tokens R after the CLS token (`num_register_tokens`, 0 without registers).
    pub num_register_tokens: usize,
    /// `dinov2` or `dinov2_with_registers`; they interpolate position embeddings differently.
    #[serde(default = "default_model_type")]
    pub model_type: String,
}

fn default_model_type() -> String {
    "dinov2".into()
}

fn default_ratio() -> f64 {
    4.0
}
fn default_channels() -> usize {
    3
}
fn default_eps() -> f32 {
    1e-6
}
fn default_act() -> String {
    "gelu".into()
}
fn default_true() -> bool {
    true
}

impl Dinov2Config {
    /// The feed-forward width: `D · mlp_ratio`, and for SwiGLU transformers' rounding
    /// `((2/3 · that) + 7) / 8 · 8`.
    pub fn ffn_hidden(&self) -> usize {
        let h = (self.hidden_size as f64 * self.mlp_ratio) as usize;
        if self.use_swiglu_ffn {
            (h * 2 / 3).div_ceil(8) * 8
        } else {
            h
        }
    }

    /// Every tensor under the model's prefix, `(name, shape)`, in the model hub's names.
    pub fn tensor_specs(&self) -> Vec<(String, Vec<usize>)> {
        let (d, p, g, h) = (
            self.hidden_size,
            self.patch_size,
            self.native_grid(),
            self.ffn_hidden(),
        );
        let mut v: Vec<(String, Vec<usize>)> = vec![
            ("embeddings.cls_token".into(), vec![1, 1, d]),
            ("embeddings.mask_token".into(), vec![1, d]),
            (
                "embeddings.position_embeddings".into(),
                vec![1, 1 + g * g, d],
            ),
            (
                "embeddings.patch_embeddings.projection.weight".into(),
                vec![d, self.num_channels, p, p],
            ),
            (
                "embeddings.patch_embeddings.projection.bias".into(),
                vec![d],
            ),
            ("layernorm.weight".into(), vec![d]),
            ("layernorm.bias".into(), vec![d]),
        ];
        if self.num_register_tokens > 0 {
            v.push((
                "embeddings.register_tokens".into(),
                vec![1, self.num_register_tokens, d],
            ));
        }
        for i in 0..self.num_hidden_layers {
            let b = format!("encoder.layer.{i}.");
            let mut lin = |n: String, o: usize, k: usize| {
                v.push((format!("{n}.weight"), vec![o, k]));
                v.push((format!("{n}.bias"), vec![o]));
            };
            for q in ["query", "key", "value"] {
                lin(format!("{b}attention.attention.{q}"), d, d);
            }
            lin(format!("{b}attention.output.dense"), d, d);
            if self.use_swiglu_ffn {
                lin(format!("{b}mlp.weights_in"), 2 * h, d);
                lin(format!("{b}mlp.weights_out"), d, h);
            } else {
                lin(format!("{b}mlp.fc1"), h, d);
                lin(format!("{b}mlp.fc2"), d, h);
            }
            for n in [
                "norm1.weight",
                "norm1.bias",
                "norm2.weight",
                "norm2.bias",
                "layer_scale1.lambda1",
                "layer_scale2.lambda1",
            ] {
                v.push((format!("{b}{n}"), vec![d]));
            }
        }
        v
    }

    /// Patches per side of the checkpoint's position-embedding grid (0 for a zero patch size,
    /// which [`Dinov2Config::validate`] refuses).
    pub fn native_grid(&self) -> usize {
        self.image_size.checked_div(self.patch_size).unwrap_or(0)
    }

    /// Checks every number before anything is allocated from it, naming each bad field.
    pub fn validate(&self) -> Result<()> {
        self.check().finish()
    }

    pub(crate) fn check(&self) -> FieldCheck {
        let mut c = FieldCheck::new("DINOv2 config");
        c.count("hidden_size", self.hidden_size, 1, MAX_WIDTH)
            .count("num_hidden_layers", self.num_hidden_layers, 1, MAX_LAYERS)
            .count(
                "num_attention_heads",
                self.num_attention_heads,
                1,
                MAX_WIDTH,
            )
            .real("mlp_ratio", self.mlp_ratio, 1e-3, 16.0)
            .count("patch_size", self.patch_size, 1, MAX_PATCH)
            .count("image_size", self.image_size, 1, MAX_IMAGE_SIDE)
            .count("num_channels", self.num_channels, 1, 4)
            .real("layer_norm_eps", self.layer_norm_eps as f64, 1e-12, 1.0)
            .count("num_register_tokens", self.num_register_tokens, 0, 64)
            .require(Activation::from_name(&self.hidden_act).is_ok(), || {
                format!("hidden_act `{}` is not gelu, relu or silu", self.hidden_act)
            })
            .require(
                matches!(self.model_type.as_str(), "dinov2" | "dinov2_with_registers"),
                || {
                    format!(
                        "model_type `{}` is neither dinov2 nor dinov2_with_registers",
                        self.model_type
                    )
                },
            );
        if c.ok() {
            let g = self.native_grid();
            c.require(
                self.hidden_size % self.num_attention_heads == 0
                    && self.hidden_size / self.num_attention_heads <= MAX_HEAD_DIM,
                || {
                    format!(
                        "hidden_size {} must split into num_attention_heads {} heads of at most \
                         {MAX_HEAD_DIM}",
                        self.hidden_size, self.num_attention_heads
                    )
                },
            )
            .require(self.ffn_hidden() >= 1, || {
                "the MLP has no hidden unit".into()
            })
            .count("(image_size / patch_size)²", g * g, 1, MAX_TOKENS);
        }
        c
    }
}

/// DINOv2 on the device.
#[derive(Clone, Debug)]
pub struct Dinov2 {
    /// The configuration the weights were loaded with.
    pub config: Dinov2Config,
    patch_weight: Tensor,
    patch_bias: Tensor,
    /// CLS token + its position embedding \[D\].
    cls: Tensor,
    /// Patch position embeddings [g·g, D].
    pos: Tensor,
    /// [R, D] (R may be 0).
    registers: Option<Tensor>,
    blocks: Vec<VitBlock>,
    norm: LayerNorm,
}

impl Dinov2 {
    /// Loads the weights under `prefix` (e.g. `""`, or `object_backbone.`).
    pub fn load(l: &mut Loader, prefix: &str, c: &Dinov2Config) -> Result<Dinov2> {
        c.validate()?;
        let (d, p, ch) = (c.hidden_size, c.patch_size, c.num_channels);
        let g = c.native_grid();
        let e = |n: &str| format!("{prefix}embeddings.{n}");
        let patch_weight = l.matrix(&e("patch_embeddings.projection.weight"), &[d, ch, p, p])?;
        let patch_bias = l.f32(&e("patch_embeddings.projection.bias"), &[d])?;
        let cls_tok = l.host_f32(&e("cls_token"), &[1, 1, d]);
        let pos_all = l.host_f32(&e("position_embeddings"), &[1, 1 + g * g, d]);
        let _ = l.host(&e("mask_token"), &[1, d]); // present in checkpoints, unused at inference
        let cls: Vec<f32> = (0..d).map(|i| cls_tok[i] + pos_all[i]).collect();
        let cls = l
            .gpu()
            .upload(&e("cls_token + position_embeddings[0]"), &[d], &cls)?;
        let pos = l
            .gpu()
            .upload(&e("position_embeddings[1:]"), &[g * g, d], &pos_all[d..])?;
        let registers = if c.num_register_tokens > 0 {
            Some(l.f32(&e("register_tokens"), &[1, c.num_register_tokens, d])?)
        } else {
            None
        };
        let v5 = l.has(&format!("{prefix}encoder.layer.0.attention.q_proj.weight"));
        let act = Activation::from_name(&c.hidden_act)?;
        let hidden = c.ffn_hidden();
        let mut blocks = Vec::with_capacity(c.num_hidden_layers);
        for i in 0..c.num_hidden_layers {
            let b = format!("{prefix}encoder.layer.{i}.");
            let attn = if v5 {
                let a = format!("{b}attention.");
                MultiHeadAttention::load_separate(
                    l,
                    &format!("{a}q_proj."),
                    &format!("{a}k_proj."),
                    &format!("{a}v_proj."),
                    &format!("{a}o_proj."),
                    d,
                    c.num_attention_heads,
                    c.qkv_bias,
                )?
            } else {
                let a = format!("{b}attention.attention.");
                MultiHeadAttention::load_separate(
                    l,
                    &format!("{a}query."),
                    &format!("{a}key."),
                    &format!("{a}value."),
                    &format!("{b}attention.output.dense."),
                    d,
                    c.num_attention_heads,
                    c.qkv_bias,
                )?
            };
            let ffn = if c.use_swiglu_ffn {
                if v5 {
                    let gate = l
                        .host(&format!("{b}mlp.gate_proj.weight"), &[hidden, d])
                        .cloned();
                    let up = l
                        .host(&format!("{b}mlp.up_proj.weight"), &[hidden, d])
                        .cloned();
                    let gb = l.host_f32(&format!("{b}mlp.gate_proj.bias"), &[hidden]);
                    let ub = l.host_f32(&format!("{b}mlp.up_proj.bias"), &[hidden]);
                    let w = match (gate, up) {
                        (Some(g), Some(u)) => match concat_rows(&[&g, &u]) {
                            Some(w) => {
                                l.upload_host(&format!("{b}mlp.gate_proj+up_proj.weight"), &w)?
                            }
                            None => {
                                l.problem(format!("`{b}mlp.gate_proj.weight` and `up_proj.weight` differ in dtype"));
                                l.gpu().upload("missing", &[1, 1], &[0.0])?
                            }
                        },
                        _ => l.gpu().upload("missing", &[1, 1], &[0.0])?,
                    };
                    let bias: Vec<f32> = gb.into_iter().chain(ub).collect();
                    let w_in = Linear {
                        weight: w,
                        bias: Some(l.gpu().upload(
                            &format!("{b}mlp.gate_proj+up_proj.bias"),
                            &[2 * hidden],
                            &bias,
                        )?),
                    };
                    FeedForward::SwiGlu {
                        w_in,
                        w_out: Linear::load(l, &format!("{b}mlp.down_proj."), d, hidden, true)?,
                    }
                } else {
                    FeedForward::SwiGlu {
                        w_in: Linear::load(l, &format!("{b}mlp.weights_in."), 2 * hidden, d, true)?,
                        w_out: Linear::load(l, &format!("{b}mlp.weights_out."), d, hidden, true)?,
                    }
                }
            } else {
                FeedForward::Mlp(Mlp {
                    fc1: Linear::load(l, &format!("{b}mlp.fc1."), hidden, d, true)?,
                    fc2: Linear::load(l, &format!("{b}mlp.fc2."), d, hidden, true)?,
                    act,
                })
            };
            blocks.push(VitBlock {
                norm1: LayerNorm::load(l, &format!("{b}norm1."), d, c.layer_norm_eps)?,
                attn,
                layer_scale1: Some(l.f32(&format!("{b}layer_scale1.lambda1"), &[d])?),
                norm2: LayerNorm::load(l, &format!("{b}norm2."), d, c.layer_norm_eps)?,
                ffn,
                layer_scale2: Some(l.f32(&format!("{b}layer_scale2.lambda1"), &[d])?),
            });
        }
        let norm = LayerNorm::load(l, &format!("{prefix}layernorm."), d, c.layer_norm_eps)?;
        Ok(Dinov2 {
            config: c.clone(),
            patch_weight,
            patch_bias,
            cls,
            pos,
            registers,
            blocks,
            norm,
        })
    }

    /// Tokens per image for an `h × w` input: 1 + R + (h/p)·(w/p).
    pub fn tokens(&self, h: usize, w: usize) -> usize {
        let (gh, gw) = patch_embed::grid_size(h, w, self.config.patch_size);
        1 + self.config.num_register_tokens + gh * gw
    }

    /// `pixel_values` [B, C, H, W] (normalised) → `last_hidden_state` [B, 1 + R + N, D].
    pub fn forward(&self, plan: &mut PlanBuilder, pixels: Value) -> Result<Value> {
        let c = &self.config;
        let s = plan.shape(pixels).to_vec();
        if s.len() != 4 || s[1] != c.num_channels || s[2] < c.patch_size || s[3] < c.patch_size {
            return Err(Error::shape(
                format!("DINOv2 pixel_values `{}`", plan.name(pixels)),
                format!(
                    "[B, {}, H ≥ {p}, W ≥ {p}]",
                    c.num_channels,
                    p = c.patch_size
                ),
                format!("{s:?}"),
            ));
        }
        let (b, d, r) = (s[0], c.hidden_size, c.num_register_tokens);
        let (gh, gw) = patch_embed::grid_size(s[2], s[3], c.patch_size);
        let n = gh * gw;
        let t = 1 + r + n;
        let patches = plan.temp("dinov2.patches", &[b, n, d])?;
        let (pw, pb) = (
            plan.external(&self.patch_weight),
            plan.external(&self.patch_bias),
        );
        patch_embed::patch_embed(plan, pixels, pw, Some(pb), c.patch_size, 0, patches)?;
        // Position embeddings for this grid: the checkpoint's g × g grid, bicubically resized
        // when the grid differs to `size=(gh, gw)`. transformers' `Dinov2Model` does it without
        // antialias, `Dinov2WithRegistersModel` with it (checked against both golden cases).
        let g = c.native_grid();
        let pos_native = plan.external(&self.pos);
        let pos = if (gh, gw) == (g, g) {
            pos_native
        } else {
            let mut desc = ResizeDesc::to_size(g, g, gh, gw, d);
            desc.antialias = c.model_type == "dinov2_with_registers";
            if (desc.h_out, desc.w_out) != (gh, gw) {
                return Err(Error::Invalid(format!(
                    "position-embedding interpolation gives {}×{}, expected {gh}×{gw}",
                    desc.h_out, desc.w_out
                )));
            }
            let resized = plan.temp("dinov2.pos_interpolated", &[n, d])?;
            resize::bicubic(plan, &desc, pos_native, resized)?;
            resized
        };
        let patches_pos = plan.temp("dinov2.patches+pos", &[b, n, d])?;
        elementwise::add(plan, patches, pos, patches_pos)?;
        // [CLS+pos0 | registers | patches+pos] per image.
        let x = plan.temp("dinov2.tokens", &[b, t, d])?;
        let cls = plan.external(&self.cls);
        let to = |row: usize| Block {
            off: row * d,
            batch_stride: t * d,
            row_stride: d,
        };
        layout::copy2d(
            plan,
            &CopyDesc {
                batch: b,
                rows: 1,
                cols: d,
                from: Block::default(),
                to: to(0),
            },
            cls,
            x,
        )?;
        if let Some(reg) = &self.registers {
            let rv = plan.external(reg);
            layout::copy2d(
                plan,
                &CopyDesc {
                    batch: b,
                    rows: r,
                    cols: d,
                    from: Block {
                        off: 0,
                        batch_stride: 0,
                        row_stride: d,
                    },
                    to: to(1),
                },
                rv,
                x,
            )?;
        }
        layout::copy2d(
            plan,
            &CopyDesc {
                batch: b,
                rows: n,
                cols: d,
                from: Block {
                    off: 0,
                    batch_stride: n * d,
                    row_stride: d,
                },
                to: to(1 + r),
            },
            patches_pos,
            x,
        )?;
        let mut x = x;
        for (i, blk) in self.blocks.iter().enumerate() {
            x = blk.forward(plan, x, &format!("dinov2.layer{i}"))?;
        }
        self.norm.forward(plan, x, "dinov2.last_hidden_state")
    }
}

/// The CPU twin of [`Dinov2::forward`], composed of the kernels' twins: `pixels` [b, C, h, w]
/// → `last_hidden_state` [b, 1 + R + N, D], weights named as in the checkpoint under `prefix`
/// (model hub names; GELU MLP or fused SwiGLU).
pub fn cpu_forward(
    w: &crate::nn::WeightStore,
    prefix: &str,
    c: &Dinov2Config,
    pixels: &[f32],
    b: usize,
    h: usize,
    wd: usize,
) -> Result<Vec<f32>> {
    use crate::kernels::activation::cpu as act;
    use crate::kernels::attention::{cpu as attn, AttentionDesc, Rows};
    use crate::kernels::{
        elementwise::cpu as ew, layernorm::cpu as ln, linear::cpu as lin, patch_embed::cpu as pe,
        resize::cpu as rs,
    };
    let t = |n: &str| w.f32(&format!("{prefix}{n}"), None);
    let (d, p, r) = (c.hidden_size, c.patch_size, c.num_register_tokens);
    let patches = pe::patch_embed(
        pixels,
        b,
        c.num_channels,
        h,
        wd,
        p,
        0,
        &t("embeddings.patch_embeddings.projection.weight")?,
        Some(&t("embeddings.patch_embeddings.projection.bias")?),
    );
    let (gh, gw) = (h / p, wd / p);
    let n = gh * gw;
    let g = c.native_grid();
    let pos_all = t("embeddings.position_embeddings")?;
    let pos = if (gh, gw) == (g, g) {
        pos_all[d..].to_vec()
    } else {
        let mut desc = ResizeDesc::to_size(g, g, gh, gw, d);
        desc.antialias = c.model_type == "dinov2_with_registers";
        rs::bicubic(&desc, &pos_all[d..])
    };
    let cls = t("embeddings.cls_token")?;
    let regs = if r > 0 {
        t("embeddings.register_tokens")?
    } else {
        vec![]
    };
    let tt = 1 + r + n;
    let mut x = Vec::with_capacity(b * tt * d);
    for bi in 0..b {
        x.extend((0..d).map(|i| cls[i] + pos_all[i]));
        x.extend_from_slice(&regs);
        x.extend((0..n * d).map(|i| patches[bi * n * d + i] + pos[i]));
    }
    let linear = |x: &[f32], n: &str, k: usize| -> Result<Vec<f32>> {
        Ok(lin::linear(
            x,
            &t(&format!("{n}.weight"))?,
            Some(&t(&format!("{n}.bias"))?),
            k,
        ))
    };
    let hidden = c.ffn_hidden();
    let dh = d / c.num_attention_heads;
    for i in 0..c.num_hidden_layers {
        let bp = format!("encoder.layer.{i}.");
        let hn = ln::layernorm(
            &x,
            &t(&format!("{bp}norm1.weight"))?,
            &t(&format!("{bp}norm1.bias"))?,
            c.layer_norm_eps,
        );
        let q = linear(&hn, &format!("{bp}attention.attention.query"), d)?;
        let k = linear(&hn, &format!("{bp}attention.attention.key"), d)?;
        let v = linear(&hn, &format!("{bp}attention.attention.value"), d)?;
        let desc = AttentionDesc {
            batch: b,
            t: tt,
            s: tt,
            heads: c.num_attention_heads,
            head_dim: dh,
            scale: 1.0 / (dh as f32).sqrt(),
            q: Rows::packed(0, tt, d),
            k: Rows::packed(0, tt, d),
            v: Rows::packed(0, tt, d),
            out: Rows::packed(0, tt, d),
        };
        let mut ctx = vec![0.0; b * tt * d];
        attn::attention(&desc, &q, &k, &v, &mut ctx);
        let a = linear(&ctx, &format!("{bp}attention.output.dense"), d)?;
        x = ew::add_scaled(&x, &a, &t(&format!("{bp}layer_scale1.lambda1"))?);
        let hn = ln::layernorm(
            &x,
            &t(&format!("{bp}norm2.weight"))?,
            &t(&format!("{bp}norm2.bias"))?,
            c.layer_norm_eps,
        );
        let f = if c.use_swiglu_ffn {
            let gu = linear(&hn, &format!("{bp}mlp.weights_in"), d)?;
            linear(
                &act::swiglu(&gu, hidden),
                &format!("{bp}mlp.weights_out"),
                hidden,
            )?
        } else {
            let a = Activation::from_name(&c.hidden_act)?;
            linear(
                &act::activation(a, &linear(&hn, &format!("{bp}mlp.fc1"), d)?),
                &format!("{bp}mlp.fc2"),
                hidden,
            )?
        };
        x = ew::add_scaled(&x, &f, &t(&format!("{bp}layer_scale2.lambda1"))?);
    }
    Ok(ln::layernorm(
        &x,
        &t("layernorm.weight")?,
        &t("layernorm.bias")?,
        c.layer_norm_eps,
    ))
}
