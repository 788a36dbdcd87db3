//! Backward of the activations (`kernels::activation`) and of layer-scale, given dy = ∂L/∂y:
//!
//! * [`activation_backward`]: GELU (exact erf, as forward; forward has no tanh form), ReLU
//!   (0 at x = 0, as torch), SiLU — `dx = dy · act'(x)`, from the forward *input* x;
//! * [`swiglu_backward`]: forward's layout, x [rows, 2h] = `[gate | up]` along the last axis,
//!   dy [rows, h] → dx [rows, 2h] (both halves written);
//! * [`layer_scale_backward`]: `y = γ ⊙ x` with γ \[C\] over x [..., C]: `dx = γ ⊙ dy`
//!   (`elementwise::mul`), `dγ = Σ_rows x ⊙ dy` (row splits of at most
//!   [`MAX_CHUNK`](super::linear_backward::MAX_CHUNK) rows summed in split order: no atomics);
//!   dγ may accumulate ([`GradMode::Accumulate`]).
//!
//! The residual add `y = a + b` needs no kernel: its backward is the identity, `da = db = dy`
//! (pass dy's tensor on to both branches, or accumulate it into an existing gradient with
//! `elementwise::add`).

use super::linear_backward::{GradMode, MAX_CHUNK};
use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

pub use super::activation::Activation;

/// `shaders/activation_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/activation_backward.wgsl");

const B3: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
];
const SUM: KernelSpec = KernelSpec {
    family: "activation_backward",
    source: SOURCE,
    entry: "sum_partials",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Unused,
        Access::Unused,
        Access::Read,
    ],
};

fn spec(entry: &'static str) -> KernelSpec {
    KernelSpec {
        family: "activation_backward",
        source: SOURCE,
        entry,
        bindings: B3,
    }
}

/// `dx = dy · act'(x)`, all three the same number of elements.
pub fn activation_backward(
    plan: &mut PlanBuilder,
    act: Activation,
    x: Value,
    dy: Value,
    dx: Value,
) -> Result<()> {
    check_f32(plan, x, "activation backward input")?;
    check_f32(plan, dy, "activation backward output gradient")?;
    check_f32(plan, dx, "activation backward input gradient")?;
    let n = numel(plan, x);
    check_numel(plan, dy, "activation backward output gradient", n)?;
    check_numel(plan, dx, "activation backward input gradient", n)?;
    let entry = match act {
        Activation::Gelu => "gelu_backward",
        Activation::Relu => "relu_backward",
        Activation::Silu => "silu_backward",
    };
    let g = grid(plan, n, 256)?;
    let p = words(&[check_u32("elements", n)?, 0, 0, 0, 0, 0, 0, 0]);
    plan.dispatch(&spec(entry), &[], &p, &[dx, x, dy], g)
}

/// SwiGLU's backward: `x` [rows, 2h] (`[gate | up]`), `dy` [rows, h] → `dx` [rows, 2h].
pub fn swiglu_backward(plan: &mut PlanBuilder, x: Value, dy: Value, dx: Value) -> Result<()> {
    check_f32(plan, x, "SwiGLU backward input")?;
    check_f32(plan, dy, "SwiGLU backward output gradient")?;
    check_f32(plan, dx, "SwiGLU backward input gradient")?;
    let shape = plan.shape(x).to_vec();
    let last = *shape.last().unwrap_or(&0);
    if last == 0 || last % 2 != 0 {
        return Err(Error::shape(
            format!("SwiGLU backward input `{}`", plan.name(x)),
            "an even last dimension",
            format!("{shape:?}"),
        ));
    }
    let h = last / 2;
    let n = numel(plan, x) / 2;
    let ds = plan.shape(dy).to_vec();
    if ds.last() != Some(&h) || ds.iter().product::<usize>() != n {
        return Err(Error::shape(
            format!("SwiGLU backward output gradient `{}`", plan.name(dy)),
            format!("[..., {h}] with {} rows", n / h),
            format!("{ds:?}"),
        ));
    }
    check_numel(plan, dx, "SwiGLU backward input gradient", 2 * n)?;
    let g = grid(plan, n, 256)?;
    let p = words(&[check_u32("elements", n)?, h as u32, 0, 0, 0, 0, 0, 0]);
    plan.dispatch(&spec("swiglu_backward"), &[], &p, &[dx, x, dy], g)
}

/// Layer-scale's backward, `y = γ ⊙ x` for `x` [..., C], `gamma` \[C\]: `dx = γ ⊙ dy` (written)
/// and `dγ = Σ_rows x ⊙ dy` (written or accumulated per `mode`); `None` skips one.
pub fn layer_scale_backward(
    plan: &mut PlanBuilder,
    x: Value,
    gamma: Value,
    dy: Value,
    dx: Option<Value>,
    dgamma: Option<Value>,
    mode: GradMode,
) -> Result<()> {
    let (rows, c) = scale_dims(plan, x, gamma, dy)?;
    if let Some(dx) = dx {
        check_f32(plan, dx, "layer-scale backward input gradient")?;
        check_numel(plan, dx, "layer-scale backward input gradient", rows * c)?;
        super::elementwise::mul(plan, dy, gamma, dx)?;
    }
    if let Some(dg) = dgamma {
        let min_chunk = if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
            4096
        } else {
            256
        };
        let s = rows
            .div_ceil(min_chunk)
            .min((1 << 22) / c)
            .max(rows.div_ceil(MAX_CHUNK))
            .max(1);
        layer_scale_grad_split(plan, x, gamma, dy, dg, mode, s)?;
    }
    Ok(())
}

