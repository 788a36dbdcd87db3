//! Linear, LayerNorm and the two-layer MLP, as plan-recording layers.

use super::weights::Loader;
use crate::error::Result;
use crate::gpu::{PlanBuilder, Tensor, Value};
use crate::kernels::activation::{self, Activation};
use crate::kernels::layernorm;

/// torch `nn.Linear`: `y = x · Wᵀ + b`, W `[out, in]` (f32, f16 or bf16), b `[out]` f32.
#[derive(Clone, Debug)]
pub struct Linear {
    /// Weight W `[out, in]` (f32, f16 or bf16).
    pub weight: Tensor,
    /// Bias b `[out]` (f32), if the layer has one.
    pub bias: Option<Tensor>,
}

impl Linear {
    /// Loads `{prefix}weight` [out, in] and, when `bias`, `{prefix}bias` \[out\].
    pub fn load(
        l: &mut Loader,
        prefix: &str,
        out_dim: usize,
        in_dim: usize,
        bias: bool,
    ) -> Result<Linear> {
        let weight = l.matrix(&format!("{prefix}weight"), &[out_dim, in_dim])?;
        let bias = if bias {
            Some(l.f32(&format!("{prefix}bias"), &[out_dim])?)
        } else {
            None
        };
        Ok(Linear { weight, bias })
    }

    /// Output features.
    pub fn out_dim(&self) -> usize {
        self.weight.shape()[0]
    }

    /// `x` [..., in] → a new intermediate [..., out].
    pub fn forward(&self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        let mut shape = plan.shape(x).to_vec();
        if let Some(last) = shape.last_mut() {
            *last = self.out_dim();
        }
        let out = plan.temp(name, &shape)?;
        self.forward_into(plan, x, out)?;
        Ok(out)
    }

    /// `x` [..., in] → `out` [..., out].
    pub fn forward_into(&self, plan: &mut PlanBuilder, x: Value, out: Value) -> Result<()> {
        let w = plan.external(&self.weight);
        let b = self.bias.as_ref().map(|b| plan.external(b));
        crate::kernels::linear::linear(plan, x, w, b, out)
    }
}

/// torch `nn.LayerNorm` over the last axis, affine.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    /// Scale γ `[dim]` (f32).
    pub weight: Tensor,
    /// Shift β `[dim]` (f32).
    pub bias: Tensor,
    /// ε added to the variance.
    pub eps: f32,
}

impl LayerNorm {
    /// Loads `{prefix}weight` and `{prefix}bias`, both \[dim\].
    pub fn load(l: &mut Loader, prefix: &str, dim: usize, eps: f32) -> Result<LayerNorm> {
        Ok(LayerNorm {
            weight: l.f32(&format!("{prefix}weight"), &[dim])?,
            bias: l.f32(&format!("{prefix}bias"), &[dim])?,
            eps,
        })
    }

    /// `x` → a new normalised intermediate of the same shape.
    pub fn forward(&self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        let shape = plan.shape(x).to_vec();
        let out = plan.temp(name, &shape)?;
        let (g, b) = (plan.external(&self.weight), plan.external(&self.bias));
        layernorm::layernorm(plan, x, g, b, self.eps, out)?;
        Ok(out)
    }
}

/// `fc2(act(fc1(x)))`, torch's feed-forward block (dropout is identity at inference).
#[derive(Clone, Debug)]
pub struct Mlp {
    /// First projection `[in] → [hidden]`.
    pub fc1: Linear,
    /// Second projection `[hidden] → [out]`.
    pub fc2: Linear,
    /// Activation between the two projections.
    pub act: Activation,
}

impl Mlp {
    /// `x` [..., in] → a new intermediate [..., out].
    pub fn forward(&self, plan: &mut PlanBuilder, x: Value, name: &str) -> Result<Value> {
        let h = self.fc1.forward(plan, x, &format!("{name}.hidden"))?;
        let shape = plan.shape(h).to_vec();
        let a = plan.temp(&format!("{name}.act"), &shape)?;
        activation::activation(plan, self.act, h, a)?;
        self.fc2.forward(plan, a, name)
    }
}
