//! The HOPformer head: hand tokens → MLP into the object width (X_h), object tokens → W_o
//! (X_o), an L-layer transformer decoder (self-attention among object tokens, cross-attention to
//! the hand tokens, FFN), the residual X_o^(L) + X_o, the aggregation module over the token axis
//! (256 → 39 tokens), LayerNorm, and per-token MLP heads:
//!
//! | tokens | head | output per token |
//! | --- | --- | --- |
//! | 0–15 | `right_pose` | 6D rotation (PyTorch3D rows); token 0 = global orientation |
//! | 16 | `right_cam` | weak-perspective camera (s, tx, ty) |
//! | 17 | `right_betas` | MANO β (10) |
//! | 18–35 | `left_*` | the same for the left hand |
//! | 36 | `object_rot` | object 6D rotation |
//! | 37 | `object_cam` | object camera (s, tx, ty) |
//! | 38 | `object_articulation` | articulation angle (radians) |
//!
//! and a class head on the mean of the residual object tokens (X_o^(L) + X_o).
//! Tensor names: see `weights-format/SPEC.md`.

use serde::{Deserialize, Serialize};

use super::bounds::{MAX_CLASSES, MAX_LAYERS, MAX_TOKENS, MAX_WIDTH};
use crate::error::{Error, FieldCheck, Result};
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::activation::Activation;
use crate::kernels::attention::MAX_HEAD_DIM;
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::matmul::{self, BLayout, MatmulDesc, Strides};
use crate::nn::{DecoderConfig, LayerNorm, Linear, Loader, Mlp, TransformerDecoder};

/// Tokens the aggregation module produces.
pub const OUTPUT_TOKENS: usize = 39;

/// The head's sizes (all from the checkpoint's config).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct HeadConfig {
    /// Object token width from the object backbone (DINOv2-g: 1536).
    pub object_dim: usize,
    /// Hand token width from the hand backbone (WiLoR ViT-H: 1280).
    pub hand_dim: usize,
    /// Object tokens in (256 for 224 px DINOv2 input).
    pub object_tokens: usize,
    /// Decoder width.
    pub width: usize,
    /// Attention heads of the decoder; must divide `width`.
    pub heads: usize,
    /// Feed-forward width of the decoder layers.
    pub ffn: usize,
    /// Number of decoder layers L.
    pub layers: usize,
    #[serde(default)]
    /// Pre-norm decoder layers (`true`) or post-norm (`false`, torch's default).
    pub norm_first: bool,
    #[serde(default = "default_act")]
    /// Activation of the decoder's feed-forward: `"gelu"` (default), `"relu"` or `"silu"`.
    pub activation: String,
    /// Hidden width of the hand-token MLP.
    pub hand_mlp_hidden: usize,
    /// `None`: one linear layer over the token axis; `Some(h)`: two with a GELU between.
    #[serde(default)]
    pub aggregation_hidden: Option<usize>,
    /// Hidden width of every per-token head MLP.
    pub head_hidden: usize,
    /// Number of object classes (the class head's outputs).
    pub num_classes: usize,
    #[serde(default = "default_eps")]
    /// ε of every LayerNorm of the head (default 1e-5).
    pub layer_norm_eps: f32,
}

fn default_act() -> String {
    "gelu".into()
}
fn default_eps() -> f32 {
    1e-5
}

/// (name, first token, token count, outputs per token) of the per-token heads.
pub const TOKEN_HEADS: [(&str, usize, usize, usize); 9] = [
    ("right_pose", 0, 16, 6),
    ("right_cam", 16, 1, 3),
    ("right_betas", 17, 1, 10),
    ("left_pose", 18, 16, 6),
    ("left_cam", 34, 1, 3),
    ("left_betas", 35, 1, 10),
    ("object_rot", 36, 1, 6),
    ("object_cam", 37, 1, 3),
    ("object_articulation", 38, 1, 1),
];

/// The raw head outputs of one forward (plan intermediates).
#[derive(Clone, Copy, Debug)]
pub struct HeadOutputs {
    /// One value per [`TOKEN_HEADS`] entry, [B, tokens, outputs].
    pub tokens: [Value; 9],
    /// [B, num_classes] logits.
    pub class_logits: Value,
}

/// The head on the device.
#[derive(Clone, Debug)]
pub struct HopformerHead {
    /// The configuration the weights were loaded with.
    pub config: HeadConfig,
    hand_mlp: Mlp,
    w_o: Linear,
    decoder: TransformerDecoder,
    agg: Vec<Linear>,
    norm: LayerNorm,
    heads: Vec<Mlp>,
    class_head: Mlp,
    mean_weights: Tensor,
}

