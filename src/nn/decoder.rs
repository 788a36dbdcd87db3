//! torch `nn.TransformerDecoder` of `nn.TransformerDecoderLayer` (batch_first, dropout 0, no
//! masks), with either norm placement and relu/gelu, loaded from its `state_dict` names.

use serde::Deserialize;

use super::attention::{AttentionKind, MultiHeadAttention};
use super::layers::{LayerNorm, Linear, Mlp};
use super::weights::Loader;
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Value};
use crate::kernels::activation::Activation;
use crate::kernels::elementwise;

/// Hyper-parameters, named as torch's constructor arguments.
#[derive(Clone, Debug, Deserialize)]
pub struct DecoderConfig {
    /// Model width D (torch's `d_model`).
    pub d_model: usize,
    /// Number of attention heads (`nhead`); must divide `d_model`.
    pub nhead: usize,
    /// Hidden width of the feed-forward block (`dim_feedforward`).
    pub dim_feedforward: usize,
    /// Number of stacked decoder layers (`num_layers`).
    pub num_layers: usize,
    #[serde(default = "default_eps")]
    /// ε of every LayerNorm (`layer_norm_eps`, torch's default 1e-5).
    pub layer_norm_eps: f32,
    /// `"relu"` (torch's default) or `"gelu"`.
    #[serde(default = "default_act")]
    pub activation: String,
    /// Pre-norm (`true`) or post-norm (`false`, torch's default).
    #[serde(default)]
    pub norm_first: bool,
    /// Whether `TransformerDecoder(norm=LayerNorm)` was given: a final `norm.` after the stack.
    #[serde(default)]
    pub final_norm: bool,
}

fn default_eps() -> f32 {
    1e-5
}
fn default_act() -> String {
    "relu".into()
}

/// One decoder layer.
#[derive(Clone, Debug)]
pub struct DecoderLayer {
    /// Self-attention over the target tokens (`self_attn.`).
    pub self_attn: MultiHeadAttention,
    /// Cross-attention from the target tokens to the memory (`multihead_attn.`).
    pub cross_attn: MultiHeadAttention,
    /// Feed-forward block `linear2(act(linear1(x)))`.
    pub ffn: Mlp,
    /// LayerNorm of the self-attention sub-block (`norm1.`).
    pub norm1: LayerNorm,
    /// LayerNorm of the cross-attention sub-block (`norm2.`).
    pub norm2: LayerNorm,
    /// LayerNorm of the feed-forward sub-block (`norm3.`).
    pub norm3: LayerNorm,
    /// Pre-norm (`true`) or post-norm (`false`), as [`DecoderConfig::norm_first`].
    pub norm_first: bool,
}

impl DecoderLayer {
    /// Loads `{prefix}self_attn.`, `multihead_attn.`, `linear1.`, `linear2.`, `norm1..3.`.
    pub fn load(l: &mut Loader, prefix: &str, c: &DecoderConfig) -> Result<DecoderLayer> {
        let act = Activation::from_name(&c.activation)?;
        let (d, f, e) = (c.d_model, c.dim_feedforward, c.layer_norm_eps);
        Ok(DecoderLayer {
            self_attn: MultiHeadAttention::load_torch(
                l,
                &format!("{prefix}self_attn."),
                d,
                c.nhead,
                AttentionKind::SelfAttention,
            )?,
            cross_attn: MultiHeadAttention::load_torch(
                l,
                &format!("{prefix}multihead_attn."),
                d,
                c.nhead,
                AttentionKind::CrossAttention,
            )?,
            ffn: Mlp {
                fc1: Linear::load(l, &format!("{prefix}linear1."), f, d, true)?,
                fc2: Linear::load(l, &format!("{prefix}linear2."), d, f, true)?,
                act,
            },
            norm1: LayerNorm::load(l, &format!("{prefix}norm1."), d, e)?,
            norm2: LayerNorm::load(l, &format!("{prefix}norm2."), d, e)?,
            norm3: LayerNorm::load(l, &format!("{prefix}norm3."), d, e)?,
            norm_first: c.norm_first,
        })
    }

