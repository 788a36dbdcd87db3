//! Multi-head attention with torch `nn.MultiheadAttention` semantics (batch_first, no mask,
//! dropout off), self or cross, from torch's packed `in_proj_weight` or separate q/k/v.

use super::layers::Linear;
use super::weights::{concat_rows, slice_rows, Loader};
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Value};
use crate::kernels::attention::{self, AttentionDesc, Rows};

/// How the input projections are held on the device.
#[derive(Clone, Debug)]
enum Projection {
    /// One `[3D, D]` matmul for self-attention: q | k | v side by side.
    Packed(Linear),
    /// `[D, D]` for the queries and `[2D, D]` for keys | values (cross-attention).
    Split { q: Linear, kv: Linear },
}

/// Multi-head attention over `[B, T, D]` inputs.
#[derive(Clone, Debug)]
pub struct MultiHeadAttention {
    /// Model width D.
    pub dim: usize,
    /// Number of heads; D / heads channels each.
    pub heads: usize,
    proj: Projection,
    /// Output projection `[D, D]`.
    pub out_proj: Linear,
}

/// Which attention a module will be used for; decides the projection layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttentionKind {
    /// Queries, keys and values from the same tokens (packed `[3D, D]` projection).
    SelfAttention,
    /// Queries from one sequence, keys and values from another (split projections).
    CrossAttention,
}

impl MultiHeadAttention {
    fn check_heads(l: &mut Loader, prefix: &str, dim: usize, heads: usize) {
        if heads == 0 || dim % heads != 0 {
            l.problem(format!(
                "`{prefix}`: embedding dim {dim} is not divisible by {heads} heads"
            ));
        } else if dim / heads > attention::MAX_HEAD_DIM {
            l.problem(format!(
                "`{prefix}`: head dim {} exceeds the supported {}",
                dim / heads,
                attention::MAX_HEAD_DIM
            ));
        }
    }

    /// From torch's `{prefix}in_proj_weight` [3D, D], `in_proj_bias`, `out_proj.{weight,bias}`.
    pub fn load_torch(
        l: &mut Loader,
        prefix: &str,
        dim: usize,
        heads: usize,
        kind: AttentionKind,
    ) -> Result<Self> {
        Self::check_heads(l, prefix, dim, heads);
        let w = l
            .host(&format!("{prefix}in_proj_weight"), &[3 * dim, dim])
            .cloned();
        let b = l
            .host(&format!("{prefix}in_proj_bias"), &[3 * dim])
            .cloned();
        let name = |s: &str| format!("{prefix}{s}");
        let linear = |l: &mut Loader, n: &str, r0: usize, r1: usize| -> Result<Linear> {
            match (&w, &b) {
                (Some(w), Some(b)) => {
                    let weight = l.upload_host(&name(n), &slice_rows(w, r0, r1))?;
                    let bias = l.gpu().upload(
                        &name(&format!("{n}.bias")),
                        &[r1 - r0],
                        &slice_rows(b, r0, r1).to_f32(),
                    )?;
                    Ok(Linear {
                        weight,
                        bias: Some(bias),
                    })
                }
                _ => Ok(Linear {
                    weight: l.gpu().upload(&name(n), &[1, 1], &[0.0])?,
                    bias: None,
                }),
            }
        };
        let proj = match kind {
            AttentionKind::SelfAttention => Projection::Packed(linear(l, "in_proj", 0, 3 * dim)?),
            AttentionKind::CrossAttention => Projection::Split {
                q: linear(l, "in_proj.q", 0, dim)?,
                kv: linear(l, "in_proj.kv", dim, 3 * dim)?,
            },
        };
        let out_proj = Linear::load(l, &name("out_proj."), dim, dim, true)?;
        Ok(MultiHeadAttention {
            dim,
            heads,
            proj,
            out_proj,
        })
    }

    /// Self-attention from an already packed input projection `qkv` ([3D, D]: q | k | v rows,
    /// e.g. timm's `attn.qkv`) and the output projection (timm's `attn.proj`). The caller
    /// checks that `heads` divides `dim` and the head dim is supported.
    pub fn from_packed(dim: usize, heads: usize, qkv: Linear, out_proj: Linear) -> Self {
        MultiHeadAttention {
            dim,
            heads,
            proj: Projection::Packed(qkv),
            out_proj,
        }
    }