fn mlp(l: &mut Loader, p: &str, i: usize, h: usize, o: usize) -> Result<Mlp> {
    Ok(Mlp {
        fc1: Linear::load(l, &format!("{p}fc1."), h, i, true)?,
        fc2: Linear::load(l, &format!("{p}fc2."), o, h, true)?,
        act: Activation::Gelu,
    })
}

impl HeadConfig {
    /// The decoder's torch configuration.
    pub fn decoder(&self) -> DecoderConfig {
        DecoderConfig {
            d_model: self.width,
            nhead: self.heads,
            dim_feedforward: self.ffn,
            num_layers: self.layers,
            layer_norm_eps: self.layer_norm_eps,
            activation: self.activation.clone(),
            norm_first: self.norm_first,
            final_norm: false,
        }
    }
}

impl HeadConfig {
    /// Checks every number before anything is allocated from it, naming each bad field.
    pub fn validate(&self) -> Result<()> {
        self.check().finish()
    }

    pub(crate) fn check(&self) -> FieldCheck {
        let mut c = FieldCheck::new("HOPformer head config");
        c.count("object_dim", self.object_dim, 1, MAX_WIDTH)
            .count("hand_dim", self.hand_dim, 1, MAX_WIDTH)
            .count("object_tokens", self.object_tokens, 1, MAX_TOKENS)
            .count("width", self.width, 1, MAX_WIDTH)
            .count("heads", self.heads, 1, MAX_WIDTH)
            .count("ffn", self.ffn, 1, 4 * MAX_WIDTH)
            .count("layers", self.layers, 0, MAX_LAYERS)
            .count("hand_mlp_hidden", self.hand_mlp_hidden, 1, 4 * MAX_WIDTH)
            .count(
                "aggregation_hidden",
                self.aggregation_hidden.unwrap_or(1),
                1,
                MAX_TOKENS,
            )
            .count("head_hidden", self.head_hidden, 1, 4 * MAX_WIDTH)
            .count("num_classes", self.num_classes, 1, MAX_CLASSES)
            .real("layer_norm_eps", self.layer_norm_eps as f64, 1e-12, 1.0)
            .require(Activation::from_name(&self.activation).is_ok(), || {
                format!("activation `{}` is not gelu, relu or silu", self.activation)
            });
        if c.ok() {
            c.require(
                self.width % self.heads == 0 && self.width / self.heads <= MAX_HEAD_DIM,
                || {
                    format!(
                        "width {} must split into {} heads of at most {MAX_HEAD_DIM}",
                        self.width, self.heads
                    )
                },
            );
        }
        c
    }
}

