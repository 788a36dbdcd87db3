//! Soft silhouette on the GPU (PyTorch3D semantics; settings and units in `render::soft`):
//! the forward, and the backward of L = Σ g·α in three atomic-free passes (record each pixel's
//! kept faces with ∂L/∂d, gather per face, sum per vertex).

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

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const RECORD: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "soft_record",
    bindings: &[U, X, R, R, R, W],
};
const FACE_GRAD: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "soft_face_grad",
    bindings: &[U, W, R, R, X, X, R],
};
const VERTEX_GRAD: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "soft_vertex_grad",
    bindings: &[U, W, R, X, X, X, R, R, R],
};

/// For each vertex, the (face · 3 + corner) slots where it appears, as CSR (`start` has V + 1
/// entries) — both as u32 words in f32 tensors for [`soft_backward`].
pub fn vertex_corners(faces: &[[u32; 3]], num_verts: usize) -> (Vec<f32>, Vec<f32>) {
    let mut lists = vec![Vec::new(); num_verts];
    for (f, tri) in faces.iter().enumerate() {
        for (c, &v) in tri.iter().enumerate() {
            if (v as usize) < num_verts {
                lists[v as usize].push((f * 3 + c) as u32);
            }
        }
    }
    let mut start = vec![0u32];
    let mut list = Vec::new();
    for l in &lists {
        list.extend_from_slice(l);
        start.push(list.len() as u32);
    }
    if list.is_empty() {
        list.push(0);
    }
    (
        start.into_iter().map(f32::from_bits).collect(),
        list.into_iter().map(f32::from_bits).collect(),
    )
}

/// ∂L/∂vertices [V, 3] for L = Σ `g_alpha`[pixel] · α[pixel] (`g_alpha` [H, W]), with the CSR
/// from [`vertex_corners`]. Records intermediates of H·W·k·2 and F·6 floats.
#[allow(clippy::too_many_arguments)]
pub fn soft_backward(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    vertices: Value,
    faces: Value,
    csr_start: Value,
    corners: Value,
    g_alpha: Value,
    grad: Value,
) -> Result<()> {
    check_f32(plan, vertices, "vertices")?;
    let nv = numel(plan, vertices) / 3;
    let nf = numel(plan, faces) / 3;
    if nf == 0 || s.faces_per_pixel == 0 || s.faces_per_pixel > 128 {
        return Err(Error::Invalid(format!(
            "soft silhouette backward: {nf} faces, faces_per_pixel {}",
            s.faces_per_pixel
        )));
    }
    check_numel(plan, g_alpha, "∂L/∂α", s.width * s.height)?;
    check_numel(plan, csr_start, "vertex CSR starts", nv + 1)?;
    check_numel(plan, grad, "∂L/∂vertices", nv * 3)?;
    let params = |count: usize| params(s, count, s.faces_per_pixel);
    let rec = plan.temp("soft.record", &[s.width * s.height * s.faces_per_pixel * 2])?;
    let g = grid(plan, s.width * s.height, 64)?;
    plan.dispatch(
        &RECORD,
        &[],
        &params(nf)?,
        &[vertices, faces, g_alpha, rec],
        g,
    )?;
    let face_grad = plan.temp("soft.face_grad", &[nf * 6])?;
    let g = grid(plan, nf, 64)?;
    plan.dispatch(
        &FACE_GRAD,
        &[],
        &params(nf)?,
        &[face_grad, vertices, faces, rec],
        g,
    )?;
    let g = grid(plan, nv, 64)?;
    plan.dispatch(
        &VERTEX_GRAD,
        &[],
        &params(nv)?,
        &[grad, vertices, face_grad, csr_start, corners],
        g,
    )
}

const HARD: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "hard_mask",
    bindings: &[U, W, R, R],
};

/// Hard rasterisation: `out` [H, W, 3] = (coverage 0/1, nearest face id as u32 bits —
/// `u32::MAX` where empty —, depth in metres). Only `width`, `height`, `k` (intrinsics) and
/// `scale` of `s` are used.
pub fn hard_mask(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    vertices: Value,
    faces: Value,
    out: Value,
) -> Result<()> {
    check_f32(plan, vertices, "vertices")?;
    let nf = numel(plan, faces);
    if nf % 3 != 0 || nf == 0 {
        return Err(Error::Invalid(format!(
            "hard mask: {nf} face words (need triples)"
        )));
    }
    check_numel(plan, out, "hard mask", s.width * s.height * 3)?;
    let p = params(s, nf / 3, 1)?;
    let g = grid(plan, s.width * s.height, 64)?;
    plan.dispatch(&HARD, &[], &p, &[out, vertices, faces], g)
}

/// The parameter block every soft entry point reads; `count` is the face count (the vertex
/// count for `soft_vertex_grad`).
fn params(s: &SoftParams, count: usize, k: usize) -> Result<Vec<u8>> {
    let b = |x: f32| x.to_bits();
    Ok(words(&[
        check_u32("width", s.width)?,
        check_u32("height", s.height)?,
        check_u32("count", count)?,
        check_u32("faces per pixel", k)?,
        b(s.k[0]),
        b(s.k[1]),
        b(s.k[2]),
        b(s.k[3]),
        b(s.scale),
        b(s.sigma),
        b(s.blur),
        0,
    ]))
}

/// Workgroups of 8 × 8 pixel tiles.
fn tiles(s: &SoftParams) -> Result<[u32; 3]> {
    Ok([
        check_u32("tile columns", s.width.div_ceil(8))?,
        check_u32("tile rows", s.height.div_ceil(8))?,
        1,
    ])
}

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
    let p = params(s, nf / 3, s.faces_per_pixel)?;
    plan.dispatch(&SPEC, &[], &p, &[alpha, vertices, faces], tiles(s)?)
}
