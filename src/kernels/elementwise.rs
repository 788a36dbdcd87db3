//! Elementwise arithmetic with a broadcast second operand: add, multiply, per-channel scale,
//! and the layer-scaled residual `a + b ⊙ s`.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/elementwise.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/elementwise.wgsl");

const B3: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
];
const B4: &[Access] = &[
    Access::Uniform,
    Access::ReadWrite,
    Access::Read,
    Access::Read,
    Access::Read,
];
const ADD: KernelSpec = KernelSpec {
    family: "elementwise",
    source: SOURCE,
    entry: "add",
    bindings: B3,
};
const MUL: KernelSpec = KernelSpec {
    family: "elementwise",
    source: SOURCE,
    entry: "mul",
    bindings: B3,
};
const ADD_SCALED: KernelSpec = KernelSpec {
    family: "elementwise",
    source: SOURCE,
    entry: "add_scaled",
    bindings: B4,
};

fn periodic(
    plan: &mut PlanBuilder,
    spec: &KernelSpec,
    a: Value,
    b: Value,
    out: Value,
) -> Result<()> {
    check_f32(plan, a, "input")?;
    check_f32(plan, b, "operand")?;
    let n = numel(plan, a);
    let b_len = numel(plan, b);
    if b_len == 0 || n % b_len != 0 {
        return Err(Error::shape(
            format!("operand `{}` of {}", plan.name(b), spec.entry),
            format!("a period dividing {n} (the input `{}`)", plan.name(a)),
            format!("{:?}", plan.shape(b)),
        ));
    }
    check_numel(plan, out, "output", n)?;
    let p = words(&[check_u32("elements", n)?, b_len as u32, 1, 0]);
    let g = grid(plan, n, 256)?;
    plan.dispatch(spec, &[], &p, &[out, a, b], g)
}

/// `out[i] = a[i] + b[i % len(b)]` (b broadcasts over a's leading dims).
pub fn add(plan: &mut PlanBuilder, a: Value, b: Value, out: Value) -> Result<()> {
    periodic(plan, &ADD, a, b, out)
}

/// `out[i] = a[i] · b[i % len(b)]`; with `b` of length C this is a per-channel scale.
pub fn mul(plan: &mut PlanBuilder, a: Value, b: Value, out: Value) -> Result<()> {
    periodic(plan, &MUL, a, b, out)
}

/// `out[i] = a[i] + b[i] · s[i % len(s)]`: a residual with layer-scale `s` \[C\].
pub fn add_scaled(plan: &mut PlanBuilder, a: Value, b: Value, s: Value, out: Value) -> Result<()> {
    check_f32(plan, a, "input")?;
    check_f32(plan, s, "scale")?;
    let n = numel(plan, a);
    check_numel(plan, b, "addend", n)?;
    check_numel(plan, out, "output", n)?;
    let s_len = numel(plan, s);
    if s_len == 0 || n % s_len != 0 {
        return Err(Error::shape(
            format!("scale `{}`", plan.name(s)),
            format!("a length dividing {n}"),
            format!("{:?}", plan.shape(s)),
        ));
    }
    let p = words(&[check_u32("elements", n)?, 1, s_len as u32, 0]);
    let g = grid(plan, n, 256)?;
    plan.dispatch(&ADD_SCALED, &[], &p, &[out, a, b, s], g)
}

/// CPU twins.
pub mod cpu {
    /// `a[i] + b[i % len(b)]`.
    pub fn add(a: &[f32], b: &[f32]) -> Vec<f32> {
        a.iter()
            .enumerate()
            .map(|(i, &x)| (x as f64 + b[i % b.len()] as f64) as f32)
            .collect()
    }
    /// `a[i] · b[i % len(b)]`.
    pub fn mul(a: &[f32], b: &[f32]) -> Vec<f32> {
        a.iter()
            .enumerate()
            .map(|(i, &x)| (x as f64 * b[i % b.len()] as f64) as f32)
            .collect()
    }
    /// `a[i] + b[i] · s[i % len(s)]`.
    pub fn add_scaled(a: &[f32], b: &[f32], s: &[f32]) -> Vec<f32> {
        a.iter()
            .zip(b)
            .enumerate()
            .map(|(i, (&x, &y))| (x as f64 + y as f64 * s[i % s.len()] as f64) as f32)
            .collect()
    }
}
