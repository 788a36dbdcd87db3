//! Similarity transform of one point set for B hypotheses (EC-fit's object pose), and its
//! backward to the pose parameters through PyTorch3D's 6D Gram–Schmidt.
//!
//! A hypothesis is 10 numbers: `d6[0..6]` — the first two **rows** of R before Gram–Schmidt, as
//! [`rotations::cpu::rot6d_to_matrix`](super::rotations::cpu::rot6d_to_matrix) — `t[6..9]`
//! (metres) and `log_scale[9]`; a point p (metres) maps to `exp(log_scale) · R · p + t`.
//!
//! [`RigidOptions`] picks two variants, both for forward and backward; its default is the layout
//! above, bit for bit:
//!
//! * [`Scale::Linear`] reads `params[9]` as the scale s itself (`s · R · p + t`): published
//!   EC-fit optimises s directly, so its gradient is ∂L/∂s, not ∂L/∂log s;
//! * [`Template::PerHypothesis`] takes `points` [B, N, 3], one point set per hypothesis, instead
//!   of one [N, 3] template shared by the batch: EC-fit re-bases each stage on the previous
//!   stage's posed vertices, which differ per hypothesis.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/rigid.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/rigid.wgsl");

/// Numbers per hypothesis in `params`.
pub const PARAMS: usize = 10;

use Access::{Read as R, ReadWrite as W, Uniform as U};
const FORWARD: KernelSpec = KernelSpec {
    family: "rigid",
    source: SOURCE,
    entry: "rigid_forward",
    bindings: &[U, W, R, R],
};
const BACKWARD: KernelSpec = KernelSpec {
    family: "rigid",
    source: SOURCE,
    entry: "rigid_backward",
    bindings: &[U, W, R, R, R],
};

/// What `params[9]` means.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Scale {
    /// `params[9]` is log s (the default; EC-fit's `OBJECT_PARAMS` layout): s = `exp(params[9])`,
    /// and the backward gives ∂L/∂log s.
    #[default]
    Log,
    /// `params[9]` is s itself (published EC-fit's parametrisation), and the backward gives
    /// ∂L/∂s.
    Linear,
}

/// Where the points of each hypothesis come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Template {
    /// `points` [N, 3], one template shared by all B hypotheses (the default).
    #[default]
    Shared,
    /// `points` [B, N, 3], hypothesis b transforms its own row.
    PerHypothesis,
}

/// Variants of the transform; `RigidOptions::default()` is the original kernel, bit for bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RigidOptions {
    /// What `params[9]` means.
    pub scale: Scale,
    /// Shared or per-hypothesis points.
    pub template: Template,
}

impl RigidOptions {
    /// The two flag words of the parameter block (linear scale, per-hypothesis points).
    fn words(self) -> [u32; 2] {
        [
            (self.scale == Scale::Linear) as u32,
            (self.template == Template::PerHypothesis) as u32,
        ]
    }
}

/// Checks `params` [B, 10] and `points` ([N ≥ 1, 3], or [B, N, 3] per hypothesis); returns N.
fn check_inputs(
    plan: &PlanBuilder,
    batch: usize,
    params: Value,
    points: Value,
    template: Template,
) -> Result<usize> {
    if batch == 0 {
        return Err(Error::Invalid(
            "rigid transform: batch must be at least 1 hypothesis".into(),
        ));
    }
    check_f32(plan, params, "rigid params")?;
    check_f32(plan, points, "rigid points")?;
    check_numel(plan, params, "rigid params [B, 10]", batch * PARAMS)?;
    let (rows, want) = match template {
        Template::Shared => (1, "[N ≥ 1, 3]".to_string()),
        Template::PerHypothesis => (batch, format!("[B = {batch}, N ≥ 1, 3] (per hypothesis)")),
    };
    let n = numel(plan, points);
    if n == 0 || n % (3 * rows) != 0 {
        return Err(Error::shape(
            format!("rigid points `{}`", plan.name(points)),
            want,
            format!("{:?}", plan.shape(points)),
        ));
    }
    let n = n / rows;
    check_u32("rigid outputs B·N·3", batch * n)?;
    Ok(n / 3)
}