    /// From separate projections `{q}weight`, `{k}weight`, `{v}weight` (+ biases when `bias`)
    /// and the output projection `{out}weight`/`bias` — e.g. the model hub's DINOv2 names.
    /// Self-attention packs them into one matmul.
    #[allow(clippy::too_many_arguments)]
    pub fn load_separate(
        l: &mut Loader,
        q: &str,
        k: &str,
        v: &str,
        out: &str,
        dim: usize,
        heads: usize,
        bias: bool,
    ) -> Result<Self> {
        Self::check_heads(l, q, dim, heads);
        let ws: Vec<_> = [q, k, v]
            .iter()
            .map(|p| l.host(&format!("{p}weight"), &[dim, dim]).cloned())
            .collect();
        let bs: Vec<_> = if bias {
            [q, k, v]
                .iter()
                .map(|p| l.host(&format!("{p}bias"), &[dim]).cloned())
                .collect()
        } else {
            vec![]
        };
        let packed_name = format!("{q}+{k}+{v}");
        let weight = match ws
            .iter()
            .map(Option::as_ref)
            .collect::<Option<Vec<_>>>()
            .and_then(|p| concat_rows(&p))
        {
            Some(w) => l.upload_host(&packed_name, &w)?,
            None => {
                if ws.iter().all(Option::is_some) {
                    l.problem(format!("`{q}`, `{k}`, `{v}` weights differ in dtype"));
                }
                l.gpu().upload(&packed_name, &[1, 1], &[0.0])?
            }
        };
        let bias_t = if bias {
            let mut all = Vec::with_capacity(3 * dim);
            for b in &bs {
                all.extend(b.as_ref().map_or(vec![0.0; dim], |b| b.to_f32()));
            }
            Some(
                l.gpu()
                    .upload(&format!("{packed_name}.bias"), &[3 * dim], &all)?,
            )
        } else {
            None
        };
        let out_proj = Linear::load(l, out, dim, dim, bias)?;
        Ok(MultiHeadAttention {
            dim,
            heads,
            proj: Projection::Packed(Linear {
                weight,
                bias: bias_t,
            }),
            out_proj,
        })
    }

    fn bt(plan: &PlanBuilder, x: Value, dim: usize) -> Result<(usize, usize)> {
        match plan.shape(x) {
            [b, t, d] if *d == dim => Ok((*b, *t)),
            s => Err(Error::shape(
                format!("attention input `{}`", plan.name(x)),
                format!("[B, T, {dim}]"),
                format!("{s:?}"),
            )),
        }
    }

    /// Self-attention: `x` [B, T, D] → a new intermediate [B, T, D].
    pub fn forward_self(&self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        let d = self.dim;
        let (b, t) = Self::bt(plan, x, d)?;
        let ctx = plan.temp(&format!("{name}.context"), &[b, t, d])?;
        match &self.proj {
            Projection::Packed(qkv) => {
                let p = qkv.forward(plan, x, &format!("{name}.qkv"))?;
                let desc = self.desc(
                    b,
                    t,
                    t,
                    Rows::packed(0, t, 3 * d),
                    Rows::packed(d, t, 3 * d),
                    Rows::packed(2 * d, t, 3 * d),
                );
                attention::attention(plan, &desc, p, p, p, ctx)?;
            }
            Projection::Split { q, kv } => {
                let qv = q.forward(plan, x, &format!("{name}.q"))?;
                let kvv = kv.forward(plan, x, &format!("{name}.kv"))?;
                let desc = self.desc(
                    b,
                    t,
                    t,
                    Rows::packed(0, t, d),
                    Rows::packed(0, t, 2 * d),
                    Rows::packed(d, t, 2 * d),
                );
                attention::attention(plan, &desc, qv, kvv, kvv, ctx)?;
            }
        }
        self.out_proj.forward(plan, ctx, name)
    }

    /// Cross-attention: queries from `x` [B, T, D], keys and values from `memory` [B, S, D].
    pub fn forward_cross(
        &self,
        plan: &mut PlanBuilder,
        x: Value,
        memory: Value,
        name: &str,
    ) -> Result<Value> {
        let d = self.dim;
        let (b, t) = Self::bt(plan, x, d)?;
        let (bm, s) = Self::bt(plan, memory, d)?;
        if bm != b {
            return Err(Error::shape(
                format!("cross-attention memory `{}`", plan.name(memory)),
                format!("batch {b}"),
                format!("batch {bm}"),
            ));
        }
        let ctx = plan.temp(&format!("{name}.context"), &[b, t, d])?;
        match &self.proj {
            Projection::Split { q, kv } => {
                let qv = q.forward(plan, x, &format!("{name}.q"))?;
                let kvv = kv.forward(plan, memory, &format!("{name}.kv"))?;
                let desc = self.desc(
                    b,
                    t,
                    s,
                    Rows::packed(0, t, d),
                    Rows::packed(0, s, 2 * d),
                    Rows::packed(d, s, 2 * d),
                );
                attention::attention(plan, &desc, qv, kvv, kvv, ctx)?;
            }
            Projection::Packed(qkv) => {
                // Project both inputs with the packed weight and use the parts that apply.
                let pq = qkv.forward(plan, x, &format!("{name}.qkv_x"))?;
                let pm = qkv.forward(plan, memory, &format!("{name}.qkv_mem"))?;
                let desc = self.desc(
                    b,
                    t,
                    s,
                    Rows::packed(0, t, 3 * d),
                    Rows::packed(d, s, 3 * d),
                    Rows::packed(2 * d, s, 3 * d),
                );
                attention::attention(plan, &desc, pq, pm, pm, ctx)?;
            }
        }
        self.out_proj.forward(plan, ctx, name)
    }

    fn desc(&self, b: usize, t: usize, s: usize, q: Rows, k: Rows, v: Rows) -> AttentionDesc {
        let dh = self.dim / self.heads.max(1);
        AttentionDesc {
            batch: b,
            t,
            s,
            heads: self.heads,
            head_dim: dh,
            scale: 1.0 / (dh as f32).sqrt(),
            q,
            k,
            v,
            out: Rows::packed(0, t, self.dim),
        }
    }
}
