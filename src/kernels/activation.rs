//! Activations: GELU (exact erf form, torch's default), ReLU, SiLU, and the SwiGLU gate.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/activation.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/activation.wgsl");

const B: &[Access] = &[Access::Uniform, Access::ReadWrite, Access::Read];

/// An elementwise activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `0.5 x (1 + erf(x/√2))`.
    Gelu,
    /// `max(x, 0)`.
    Relu,
    /// `x · sigmoid(x)`.
    Silu,
}

impl Activation {
    /// Parses torch/transformers names: `gelu`, `relu`, `silu`/`swish`.
    pub fn from_name(name: &str) -> Result<Activation> {
        match name {
            "gelu" => Ok(Activation::Gelu),
            "relu" => Ok(Activation::Relu),
            "silu" | "swish" => Ok(Activation::Silu),
            other => Err(Error::Invalid(format!(
                "unknown activation `{other}` (expected gelu, relu or silu)"
            ))),
        }
    }
    fn entry(self) -> &'static str {
        match self {
            Activation::Gelu => "gelu",
            Activation::Relu => "relu",
            Activation::Silu => "silu",
        }
    }
}

/// `out = act(x)`, same shape.
pub fn activation(plan: &mut PlanBuilder, act: Activation, x: Value, out: Value) -> Result<()> {
    check_f32(plan, x, "input")?;
    let n = numel(plan, x);
    check_numel(plan, out, "output", n)?;
    let spec = KernelSpec {
        family: "activation",
        source: SOURCE,
        entry: act.entry(),
        bindings: B,
    };
    let g = grid(plan, n, 256)?;
    plan.dispatch(
        &spec,
        &[],
        &words(&[check_u32("elements", n)?, 0, 0, 0]),
        &[out, x],
        g,
    )
}

/// SwiGLU gate: `x` [rows, 2h] holding `[gate | up]` → `out` [rows, h] = silu(gate) · up.
pub fn swiglu(plan: &mut PlanBuilder, x: Value, out: Value) -> Result<()> {
    check_f32(plan, x, "input")?;
    let shape = plan.shape(x).to_vec();
    let last = *shape.last().unwrap_or(&0);
    if last == 0 || last % 2 != 0 {
        return Err(Error::shape(
            format!("SwiGLU input `{}`", plan.name(x)),
            "an even last dimension",
            format!("{shape:?}"),
        ));
    }
    let h = last / 2;
    let n = numel(plan, x) / 2;
    check_numel(plan, out, "SwiGLU output", n)?;
    let spec = KernelSpec {
        family: "activation",
        source: SOURCE,
        entry: "swiglu",
        bindings: B,
    };
    let g = grid(plan, n, 256)?;
    plan.dispatch(
        &spec,
        &[],
        &words(&[check_u32("elements", n)?, h as u32, 0, 0]),
        &[out, x],
        g,
    )
}

/// CPU twins (f64).
pub mod cpu {
    use super::Activation;

    /// erf in f64: Maclaurin series for |x| < 3, continued fraction for erfc beyond.
    pub fn erf(x: f64) -> f64 {
        let z = x.abs();
        let r = if z < 3.0 {
            // erf z = 2/√π Σ (-1)^n z^(2n+1) / (n! (2n+1))
            let mut term = z;
            let mut sum = z;
            let z2 = z * z;
            let mut n = 0.0;
            while term.abs() > 1e-17 * sum.abs() {
                n += 1.0;
                term *= -z2 / n;
                sum += term / (2.0 * n + 1.0);
            }
            sum * std::f64::consts::FRAC_2_SQRT_PI
        } else {
            // erfc z = exp(-z²)/√π · 1/(z + 1/2/(z + 1/(z + 3/2/(z + ...)))), Lentz-free backward form
            let mut f = 0.0;
            for k in (1..60).rev() {
                f = (k as f64 * 0.5) / (z + f);
            }
            1.0 - (-z * z).exp() / std::f64::consts::PI.sqrt() / (z + f)
        };
        if x < 0.0 {
            -r
        } else {
            r
        }
    }

    /// `act(v)` in f64 (the definition the f32 twins round; backward twins are checked
    /// against its central differences).
    pub fn apply(act: Activation, v: f64) -> f64 {
        match act {
            Activation::Gelu => 0.5 * v * (1.0 + erf(v / std::f64::consts::SQRT_2)),
            Activation::Relu => v.max(0.0),
            Activation::Silu => v / (1.0 + (-v).exp()),
        }
    }

    /// `act(x)` elementwise.
    pub fn activation(act: Activation, x: &[f32]) -> Vec<f32> {
        x.iter().map(|&v| apply(act, v as f64) as f32).collect()
    }

    /// `x` [rows, 2h] → silu(x[:, :h]) · x[:, h:].
    pub fn swiglu(x: &[f32], h: usize) -> Vec<f32> {
        x.chunks_exact(2 * h)
            .flat_map(|row| {
                (0..h).map(move |j| {
                    (apply(Activation::Silu, row[j] as f64) * row[h + j] as f64) as f32
                })
            })
            .collect()
    }
}
