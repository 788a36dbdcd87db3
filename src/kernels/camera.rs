//! Cameras: weak-perspective → translation, and pinhole projection and its backward (OpenCV
//! convention: x right, y down, z forward; pixels).

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/camera.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/camera.wgsl");

const B: &[Access] = &[Access::Uniform, Access::ReadWrite, Access::Read];
const CAM: KernelSpec = KernelSpec {
    family: "camera",
    source: SOURCE,
    entry: "cam_to_translation",
    bindings: B,
};
const PROJECT: KernelSpec = KernelSpec {
    family: "camera",
    source: SOURCE,
    entry: "project",
    bindings: B,
};

/// `cam` [..., 3] = (s, tx, ty) → `out` [..., 3] = (tx, ty, 2f / (res · max(s, 0.1))), with
/// focal `f` (1000 for ARCTIC-style crops, 5000 for EPIC-Contact) and crop size `res` pixels.
pub fn cam_to_translation(
    plan: &mut PlanBuilder,
    cam: Value,
    focal: f32,
    res: f32,
    out: Value,
) -> Result<()> {
    check_f32(plan, cam, "weak-perspective camera")?;
    let n = numel(plan, cam);
    let positive = |x: f32| x.is_finite() && x > 0.0;
    if n % 3 != 0 || !positive(focal) || !positive(res) {
        return Err(Error::Invalid(format!(
            "camera `{}`: {n} values (need triples), focal {focal}, res {res} (need > 0)",
            plan.name(cam)
        )));
    }
    check_numel(plan, out, "translation", n)?;
    let p = words(&[
        check_u32("cameras", n / 3)?,
        0,
        0,
        0,
        focal.to_bits(),
        res.to_bits(),
        0,
        0,
    ]);
    let g = grid(plan, n / 3, 64)?;
    plan.dispatch(&CAM, &[], &p, &[out, cam], g)
}

const PROJECT_BACKWARD: KernelSpec = KernelSpec {
    family: "camera",
    source: SOURCE,
    entry: "project_backward",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
    ],
};

/// The backward of [`project`]: `points` [..., 3] and `grad_pixels` [..., 2] = ∂L/∂(u, v) →
/// `grad_points` [..., 3] = ∂L/∂(x, y, z) (per metre).
pub fn project_backward(
    plan: &mut PlanBuilder,
    points: Value,
    k: [f32; 4],
    grad_pixels: Value,
    grad_points: Value,
) -> Result<()> {
    let n = point_count(plan, points)?;
    check_f32(plan, grad_pixels, "∂L/∂pixels")?;
    check_numel(plan, grad_pixels, "∂L/∂pixels", n * 2)?;
    check_numel(plan, grad_points, "∂L/∂points", n * 3)?;
    let p = project_params(n, k)?;
    let g = grid(plan, n, 64)?;
    plan.dispatch(
        &PROJECT_BACKWARD,
        &[],
        &p,
        &[grad_points, points, grad_pixels],
        g,
    )
}

fn point_count(plan: &PlanBuilder, points: Value) -> Result<usize> {
    check_f32(plan, points, "points")?;
    let n = numel(plan, points);
    if n % 3 != 0 {
        return Err(Error::shape(
            format!("points `{}`", plan.name(points)),
            "[..., 3]",
            format!("{:?}", plan.shape(points)),
        ));
    }
    Ok(n / 3)
}

fn project_params(n: usize, k: [f32; 4]) -> Result<Vec<u8>> {
    Ok(words(&[
        check_u32("points", n)?,
        0,
        0,
        0,
        k[0].to_bits(),
        k[1].to_bits(),
        k[2].to_bits(),
        k[3].to_bits(),
    ]))
}

/// `points` [..., 3] (camera frame, metres) → `out` [..., 2] pixels.
pub fn project(plan: &mut PlanBuilder, points: Value, k: [f32; 4], out: Value) -> Result<()> {
    let n = point_count(plan, points)?;
    check_numel(plan, out, "projections", n * 2)?;
    let p = project_params(n, k)?;
    let g = grid(plan, n, 64)?;
    plan.dispatch(&PROJECT, &[], &p, &[out, points], g)
}

/// CPU twins.
pub mod cpu {
    /// (s, tx, ty) → translation.
    pub fn cam_to_translation(cam: [f32; 3], focal: f32, res: f32) -> [f32; 3] {
        [
            cam[1],
            cam[2],
            (2.0 * focal as f64 / (res as f64 * (cam[0] as f64).max(0.1))) as f32,
        ]
    }
    /// ∂L/∂p of one point from ∂L/∂(u, v).
    pub fn project_backward(p: [f64; 3], k: [f32; 4], g: [f64; 2]) -> [f64; 3] {
        let (fx, fy) = (k[0] as f64, k[1] as f64);
        [
            g[0] * fx / p[2],
            g[1] * fy / p[2],
            -(g[0] * fx * p[0] + g[1] * fy * p[1]) / (p[2] * p[2]),
        ]
    }
    /// Pinhole projection of one point, `k` = (fx, fy, cx, cy).
    pub fn project(p: [f32; 3], k: [f32; 4]) -> [f32; 2] {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        [
            (k[0] as f64 * x / z + k[2] as f64) as f32,
            (k[1] as f64 * y / z + k[3] as f64) as f32,
        ]
    }
}