    /// `x` [B, T, D], `memory` [B, S, D] → a new intermediate [B, T, D].
    pub fn forward(
        &self,
        plan: &mut PlanBuilder,
        x: Value,
        memory: Value,
        name: &str,
    ) -> Result<Value> {
        let shape = plan.shape(x).to_vec();
        let residual = |plan: &mut PlanBuilder, a: Value, b: Value, n: &str| -> Result<Value> {
            let out = plan.temp(n, &shape)?;
            elementwise::add(plan, a, b, out)?;
            Ok(out)
        };
        if self.norm_first {
            let h = self.norm1.forward(plan, x, &format!("{name}.n1"))?;
            let h = self
                .self_attn
                .forward_self(plan, h, &format!("{name}.sa"))?;
            let x = residual(plan, x, h, &format!("{name}.r1"))?;
            let h = self.norm2.forward(plan, x, &format!("{name}.n2"))?;
            let h = self
                .cross_attn
                .forward_cross(plan, h, memory, &format!("{name}.ca"))?;
            let x = residual(plan, x, h, &format!("{name}.r2"))?;
            let h = self.norm3.forward(plan, x, &format!("{name}.n3"))?;
            let h = self.ffn.forward(plan, h, &format!("{name}.ff"))?;
            residual(plan, x, h, &format!("{name}.out"))
        } else {
            let h = self
                .self_attn
                .forward_self(plan, x, &format!("{name}.sa"))?;
            let x = residual(plan, x, h, &format!("{name}.r1"))?;
            let x = self.norm1.forward(plan, x, &format!("{name}.n1"))?;
            let h = self
                .cross_attn
                .forward_cross(plan, x, memory, &format!("{name}.ca"))?;
            let x = residual(plan, x, h, &format!("{name}.r2"))?;
            let x = self.norm2.forward(plan, x, &format!("{name}.n2"))?;
            let h = self.ffn.forward(plan, x, &format!("{name}.ff"))?;
            let x = residual(plan, x, h, &format!("{name}.r3"))?;
            self.norm3.forward(plan, x, &format!("{name}.out"))
        }
    }
}

/// The decoder stack with its optional final LayerNorm.
#[derive(Clone, Debug)]
pub struct TransformerDecoder {
    /// The hyper-parameters the stack was loaded with.
    pub config: DecoderConfig,
    /// The decoder layers, in order.
    pub layers: Vec<DecoderLayer>,
    /// The final LayerNorm (`norm.`), when [`DecoderConfig::final_norm`].
    pub norm: Option<LayerNorm>,
}

impl TransformerDecoder {
    /// Loads `{prefix}layers.N.…` and, with `final_norm`, `{prefix}norm.`; every tensor under
    /// `prefix` must be used, and all problems are reported together.
    pub fn load(
        l: &mut Loader,
        prefix: &str,
        config: &DecoderConfig,
    ) -> Result<TransformerDecoder> {
        if config.d_model == 0 || config.num_layers == 0 {
            return Err(Error::Invalid(format!(
                "decoder config needs d_model > 0 and num_layers > 0, got {config:?}"
            )));
        }
        let layers = (0..config.num_layers)
            .map(|i| DecoderLayer::load(l, &format!("{prefix}layers.{i}."), config))
            .collect::<Result<Vec<_>>>()?;
        let norm = if config.final_norm {
            Some(LayerNorm::load(
                l,
                &format!("{prefix}norm."),
                config.d_model,
                config.layer_norm_eps,
            )?)
        } else {
            None
        };
        Ok(TransformerDecoder {
            config: config.clone(),
            layers,
            norm,
        })
    }

    /// `tgt` [B, T, D], `memory` [B, S, D] → a new intermediate [B, T, D].
    pub fn forward(&self, plan: &mut PlanBuilder, tgt: Value, memory: Value) -> Result<Value> {
        let mut x = tgt;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(plan, x, memory, &format!("decoder.{i}"))?;
        }
        match &self.norm {
            Some(n) => n.forward(plan, x, "decoder.norm"),
            None => Ok(x),
        }
    }
}

/// The CPU twin: the same decoder from host weights, composed of the kernels' CPU twins.
pub mod cpu {
    use super::DecoderConfig;
    use crate::error::Result;
    use crate::kernels::activation::{cpu as act, Activation};
    use crate::kernels::attention::{cpu as attn, AttentionDesc, Rows};
    use crate::kernels::{elementwise::cpu as ew, layernorm::cpu as ln, linear::cpu as mm};
    use crate::nn::weights::WeightStore;

