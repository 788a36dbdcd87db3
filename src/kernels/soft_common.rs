//! What the soft rasteriser families share: `shaders/soft_common.wgsl` (the prelude put in
//! front of `soft_bin.wgsl`, `soft.wgsl` and `soft_grad.wgsl`: parameter block, face records,
//! the candidate test) and, on the Rust side, the constants it reads and their packing. The
//! families depend on this module, never on each other's internals.

use super::{check_f32, check_u32, numel, words};
use crate::error::{Error, Result};
use crate::gpu::{PlanBuilder, Value};

/// `shaders/soft_common.wgsl`, the prelude of the soft families (no entry points).
pub const COMMON_SOURCE: &str = include_str!("../../shaders/soft_common.wgsl");

/// The camera and rasteriser constants the kernels read.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoftParams {
    /// Image width W in pixels.
    pub width: usize,
    /// Image height H in pixels.
    pub height: usize,
    /// Nearest candidate faces blended per pixel (PyTorch3D's `faces_per_pixel`), at most
    /// [`super::soft::MAX_FACES_PER_PIXEL`].
    pub faces_per_pixel: usize,
    /// fx, fy, cx, cy in pixels.
    pub k: [f32; 4],
    /// NDC units per pixel, 2 / min(H, W).
    pub scale: f32,
    /// σ of the sigmoid over the signed squared distance to a face, in squared NDC units.
    pub sigma: f32,
    /// Blur radius in squared NDC units: faces this close to a pixel are candidates.
    pub blur: f32,
    /// Entries per mesh in the screen-tile face lists; `None` for
    /// [`super::soft_bin::default_capacity`]. Tiles whose list does not fit are searched over
    /// all faces (slower, same result).
    pub bin_capacity: Option<usize>,
}

/// The parameter block of every soft entry point (`Params` in soft_common.wgsl).
pub(crate) fn params(
    s: &SoftParams,
    batch: usize,
    faces: usize,
    verts: usize,
    tiles: [usize; 2],
    capacity: usize,
) -> Result<Vec<u8>> {
    let b = |x: f32| x.to_bits();
    Ok(words(&[
        check_u32("width", s.width)?,
        check_u32("height", s.height)?,
        check_u32("faces", faces)?,
        check_u32("faces per pixel", s.faces_per_pixel)?,
        b(s.k[0]),
        b(s.k[1]),
        b(s.k[2]),
        b(s.k[3]),
        b(s.scale),
        b(s.sigma),
        b(s.blur),
        check_u32("vertices", verts)?,
        check_u32("tile columns", tiles[0])?,
        check_u32("tile rows", tiles[1])?,
        check_u32("list capacity", capacity)?,
        check_u32("batch", batch)?,
    ]))
}

/// Vertices per mesh of `vertices` [B, V, 3], checked.
pub(crate) fn verts_per_mesh(plan: &PlanBuilder, vertices: Value, batch: usize) -> Result<usize> {
    check_f32(plan, vertices, "vertices")?;
    let n = numel(plan, vertices);
    if batch == 0 || n % (3 * batch) != 0 || n == 0 {
        return Err(Error::shape(
            format!("vertices `{}`", plan.name(vertices)),
            format!("[{batch}, V, 3]"),
            format!("{:?}", plan.shape(vertices)),
        ));
    }
    Ok(n / (3 * batch))
}

/// Invocations per workgroup of the tile passes: 8 (one SIMD vector, one tile) on CPU
/// adapters, where every face load is paid per lane of a vector; 64 (8 tiles) on GPUs.
pub(crate) fn lanes(plan: &PlanBuilder) -> usize {
    if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        8
    } else {
        64
    }
}