/// `params` [B, 10] (see the module docs) and `points` (metres; [N, 3] shared by all B, or
/// [B, N, 3] with [`Template::PerHypothesis`]) → `out` [B, N, 3] = s · R · p + t, metres, with
/// s = `exp(params[9])` ([`Scale::Log`], the default) or `params[9]` ([`Scale::Linear`]).
pub fn rigid_forward(
    plan: &mut PlanBuilder,
    batch: usize,
    params: Value,
    points: Value,
    out: Value,
    opts: RigidOptions,
) -> Result<()> {
    // llvmpipe pays a fixed cost per workgroup: 2048 points per workgroup there (measured 2.8×
    // faster than 64 at B = 64, N = 3000), one point per invocation on GPUs.
    let chunk = if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        2048
    } else {
        64
    };
    rigid_forward_with_chunk(plan, batch, params, points, out, opts, chunk)
}

/// [`rigid_forward`] with an explicit number of points per workgroup (`chunk`, a positive
/// multiple of 64; the 64 lanes of a workgroup stride over its chunk).
pub fn rigid_forward_with_chunk(
    plan: &mut PlanBuilder,
    batch: usize,
    params: Value,
    points: Value,
    out: Value,
    opts: RigidOptions,
    chunk: usize,
) -> Result<()> {
    if chunk == 0 || chunk % 64 != 0 {
        return Err(Error::Invalid(format!(
            "rigid forward: points per workgroup must be a positive multiple of 64, got {chunk}"
        )));
    }
    let n = check_inputs(plan, batch, params, points, opts.template)?;
    check_f32(plan, out, "rigid output")?;
    check_numel(plan, out, "rigid output [B, N, 3]", batch * n * 3)?;
    let [linear, per_hyp] = opts.words();
    let p = words(&[
        batch as u32,
        n as u32,
        0,
        check_u32("chunk", chunk)?,
        linear,
        per_hyp,
        0,
        0,
    ]);
    // (point chunks, hypotheses): the dispatch reports a count over the adapter's limit.
    let g = [
        check_u32("point chunks", n.div_ceil(chunk))?,
        batch as u32,
        1,
    ];
    plan.dispatch(&FORWARD, &[], &p, &[out, params, points], g)
}

/// `grads` [B, N, 3] = ∂L/∂out of [`rigid_forward`] (same `points` and `opts`) →
/// `param_grad` [B, 10] = ∂L/∂params (through Gram–Schmidt; `param_grad[9]` is ∂L/∂log s with
/// [`Scale::Log`], ∂L/∂s with [`Scale::Linear`]). With `accumulate` the result
/// is added to `param_grad` instead of overwriting it (several point sets feeding one gradient;
/// the first call of a step passes `false`, or `param_grad` must have been zeroed).
/// One workgroup per hypothesis reduces over N.
#[allow(clippy::too_many_arguments)]
pub fn rigid_backward(
    plan: &mut PlanBuilder,
    batch: usize,
    params: Value,
    points: Value,
    grads: Value,
    param_grad: Value,
    accumulate: bool,
    opts: RigidOptions,
) -> Result<()> {
    let lanes = super::hypothesis_lanes(plan);
    rigid_backward_with_lanes(
        plan, batch, params, points, grads, param_grad, accumulate, opts, lanes,
    )
}

/// [`rigid_backward`] with an explicit number of lanes per hypothesis (a power of two in
/// 1..=128).
#[allow(clippy::too_many_arguments)]
pub fn rigid_backward_with_lanes(
    plan: &mut PlanBuilder,
    batch: usize,
    params: Value,
    points: Value,
    grads: Value,
    param_grad: Value,
    accumulate: bool,
    opts: RigidOptions,
    lanes: u32,
) -> Result<()> {
    if lanes > 128 {
        return Err(Error::Invalid(format!(
            "rigid backward: at most 128 lanes per hypothesis, got {lanes}"
        )));
    }
    super::check_lanes(lanes)?;
    let n = check_inputs(plan, batch, params, points, opts.template)?;
    check_f32(plan, grads, "rigid output gradient")?;
    check_numel(
        plan,
        grads,
        "rigid output gradient [B, N, 3]",
        batch * n * 3,
    )?;
    check_f32(plan, param_grad, "rigid parameter gradient")?;
    check_numel(
        plan,
        param_grad,
        "rigid parameter gradient [B, 10]",
        batch * PARAMS,
    )?;
    let [linear, per_hyp] = opts.words();
    let p = words(&[
        batch as u32,
        n as u32,
        accumulate as u32,
        0,
        linear,
        per_hyp,
        0,
        0,
    ]);
    let g = grid(plan, batch, 1)?;
    plan.dispatch(
        &BACKWARD,
        &[("WG", lanes as f64)],
        &p,
        &[param_grad, params, points, grads],
        g,
    )
}

