//! Batched posing of object templates: articulation about a hinge, then a rotation and a
//! translation per hypothesis.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/object_pose.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/object_pose.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U};
const SPEC: KernelSpec = KernelSpec {
    family: "object_pose",
    source: SOURCE,
    entry: "pose",
    bindings: &[U, W, R, R, R, R, R],
};

/// The hinge: a point on it and its unit axis (metres, canonical frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hinge {
    /// A point on the hinge axis.
    pub pivot: [f32; 3],
    /// The hinge's unit direction (the articulation angle turns about it).
    pub axis: [f32; 3],
}

/// `points` [N, 3], `top` \[N\] (non-zero: articulated part), `rot` [B, 9] row-major, `transl`
/// [B, 3], `angle` \[B\] radians → `out` [B, N, 3].
#[allow(clippy::too_many_arguments)]
pub fn pose(
    plan: &mut PlanBuilder,
    hinge: &Hinge,
    batch: usize,
    points: Value,
    top: Value,
    rot: Value,
    transl: Value,
    angle: Value,
    out: Value,
) -> Result<()> {
    let n: usize = plan.shape(points).iter().product::<usize>() / 3;
    let len = hinge.axis.iter().map(|a| a * a).sum::<f32>().sqrt();
    if (len - 1.0).abs() > 1e-4 {
        return Err(Error::Invalid(format!(
            "hinge axis {:?} is not a unit vector",
            hinge.axis
        )));
    }
    for (v, role, count) in [
        (points, "template points", n * 3),
        (top, "part flags", n),
        (rot, "rotations", batch * 9),
        (transl, "translations", batch * 3),
        (angle, "articulation angles", batch),
        (out, "posed points", batch * n * 3),
    ] {
        check_f32(plan, v, role)?;
        check_numel(plan, v, role, count)?;
    }
    let [px, py, pz] = hinge.pivot;
    let [ax, ay, az] = hinge.axis;
    let p = words(&[
        check_u32("batch", batch)?,
        check_u32("points", n)?,
        0,
        0,
        px.to_bits(),
        py.to_bits(),
        pz.to_bits(),
        0,
        ax.to_bits(),
        ay.to_bits(),
        az.to_bits(),
        0,
    ]);
    let g = grid(plan, batch * n, 64)?;
    plan.dispatch(&SPEC, &[], &p, &[out, points, top, rot, transl, angle], g)
}

/// CPU twin (f64).
pub mod cpu {
    use super::Hinge;

    /// Poses `points` [N × 3] for one hypothesis.
    pub fn pose(
        hinge: &Hinge,
        points: &[f32],
        top: &[f32],
        rot: &[f32; 9],
        transl: [f32; 3],
        angle: f32,
    ) -> Vec<f32> {
        let f = |a: [f32; 3]| a.map(|x| x as f64);
        let (pv, ax) = (f(hinge.pivot), f(hinge.axis));
        let (c, s) = ((angle as f64).cos(), (angle as f64).sin());
        let mut out = Vec::with_capacity(points.len());
        for (k, q) in points.chunks_exact(3).enumerate() {
            let mut v = [q[0] as f64, q[1] as f64, q[2] as f64];
            if top[k] != 0.0 {
                let d = [v[0] - pv[0], v[1] - pv[1], v[2] - pv[2]];
                let cr = [
                    ax[1] * d[2] - ax[2] * d[1],
                    ax[2] * d[0] - ax[0] * d[2],
                    ax[0] * d[1] - ax[1] * d[0],
                ];
                let ad = ax[0] * d[0] + ax[1] * d[1] + ax[2] * d[2];
                v = std::array::from_fn(|i| pv[i] + d[i] * c + cr[i] * s + ax[i] * ad * (1.0 - c));
            }
            for i in 0..3 {
                out.push(
                    ((0..3).map(|j| rot[i * 3 + j] as f64 * v[j]).sum::<f64>() + transl[i] as f64)
                        as f32,
                );
            }
        }
        out
    }
}
