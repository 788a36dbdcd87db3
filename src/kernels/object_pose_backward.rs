//! Backward of [`object_pose::pose`](super::object_pose::pose): ∂L/∂R, ∂L/∂t and ∂L/∂θ per
//! hypothesis from ∂L/∂(posed points), through the hinge articulation (the top part turns by θ
//! about the hinge axis through its pivot, then the rigid pose). Chain ∂L/∂R into
//! [`rotations_backward`](super::rotations_backward) for ∂L/∂d6.
//!
//! The reduction over the N points of a hypothesis is deterministic: partial sums over chunks
//! of `chunk` points (a fixed tree over 64 lanes), then the chunks summed in order — no atomics,
//! any N (the number of chunks is bounded by lavapipe's 65,535-iteration loop limit).

use super::object_pose::Hinge;
use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/object_pose_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/object_pose_backward.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const PARTIAL: KernelSpec = KernelSpec {
    family: "object_pose_backward",
    source: SOURCE,
    entry: "object_pose_backward_partial",
    bindings: &[U, W, X, X, X, R, R, R, R, R],
};
const FINISH: KernelSpec = KernelSpec {
    family: "object_pose_backward",
    source: SOURCE,
    entry: "object_pose_backward_finish",
    bindings: &[U, X, W, W, W, X, X, X, X, X, R],
};

/// The most chunks per hypothesis (the finishing loop stays inside lavapipe's limit).
pub const MAX_CHUNKS: usize = 65_535;

/// The gradients of one [`pose_backward`] call (plan values).
#[derive(Clone, Copy, Debug)]
pub struct PoseGrads {
    /// [B, 9] = ∂L/∂R, row-major.
    pub rot: Value,
    /// [B, 3] = ∂L/∂t.
    pub transl: Value,
    /// \[B\] = ∂L/∂θ (per radian).
    pub angle: Value,
}

/// `grads` [B, N, 3] = ∂L/∂out of [`object_pose::pose`](super::object_pose::pose) with the same
/// `hinge`, `points` [N, 3], `top` \[N\], `rot` [B, 9] and `angle` \[B\] → `out`. With
/// `accumulate` the gradients are added into `out` instead of overwriting it (vertices and
/// keypoints posed with the same parameters feed one gradient).
#[allow(clippy::too_many_arguments)]
pub fn pose_backward(
    plan: &mut PlanBuilder,
    hinge: &Hinge,
    batch: usize,
    points: Value,
    top: Value,
    rot: Value,
    angle: Value,
    grads: Value,
    out: PoseGrads,
    accumulate: bool,
) -> Result<()> {
    let chunk = if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        4096
    } else {
        1024
    };
    pose_backward_with_chunk(
        plan, hinge, batch, points, top, rot, angle, grads, out, accumulate, chunk,
    )
}

/// [`pose_backward`] with an explicit number of points per partial sum (`chunk`, a positive
/// multiple of 64).
#[allow(clippy::too_many_arguments)]
pub fn pose_backward_with_chunk(
    plan: &mut PlanBuilder,
    hinge: &Hinge,
    batch: usize,
    points: Value,
    top: Value,
    rot: Value,
    angle: Value,
    grads: Value,
    out: PoseGrads,
    accumulate: bool,
    chunk: usize,
) -> Result<()> {
    if chunk == 0 || chunk % 64 != 0 {
        return Err(Error::Invalid(format!(
            "object pose backward: points per chunk must be a positive multiple of 64, got {chunk}"
        )));
    }
    if batch == 0 {
        return Err(Error::Invalid(
            "object pose backward: batch must be at least 1 hypothesis".into(),
        ));
    }
    let len = hinge.axis.iter().map(|a| a * a).sum::<f32>().sqrt();
    if (len - 1.0).abs() > 1e-4 || hinge.pivot.iter().any(|x| !x.is_finite()) {
        return Err(Error::Invalid(format!(
            "hinge axis {:?} is not a unit vector, or pivot {:?} is not finite",
            hinge.axis, hinge.pivot
        )));
    }
    check_f32(plan, points, "template points")?;
    let numel: usize = plan.shape(points).iter().product();
    if numel == 0 || numel % 3 != 0 {
        return Err(Error::shape(
            format!("template points `{}`", plan.name(points)),
            "[N ≥ 1, 3]",
            format!("{:?}", plan.shape(points)),
        ));
    }
    let n = numel / 3;
    for (v, role, count) in [
        (top, "part flags [N]", n),
        (rot, "rotations [B, 9]", batch * 9),
        (angle, "articulation angles [B]", batch),
        (grads, "∂L/∂posed points [B, N, 3]", batch * n * 3),
        (out.rot, "∂L/∂rotations [B, 9]", batch * 9),
        (out.transl, "∂L/∂translations [B, 3]", batch * 3),
        (out.angle, "∂L/∂articulation angles [B]", batch),
    ] {
        check_f32(plan, v, role)?;
        check_numel(plan, v, role, count)?;
    }
    check_u32("object pose gradient B·N·3", batch * n * 3)?;
    let chunks = n.div_ceil(chunk);
    if chunks > MAX_CHUNKS {
        return Err(Error::Invalid(format!(
            "object pose backward: {n} points in chunks of {chunk} make {chunks} chunks, more \
             than {MAX_CHUNKS}"
        )));
    }
    let partial = plan.temp("object_pose_backward.partial", &[batch, chunks, 16])?;
    let [px, py, pz] = hinge.pivot;
    let [ax, ay, az] = hinge.axis;
    let p = words(&[
        check_u32("batch", batch)?,
        check_u32("points", n)?,
        check_u32("chunk", chunk)?,
        chunks as u32,
        px.to_bits(),
        py.to_bits(),
        pz.to_bits(),
        0,
        ax.to_bits(),
        ay.to_bits(),
        az.to_bits(),
        0,
        accumulate as u32,
        0,
        0,
        0,
    ]);
    // (chunks, hypotheses): the dispatch reports a count over the adapter's limit.
    let g = [chunks as u32, check_u32("batch", batch)?, 1];
    plan.dispatch(
        &PARTIAL,
        &[],
        &p,
        &[partial, points, top, rot, angle, grads],
        g,
    )?;
    let g = grid(plan, batch, 64)?;
    plan.dispatch(
        &FINISH,
        &[],
        &p,
        &[out.rot, out.transl, out.angle, partial],
        g,
    )
}

