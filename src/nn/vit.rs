//! The pre-norm vision-transformer block shared by DINOv2 and WiLoR's ViT:
//! `x += ls1 ⊙ attn(norm1(x)); x += ls2 ⊙ ffn(norm2(x))`, with optional layer-scale and
//! either a GELU MLP or DINOv2's SwiGLU feed-forward.

use super::attention::MultiHeadAttention;
use super::layers::{LayerNorm, Linear, Mlp};
use crate::error::Result;
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::{activation, elementwise};

/// The feed-forward part of a block.
#[derive(Clone, Debug)]
pub enum FeedForward {
    /// `fc2(act(fc1(x)))`.
    Mlp(Mlp),
    /// `w_out(silu(gate) ⊙ up)` with `w_in` = [gate; up] fused along the output axis.
    SwiGlu {
        /// Fused gate and up projections `[2H, D]`: rows 0..H the gate, H..2H the up.
        w_in: Linear,
        /// Down projection `[D, H]`.
        w_out: Linear,
    },
}

impl FeedForward {
    /// `x` [..., D] → a new intermediate [..., D].
    pub fn forward(&self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        match self {
            FeedForward::Mlp(m) => m.forward(plan, x, name),
            FeedForward::SwiGlu { w_in, w_out } => {
                let h = w_in.forward(plan, x, &format!("{name}.gate_up"))?;
                let mut shape = plan.shape(h).to_vec();
                if let Some(l) = shape.last_mut() {
                    *l /= 2;
                }
                let g = plan.temp(&format!("{name}.swiglu"), &shape)?;
                activation::swiglu(plan, h, g)?;
                w_out.forward(plan, g, name)
            }
        }
    }
}

/// One pre-norm transformer block.
#[derive(Clone, Debug)]
pub struct VitBlock {
    /// LayerNorm before attention.
    pub norm1: LayerNorm,
    /// Self-attention.
    pub attn: MultiHeadAttention,
    /// Layer-scale of the attention branch `[D]`, if any.
    pub layer_scale1: Option<Tensor>,
    /// LayerNorm before the feed-forward.
    pub norm2: LayerNorm,
    /// The feed-forward (MLP or SwiGLU).
    pub ffn: FeedForward,
    /// Layer-scale of the feed-forward branch `[D]`, if any.
    pub layer_scale2: Option<Tensor>,
}

impl VitBlock {
    /// `x` [B, T, D] → a new intermediate [B, T, D].
    pub fn forward(&self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        let h = self.norm1.forward(plan, x, &format!("{name}.norm1"))?;
        let a = self.attn.forward_self(plan, h, &format!("{name}.attn"))?;
        let x = residual(
            plan,
            x,
            a,
            self.layer_scale1.as_ref(),
            &format!("{name}.res1"),
        )?;
        let h = self.norm2.forward(plan, x, &format!("{name}.norm2"))?;
        let f = self.ffn.forward(plan, h, &format!("{name}.ffn"))?;
        residual(
            plan,
            x,
            f,
            self.layer_scale2.as_ref(),
            &format!("{name}.out"),
        )
    }
}

/// `x + scale ⊙ y` (or `x + y`) into a new intermediate.
fn residual(
    plan: &mut PlanBuilder,
    x: Value,
    y: Value,
    scale: Option<&Tensor>,
    name: &str,
) -> Result<Value> {
    let shape = plan.shape(x).to_vec();
    let out = plan.temp(name, &shape)?;
    match scale {
        Some(s) => {
            let sv = plan.external(s);
            elementwise::add_scaled(plan, x, y, sv, out)?
        }
        None => elementwise::add(plan, x, y, out)?,
    }
    Ok(out)
}