impl HopformerHead {
    /// Loads `{prefix}hand_mlp.`, `w_o.`, `decoder.layers.N.`, `aggregation.fc1.`(/`fc2.`),
    /// `norm.`, `heads.<name>.fc1/fc2.`, `class_head.fc1/fc2.`.
    pub fn load(l: &mut Loader, prefix: &str, c: &HeadConfig) -> Result<HopformerHead> {
        c.validate()?;
        let p = |n: &str| format!("{prefix}{n}");
        let hand_mlp = mlp(l, &p("hand_mlp."), c.hand_dim, c.hand_mlp_hidden, c.width)?;
        let w_o = Linear::load(l, &p("w_o."), c.width, c.object_dim, true)?;
        let decoder = TransformerDecoder::load(l, &p("decoder."), &c.decoder())?;
        let agg = match c.aggregation_hidden {
            None => vec![Linear::load(
                l,
                &p("aggregation.fc1."),
                OUTPUT_TOKENS,
                c.object_tokens,
                true,
            )?],
            Some(h) => vec![
                Linear::load(l, &p("aggregation.fc1."), h, c.object_tokens, true)?,
                Linear::load(l, &p("aggregation.fc2."), OUTPUT_TOKENS, h, true)?,
            ],
        };
        let norm = LayerNorm::load(l, &p("norm."), c.width, c.layer_norm_eps)?;
        let heads = TOKEN_HEADS
            .iter()
            .map(|(name, _, _, out)| {
                mlp(
                    l,
                    &p(&format!("heads.{name}.")),
                    c.width,
                    c.head_hidden,
                    *out,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let class_head = mlp(l, &p("class_head."), c.width, c.head_hidden, c.num_classes)?;
        let mean_weights = l.gpu().upload(
            "token mean weights",
            &[c.object_tokens],
            &vec![1.0 / c.object_tokens as f32; c.object_tokens],
        )?;
        Ok(HopformerHead {
            config: c.clone(),
            hand_mlp,
            w_o,
            decoder,
            agg,
            norm,
            heads,
            class_head,
            mean_weights,
        })
    }

    /// `object_tokens` [B, 256, object_dim], `hand_tokens` [B, S, hand_dim] → the raw outputs.
    pub fn forward(
        &self,
        plan: &mut PlanBuilder,
        object_tokens: Value,
        hand_tokens: Value,
    ) -> Result<HeadOutputs> {
        let c = &self.config;
        let (b, t, w) = match plan.shape(object_tokens) {
            [b, t, d] if *t == c.object_tokens && *d == c.object_dim => (*b, *t, c.width),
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
        let x_h = self.hand_mlp.forward(plan, hand_tokens, "head.x_h")?;
        let x_o = self.w_o.forward(plan, object_tokens, "head.x_o")?;
        let x_l = self.decoder.forward(plan, x_o, x_h)?;
        let res = plan.temp("head.residual", &[b, t, w])?;
        crate::kernels::elementwise::add(plan, x_l, x_o, res)?;
        // Aggregation over the token axis: [B, T, W] → [B, W, T] → Linear(s) → [B, W, 39] → [B, 39, W].
        let rt = plan.temp("head.residual_t", &[b, w, t])?;
        layout::transpose(plan, b, t, w, res, rt)?;
        let mut a = self.agg[0].forward(plan, rt, "head.aggregation.fc1")?;
        if let Some(second) = self.agg.get(1) {
            let shape = plan.shape(a).to_vec();
            let g = plan.temp("head.aggregation.gelu", &shape)?;
            crate::kernels::activation::activation(plan, Activation::Gelu, a, g)?;
            a = second.forward(plan, g, "head.aggregation.fc2")?;
        }
        let z = plan.temp("head.aggregated", &[b, OUTPUT_TOKENS, w])?;
        layout::transpose(plan, b, w, OUTPUT_TOKENS, a, z)?;
        let z = self.norm.forward(plan, z, "head.z_i")?;
        let mut tokens = Vec::with_capacity(TOKEN_HEADS.len());
        for ((name, first, count, _), head) in TOKEN_HEADS.iter().zip(&self.heads) {
            let sel = plan.temp(&format!("head.{name}.tokens"), &[b, *count, w])?;
            let cd = CopyDesc {
                batch: b,
                rows: *count,
                cols: w,
                from: Block {
                    off: first * w,
                    batch_stride: OUTPUT_TOKENS * w,
                    row_stride: w,
                },
                to: Block {
                    off: 0,
                    batch_stride: count * w,
                    row_stride: w,
                },
            };
            layout::copy2d(plan, &cd, z, sel)?;
            tokens.push(head.forward(plan, sel, &format!("head.{name}"))?);
        }
        // Class head on the mean residual object token: mean = (1/T)·1ᵀ · res[b].
        let mean = plan.temp("head.object_mean", &[b, 1, w])?;
        let ones = plan.external(&self.mean_weights);
        let d = MatmulDesc {
            m: 1,
            n: w,
            k: t,
            batch_outer: b,
            batch_inner: 1,
            b_layout: BLayout::KN,
            a: Strides {
                row_stride: t,
                ..Default::default()
            },
            b: Strides {
                row_stride: w,
                batch_outer: t * w,
                ..Default::default()
            },
            c: Strides {
                row_stride: w,
                batch_outer: w,
                ..Default::default()
            },
            bias_off: 0,
        };
        matmul::matmul(plan, &d, ones, res, None, mean)?;
        let class_logits = self.class_head.forward(plan, mean, "head.class_logits")?;
        let tokens: [Value; 9] = tokens
            .try_into()
            .map_err(|_| Error::Invalid("head count".into()))?;
        Ok(HeadOutputs {
            tokens,
            class_logits,
        })
    }
}

/// Every tensor of the head, `(name under the prefix, shape)` — the spec the random-weights
/// writer and `weights-format/SPEC.md` follow.
pub fn tensor_specs(c: &HeadConfig) -> Vec<(String, Vec<usize>)> {
    let mut v: Vec<(String, Vec<usize>)> = Vec::new();
    let mut lin = |n: &str, o: usize, i: usize| {
        v.push((format!("{n}.weight"), vec![o, i]));
        v.push((format!("{n}.bias"), vec![o]));
    };
    lin("hand_mlp.fc1", c.hand_mlp_hidden, c.hand_dim);
    lin("hand_mlp.fc2", c.width, c.hand_mlp_hidden);
    lin("w_o", c.width, c.object_dim);
    for i in 0..c.layers {
        let p = format!("decoder.layers.{i}");
        for a in ["self_attn", "multihead_attn"] {
            lin(&format!("{p}.{a}.in_proj"), 3 * c.width, c.width);
            lin(&format!("{p}.{a}.out_proj"), c.width, c.width);
        }
        lin(&format!("{p}.linear1"), c.ffn, c.width);
        lin(&format!("{p}.linear2"), c.width, c.ffn);
    }
    match c.aggregation_hidden {
        None => lin("aggregation.fc1", OUTPUT_TOKENS, c.object_tokens),
        Some(h) => {
            lin("aggregation.fc1", h, c.object_tokens);
            lin("aggregation.fc2", OUTPUT_TOKENS, h);
        }
    }
    for (name, _, _, out) in TOKEN_HEADS {
        lin(&format!("heads.{name}.fc1"), c.head_hidden, c.width);
        lin(&format!("heads.{name}.fc2"), out, c.head_hidden);
    }
    lin("class_head.fc1", c.head_hidden, c.width);
    lin("class_head.fc2", c.num_classes, c.head_hidden);
    // torch names the packed projection `in_proj_weight`, not `in_proj.weight`; norms are
    // weight/bias pairs of one vector.
    for (n, _) in v.iter_mut() {
        if n.ends_with("in_proj.weight") {
            *n = n.replace("in_proj.weight", "in_proj_weight");
        } else if n.ends_with("in_proj.bias") {
            *n = n.replace("in_proj.bias", "in_proj_bias");
        }
    }
    for i in 0..c.layers {
        for k in 1..=3 {
            v.push((format!("decoder.layers.{i}.norm{k}.weight"), vec![c.width]));
            v.push((format!("decoder.layers.{i}.norm{k}.bias"), vec![c.width]));
        }
    }
    v.push(("norm.weight".into(), vec![c.width]));
    v.push(("norm.bias".into(), vec![c.width]));
    v
}

/// The CPU twin of the head, composed of the kernels' twins (f64 inside each kernel).
pub mod cpu {
    use super::{HeadConfig, OUTPUT_TOKENS, TOKEN_HEADS};
    use crate::error::Result;
    use crate::kernels::activation::{cpu as act, Activation};
    use crate::kernels::{
        elementwise::cpu as ew, layernorm::cpu as ln, layout::cpu as lay, linear::cpu as lin,
    };
    use crate::nn::decoder::cpu as dec;
    use crate::nn::WeightStore;

    /// (per-token head outputs in [`TOKEN_HEADS`] order, each [B, tokens, out]; class logits
    /// [B, classes]) for `object` [b, T, object_dim] and `hand` [b, s, hand_dim].
    pub fn forward(
        w: &WeightStore,
        prefix: &str,
        c: &HeadConfig,
        object: &[f32],
        hand: &[f32],
        b: usize,
        s: usize,
    ) -> Result<(Vec<Vec<f32>>, Vec<f32>)> {
        let t = |n: &str| w.f32(&format!("{prefix}{n}"), None);
        let linear = |x: &[f32], n: &str, k: usize| -> Result<Vec<f32>> {
            Ok(lin::linear(
                x,
                &t(&format!("{n}.weight"))?,
                Some(&t(&format!("{n}.bias"))?),
                k,
            ))
        };
        let mlp = |x: &[f32], n: &str, k: usize, hidden: usize| -> Result<Vec<f32>> {
            let h = act::activation(Activation::Gelu, &linear(x, &format!("{n}.fc1"), k)?);
            linear(&h, &format!("{n}.fc2"), hidden)
        };
        let (tok, wd) = (c.object_tokens, c.width);
        let x_h = mlp(hand, "hand_mlp", c.hand_dim, c.hand_mlp_hidden)?;
        let x_o = linear(object, "w_o", c.object_dim)?;
        let x_l = dec::forward(
            w,
            &format!("{prefix}decoder."),
            &c.decoder(),
            &x_o,
            &x_h,
            b,
            tok,
            s,
        )?;
        let res = ew::add(&x_l, &x_o);
        let rt = lay::transpose(b, tok, wd, &res);
        let mut a = linear(&rt, "aggregation.fc1", tok)?;
        if let Some(h) = c.aggregation_hidden {
            a = linear(&act::activation(Activation::Gelu, &a), "aggregation.fc2", h)?;
        }
        let z = lay::transpose(b, wd, OUTPUT_TOKENS, &a);
        let z = ln::layernorm(&z, &t("norm.weight")?, &t("norm.bias")?, c.layer_norm_eps);
        let mut outs = Vec::new();
        for (name, first, count, _) in TOKEN_HEADS {
            let sel: Vec<f32> = (0..b)
                .flat_map(|bi| {
                    z[(bi * OUTPUT_TOKENS + first) * wd..(bi * OUTPUT_TOKENS + first + count) * wd]
                        .to_vec()
                })
                .collect();
            outs.push(mlp(&sel, &format!("heads.{name}"), wd, c.head_hidden)?);
        }
        let mean: Vec<f32> = (0..b)
            .flat_map(|bi| {
                let r = &res;
                (0..wd).map(move |j| {
                    ((0..tok)
                        .map(|i| r[(bi * tok + i) * wd + j] as f64)
                        .sum::<f64>()
                        / tok as f64) as f32
                })
            })
            .collect();
        let logits = mlp(&mean, "class_head", wd, c.head_hidden)?;
        Ok((outs, logits))
    }
}