/// CPU twins (f64).
pub mod cpu {
    use super::Hinge;

    /// The forward in f64: `points` [N × 3] of one hypothesis → [N × 3] (as
    /// [`object_pose::cpu::pose`](crate::kernels::object_pose::cpu::pose)).
    pub fn pose_f64(
        hinge: &Hinge,
        points: &[f64],
        top: &[f32],
        rot: &[f64; 9],
        transl: [f64; 3],
        angle: f64,
    ) -> Vec<f64> {
        let mut out = Vec::with_capacity(points.len());
        for (k, q) in points.chunks_exact(3).enumerate() {
            let v = articulate(hinge, [q[0], q[1], q[2]], top[k] != 0.0, angle).0;
            for i in 0..3 {
                out.push((0..3).map(|j| rot[i * 3 + j] * v[j]).sum::<f64>() + transl[i]);
            }
        }
        out
    }

    /// v' and ∂v'/∂θ of one point.
    fn articulate(hinge: &Hinge, v: [f64; 3], is_top: bool, angle: f64) -> ([f64; 3], [f64; 3]) {
        if !is_top {
            return (v, [0.0; 3]);
        }
        let pv = hinge.pivot.map(|x| x as f64);
        let ax = hinge.axis.map(|x| x as f64);
        let (c, s) = (angle.cos(), angle.sin());
        let d = [v[0] - pv[0], v[1] - pv[1], v[2] - pv[2]];
        let cr = [
            ax[1] * d[2] - ax[2] * d[1],
            ax[2] * d[0] - ax[0] * d[2],
            ax[0] * d[1] - ax[1] * d[0],
        ];
        let ad = ax[0] * d[0] + ax[1] * d[1] + ax[2] * d[2];
        (
            std::array::from_fn(|i| pv[i] + d[i] * c + cr[i] * s + ax[i] * ad * (1.0 - c)),
            std::array::from_fn(|i| -d[i] * s + cr[i] * c + ax[i] * ad * s),
        )
    }

    /// (∂L/∂R row-major, ∂L/∂t, ∂L/∂θ) of one hypothesis from `grads` [N × 3] = ∂L/∂out.
    pub fn pose_backward(
        hinge: &Hinge,
        points: &[f64],
        top: &[f32],
        rot: &[f64; 9],
        angle: f64,
        grads: &[f64],
    ) -> ([f64; 9], [f64; 3], f64) {
        let (mut gr, mut gt, mut ga) = ([0.0; 9], [0.0; 3], 0.0);
        for (k, (q, g)) in points
            .chunks_exact(3)
            .zip(grads.chunks_exact(3))
            .enumerate()
        {
            let (v, w) = articulate(hinge, [q[0], q[1], q[2]], top[k] != 0.0, angle);
            for i in 0..3 {
                for j in 0..3 {
                    gr[3 * i + j] += g[i] * v[j];
                    ga += g[i] * rot[3 * i + j] * w[j];
                }
                gt[i] += g[i];
            }
        }
        (gr, gt, ga)
    }
}