/// `(rows, C)` of a layer-scale, checked.
fn scale_dims(plan: &PlanBuilder, x: Value, gamma: Value, dy: Value) -> Result<(usize, usize)> {
    check_f32(plan, x, "layer-scale backward input")?;
    check_f32(plan, gamma, "layer-scale")?;
    check_f32(plan, dy, "layer-scale backward output gradient")?;
    let c = numel(plan, gamma);
    let xs = plan.shape(x).to_vec();
    if c == 0 || xs.last() != Some(&c) {
        return Err(Error::shape(
            format!(
                "layer-scale backward input `{}` (scale `{}`)",
                plan.name(x),
                plan.name(gamma)
            ),
            format!("[..., {c}] with C > 0"),
            format!("{xs:?}"),
        ));
    }
    let n = numel(plan, x);
    check_numel(plan, dy, "layer-scale backward output gradient", n)?;
    Ok((n / c, c))
}

/// dγ of [`layer_scale_backward`] with an explicit number of row splits (tests, benchmarks).
pub fn layer_scale_grad_split(
    plan: &mut PlanBuilder,
    x: Value,
    gamma: Value,
    dy: Value,
    dgamma: Value,
    mode: GradMode,
    splits: usize,
) -> Result<()> {
    let (rows, c) = scale_dims(plan, x, gamma, dy)?;
    check_f32(plan, dgamma, "layer-scale gradient")?;
    check_numel(plan, dgamma, "layer-scale gradient", c)?;
    let s = splits.clamp(1, rows.max(1));
    let chunk = rows.div_ceil(s).max(1);
    if splits == 0 || chunk > MAX_CHUNK || s > 65_535 {
        return Err(Error::Invalid(format!(
            "layer-scale backward: {splits} row splits of {rows} rows (each split must hold at \
             most {MAX_CHUNK} rows, and there may be at most 65535 splits)"
        )));
    }
    let u = check_u32;
    let params = |flags: u32| -> Result<Vec<u8>> {
        Ok(words(&[
            u("channels", c)?,
            0,
            u("rows", rows)?,
            flags,
            u("chunk", chunk)?,
            u("splits", s)?,
            u("len", c)?,
            0,
        ]))
    };
    let acc = (mode == GradMode::Accumulate) as u32;
    let g = grid(plan, s * c, 256)?;
    if s == 1 {
        // Also the zero-row case: the loop runs no rows and writes 0 (or leaves dγ + 0).
        return plan.dispatch(&spec("scale_grad"), &[], &params(acc)?, &[dgamma, x, dy], g);
    }
    u("layer-scale partials", s * c)?;
    let part = plan.temp("layer-scale dγ partials", &[s, c])?;
    plan.dispatch(&spec("scale_grad"), &[], &params(0)?, &[part, x, dy], g)?;
    let g = grid(plan, c, 256)?;
    plan.dispatch(&SUM, &[], &params(acc)?, &[dgamma, part], g)
}

/// CPU twins (f64), from the forward twin `activation::cpu::apply`'s definitions.
pub mod cpu {
    use super::Activation;
    use std::f64::consts::{PI, SQRT_2};

    /// act'(v) in f64.
    pub fn derivative(act: Activation, v: f64) -> f64 {
        match act {
            Activation::Gelu => {
                let cdf = 0.5 * (1.0 + crate::kernels::activation::cpu::erf(v / SQRT_2));
                cdf + v * (-0.5 * v * v).exp() / (2.0 * PI).sqrt()
            }
            Activation::Relu => {
                if v > 0.0 {
                    1.0
                } else {
                    0.0
                }
            }
            Activation::Silu => {
                let s = 1.0 / (1.0 + (-v).exp());
                s * (1.0 + v * (1.0 - s))
            }
        }
    }

    /// `dx = dy · act'(x)`.
    pub fn activation_backward(act: Activation, x: &[f32], dy: &[f32]) -> Vec<f32> {
        x.iter()
            .zip(dy)
            .map(|(&v, &d)| (d as f64 * derivative(act, v as f64)) as f32)
            .collect()
    }

    /// SwiGLU: `x` [rows, 2h] = `[gate | up]`, `dy` [rows, h] → dx [rows, 2h].
    pub fn swiglu_backward(x: &[f32], dy: &[f32], h: usize) -> Vec<f32> {
        let mut dx = vec![0.0; x.len()];
        for (r, (row, d)) in x.chunks_exact(2 * h).zip(dy.chunks_exact(h)).enumerate() {
            for j in 0..h {
                let (g, u, d) = (row[j] as f64, row[h + j] as f64, d[j] as f64);
                let silu = g / (1.0 + (-g).exp());
                dx[r * 2 * h + j] = (d * u * derivative(Activation::Silu, g)) as f32;
                dx[r * 2 * h + h + j] = (d * silu) as f32;
            }
        }
        dx
    }

    /// Layer-scale `y = γ ⊙ x`: `(dx, dγ)` = (γ ⊙ dy, Σ_rows x ⊙ dy (+ `prev`)).
    pub fn layer_scale_backward(
        x: &[f32],
        gamma: &[f32],
        dy: &[f32],
        prev: Option<&[f32]>,
    ) -> (Vec<f32>, Vec<f32>) {
        let c = gamma.len();
        let dx = dy
            .iter()
            .enumerate()
            .map(|(i, &d)| (d as f64 * gamma[i % c] as f64) as f32)
            .collect();
        let dg = (0..c)
            .map(|j| {
                let mut acc = prev.map_or(0.0, |p| p[j] as f64);
                for r in 0..x.len() / c {
                    acc += x[r * c + j] as f64 * dy[r * c + j] as f64;
                }
                acc as f32
            })
            .collect();
        (dx, dg)
    }
}
