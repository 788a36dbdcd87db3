//! Soft silhouette forward on the GPU (PyTorch3D semantics; settings and units in
//! `render::soft`). The backward kernel is still to come; its CPU twin exists.

use super::{check_f32, check_numel, check_u32, grid, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/soft.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/soft.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "soft_silhouette",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
    ],
};

/// The camera and rasteriser constants the kernel reads.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoftParams {
    pub width: usize,
    pub height: usize,
    pub faces_per_pixel: usize,
    /// fx, fy, cx, cy in pixels.
    pub k: [f32; 4],
    /// NDC units per pixel, 2 / min(H, W).
    pub scale: f32,
    /// σ and blur radius in squared NDC units.
    pub sigma: f32,
    pub blur: f32,
}

/// `vertices` [V, 3] (camera frame) and `faces` (u32 words, see `kernels::sdf::face_words`)
/// → `alpha` [H, W].
pub fn soft_silhouette(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    vertices: Value,
    faces: Value,
    alpha: Value,
) -> Result<()> {
    check_f32(plan, vertices, "vertices")?;
    let nf = numel(plan, faces);
    if nf % 3 != 0 || nf == 0 || s.faces_per_pixel == 0 || s.faces_per_pixel > 128 {
        return Err(Error::Invalid(format!(
            "soft silhouette: {nf} face words (need triples) and faces_per_pixel {} (1..=128)",
            s.faces_per_pixel
        )));
    }
    check_numel(plan, alpha, "silhouette", s.width * s.height)?;
    let b = |x: f32| x.to_bits();
    let p = words(&[
        check_u32("width", s.width)?,
        check_u32("height", s.height)?,
        check_u32("faces", nf / 3)?,
        s.faces_per_pixel as u32,
        b(s.k[0]),
        b(s.k[1]),
        b(s.k[2]),
        b(s.k[3]),
        b(s.scale),
        b(s.sigma),
        b(s.blur),
        0,
    ]);
    let g = grid(plan, s.width * s.height, 64)?;
    plan.dispatch(&SPEC, &[], &p, &[alpha, vertices, faces], g)
}
