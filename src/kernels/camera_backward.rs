//! Backward of [`camera::cam_to_translation`](super::camera::cam_to_translation): ∂L/∂(s, tx, ty)
//! from ∂L/∂t, t = (tx, ty, 2f / (res · max(s, 0.1))). The clamp passes no gradient where
//! s < 0.1 (torch's `clamp(min=0.1)`: the gradient passes where s ≥ 0.1, the boundary included).

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/camera_backward.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/camera_backward.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "camera_backward",
    source: SOURCE,
    entry: "cam_to_translation_backward",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
    ],
};

/// `cam` [N, 3] = (s, tx, ty) (the forward's input), `grad_transl` [N, 3] = ∂L/∂t, the forward's
/// `focal` and `res` → `grad_cam` [N, 3] = ∂L/∂(s, tx, ty) (overwritten).
pub fn cam_to_translation_backward(
    plan: &mut PlanBuilder,
    cam: Value,
    focal: f32,
    res: f32,
    grad_transl: Value,
    grad_cam: Value,
) -> Result<()> {
    check_f32(plan, cam, "weak-perspective camera")?;
    let n = numel(plan, cam);
    if n == 0 || n % 3 != 0 {
        return Err(Error::shape(
            format!("weak-perspective camera `{}`", plan.name(cam)),
            "[N ≥ 1, 3] = (s, tx, ty)",
            format!("{:?}", plan.shape(cam)),
        ));
    }
    let positive = |x: f32| x.is_finite() && x > 0.0;
    if !positive(focal) || !positive(res) {
        return Err(Error::Invalid(format!(
            "camera `{}`: focal {focal}, res {res} (need finite and > 0)",
            plan.name(cam)
        )));
    }
    check_f32(plan, grad_transl, "∂L/∂translation")?;
    check_numel(plan, grad_transl, "∂L/∂translation [N, 3]", n)?;
    check_f32(plan, grad_cam, "∂L/∂camera")?;
    check_numel(plan, grad_cam, "∂L/∂camera [N, 3]", n)?;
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
    plan.dispatch(&SPEC, &[], &p, &[grad_cam, cam, grad_transl], g)
}

/// CPU twins (f64).
pub mod cpu {
    /// The forward in f64: (s, tx, ty) → (tx, ty, 2f / (res · max(s, 0.1))).
    pub fn cam_to_translation_f64(cam: [f64; 3], focal: f64, res: f64) -> [f64; 3] {
        [cam[1], cam[2], 2.0 * focal / (res * cam[0].max(0.1))]
    }

    /// ∂L/∂(s, tx, ty) of one camera from ∂L/∂t.
    pub fn cam_to_translation_backward(
        cam: [f64; 3],
        focal: f64,
        res: f64,
        g: [f64; 3],
    ) -> [f64; 3] {
        let s = cam[0];
        let ds = if s >= 0.1 {
            -g[2] * 2.0 * focal / (res * s * s)
        } else {
            0.0
        };
        [ds, g[0], g[1]]
    }
}