/// CPU twins (f64).
pub mod cpu {
    use super::Scale;
    use crate::kernels::rotations::cpu::rot6d_to_matrix;

    type V = [f64; 3];
    const EPS: f64 = 1e-12;

    fn dot(a: V, b: V) -> f64 {
        a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    }
    fn cross(a: V, b: V) -> V {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    }
    fn axpy(a: V, s: f64, b: V) -> V {
        [a[0] + s * b[0], a[1] + s * b[1], a[2] + s * b[2]]
    }
    fn scale(a: V, s: f64) -> V {
        [a[0] * s, a[1] * s, a[2] * s]
    }
    fn norm(a: V) -> f64 {
        dot(a, a).sqrt()
    }
    /// Backward of y = x / max(‖x‖, ε), y given.
    fn normalize_back(n: f64, y: V, g: V) -> V {
        if n > EPS {
            scale(axpy(g, -dot(y, g), y), 1.0 / n)
        } else {
            scale(g, 1.0 / EPS)
        }
    }

    /// The scale s that `params[9]` stands for.
    pub fn scale_of(params: &[f64; 10], mode: Scale) -> f64 {
        match mode {
            Scale::Log => params[9].exp(),
            Scale::Linear => params[9],
        }
    }

    /// One hypothesis: `points` [N, 3] (its own row with per-hypothesis templates) → [N, 3] =
    /// `s · R(params[0..6]) · p + params[6..9]`, s from [`scale_of`].
    pub fn rigid_forward(params: &[f64; 10], points: &[f64], mode: Scale) -> Vec<f64> {
        let r = rot6d_to_matrix(params[..6].try_into().expect("6 values"));
        let s = scale_of(params, mode);
        points
            .chunks_exact(3)
            .flat_map(|q| {
                (0..3).map(move |i| {
                    s * (r[3 * i] * q[0] + r[3 * i + 1] * q[1] + r[3 * i + 2] * q[2])
                        + params[6 + i]
                })
            })
            .collect()
    }

    /// ∂L/∂params from `grads` [N, 3] = ∂L/∂out of [`rigid_forward`] (entry 9: ∂L/∂log s or
    /// ∂L/∂s, after `mode`).
    pub fn rigid_backward(
        params: &[f64; 10],
        points: &[f64],
        grads: &[f64],
        mode: Scale,
    ) -> [f64; 10] {
        // A = Σ g pᵀ, Σ g.
        let mut a = [0.0f64; 9];
        let mut gt = [0.0f64; 3];
        for (q, g) in points.chunks_exact(3).zip(grads.chunks_exact(3)) {
            for i in 0..3 {
                for j in 0..3 {
                    a[3 * i + j] += g[i] * q[j];
                }
                gt[i] += g[i];
            }
        }
        let a1: V = [params[0], params[1], params[2]];
        let a2: V = [params[3], params[4], params[5]];
        let n1 = norm(a1);
        let b1 = scale(a1, 1.0 / n1.max(EPS));
        let u = axpy(a2, -dot(b1, a2), b1);
        let n2 = norm(u);
        let b2 = scale(u, 1.0 / n2.max(EPS));
        let b3 = cross(b1, b2);
        let s = scale_of(params, mode);
        let row = |k: usize| [a[3 * k], a[3 * k + 1], a[3 * k + 2]];
        let (g1, g2, g3) = (scale(row(0), s), scale(row(1), s), scale(row(2), s));
        // ∂L/∂s = Σ_ij R_ij A_ij; per unit of log s, times s.
        let g_s = dot(b1, row(0)) + dot(b2, row(1)) + dot(b3, row(2));
        let g_log = match mode {
            Scale::Log => s * g_s,
            Scale::Linear => g_s,
        };
        let gb1 = axpy(g1, 1.0, cross(b2, g3));
        let gb2 = axpy(g2, 1.0, cross(g3, b1));
        let gu = normalize_back(n2, b2, gb2);
        let ga2 = axpy(gu, -dot(b1, gu), b1);
        let gb1 = axpy(axpy(gb1, -dot(b1, a2), gu), -dot(b1, gu), a2);
        let ga1 = normalize_back(n1, b1, gb1);
        [
            ga1[0], ga1[1], ga1[2], ga2[0], ga2[1], ga2[2], gt[0], gt[1], gt[2], g_log,
        ]
    }
}