    struct Ctx<'a> {
        w: &'a WeightStore,
        prefix: String,
        c: &'a DecoderConfig,
    }

    impl Ctx<'_> {
        fn t(&self, name: &str) -> Result<Vec<f32>> {
            self.w.f32(&format!("{}{name}", self.prefix), None)
        }
        fn linear(&self, x: &[f32], p: &str, k: usize) -> Result<Vec<f32>> {
            Ok(mm::linear(
                x,
                &self.t(&format!("{p}weight"))?,
                Some(&self.t(&format!("{p}bias"))?),
                k,
            ))
        }
        fn norm(&self, x: &[f32], p: &str) -> Result<Vec<f32>> {
            Ok(ln::layernorm(
                x,
                &self.t(&format!("{p}weight"))?,
                &self.t(&format!("{p}bias"))?,
                self.c.layer_norm_eps,
            ))
        }
        fn mha(
            &self,
            x: &[f32],
            mem: &[f32],
            p: &str,
            b: usize,
            t: usize,
            s: usize,
        ) -> Result<Vec<f32>> {
            let d = self.c.d_model;
            let w = self.t(&format!("{p}in_proj_weight"))?;
            let bias = self.t(&format!("{p}in_proj_bias"))?;
            let q = mm::linear(x, &w[..d * d], Some(&bias[..d]), d);
            let k = mm::linear(mem, &w[d * d..2 * d * d], Some(&bias[d..2 * d]), d);
            let v = mm::linear(mem, &w[2 * d * d..], Some(&bias[2 * d..]), d);
            let dh = d / self.c.nhead;
            let desc = AttentionDesc {
                batch: b,
                t,
                s,
                heads: self.c.nhead,
                head_dim: dh,
                scale: 1.0 / (dh as f32).sqrt(),
                q: Rows::packed(0, t, d),
                k: Rows::packed(0, s, d),
                v: Rows::packed(0, s, d),
                out: Rows::packed(0, t, d),
            };
            let mut ctx = vec![0.0; b * t * d];
            attn::attention(&desc, &q, &k, &v, &mut ctx);
            self.linear(&ctx, &format!("{p}out_proj."), d)
        }
        fn ffn(&self, x: &[f32], p: &str) -> Result<Vec<f32>> {
            let a = Activation::from_name(&self.c.activation)?;
            let h = act::activation(a, &self.linear(x, &format!("{p}linear1."), self.c.d_model)?);
            self.linear(&h, &format!("{p}linear2."), self.c.dim_feedforward)
        }
    }

    #[allow(clippy::too_many_arguments)]
    /// `tgt` [b, t, D], `memory` [b, s, D] → [b, t, D], weights named `{prefix}layers.N.…`.
    pub fn forward(
        w: &WeightStore,
        prefix: &str,
        c: &DecoderConfig,
        tgt: &[f32],
        memory: &[f32],
        b: usize,
        t: usize,
        s: usize,
    ) -> Result<Vec<f32>> {
        let cx = Ctx {
            w,
            prefix: prefix.to_string(),
            c,
        };
        let mut x = tgt.to_vec();
        for i in 0..c.num_layers {
            let p = format!("layers.{i}.");
            if c.norm_first {
                let h = cx.norm(&x, &format!("{p}norm1."))?;
                x = ew::add(&x, &cx.mha(&h, &h, &format!("{p}self_attn."), b, t, t)?);
                let h = cx.norm(&x, &format!("{p}norm2."))?;
                x = ew::add(
                    &x,
                    &cx.mha(&h, memory, &format!("{p}multihead_attn."), b, t, s)?,
                );
                let h = cx.norm(&x, &format!("{p}norm3."))?;
                x = ew::add(&x, &cx.ffn(&h, &p)?);
            } else {
                x = cx.norm(
                    &ew::add(&x, &cx.mha(&x, &x, &format!("{p}self_attn."), b, t, t)?),
                    &format!("{p}norm1."),
                )?;
                x = cx.norm(
                    &ew::add(
                        &x,
                        &cx.mha(&x, memory, &format!("{p}multihead_attn."), b, t, s)?,
                    ),
                    &format!("{p}norm2."),
                )?;
                x = cx.norm(&ew::add(&x, &cx.ffn(&x, &p)?), &format!("{p}norm3."))?;
            }
        }
        if c.final_norm {
            x = cx.norm(&x, "norm.")?;
        }
        Ok(x)
    }
}
