//! Backward of the soft silhouette (`shaders/soft_grad.wgsl`): ∂L/∂vertices for
//! L = Σ g·α, from the forward's per-pixel state (no per-pixel record of the kept faces, no
//! float atomics) in two passes — per face over the pixels of its candidate box, then per
//! vertex over its corners.

use super::soft::{soft_silhouette_batch, SoftForward};
use super::soft_bin::tiles;
use super::soft_common::{params, verts_per_mesh, SoftParams};
use super::{check_numel, check_u32, numel};
use crate::error::Result;
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/soft_grad.wgsl` behind the prelude `soft_common.wgsl`.
pub const SOURCE: &str = concat!(
    include_str!("../../shaders/soft_common.wgsl"),
    include_str!("../../shaders/soft_grad.wgsl")
);

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const PREP: KernelSpec = KernelSpec {
    family: "soft_grad",
    source: SOURCE,
    entry: "soft_grad_prep",
    bindings: &[U, X, X, W, R],
};
const FACE_GRAD: KernelSpec = KernelSpec {
    family: "soft_grad",
    source: SOURCE,
    entry: "soft_face_grad",
    bindings: &[U, W, R, X, X, X, X, X, X, R],
};
const VERTEX_GRAD: KernelSpec = KernelSpec {
    family: "soft_grad",
    source: SOURCE,
    entry: "soft_vertex_grad",
    bindings: &[U, W, X, X, X, R, R, R, R],
};

/// ∂L/∂vertices [V, 3] for L = Σ `g_alpha`\[pixel\] · α\[pixel\] (`g_alpha` [H, W]), with the CSR
/// from [`super::soft::vertex_corners`]. Runs the forward itself (its α is dropped); to reuse a
/// forward, use [`soft_backward_batch`].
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
    let alpha = plan.temp("soft.alpha", &[s.height, s.width])?;
    let fwd = soft_silhouette_batch(plan, s, 1, vertices, faces, alpha)?;
    soft_backward_batch(plan, &fwd, csr_start, corners, g_alpha, grad)
}

/// ∂L/∂vertices [B, V, 3] for L = Σ `g_alpha` · α (`g_alpha` [B, H, W]) of the forward `fwd`
/// (its vertices, faces and settings), with the CSR from [`super::soft::vertex_corners`]
/// (shared by the batch). Writes g·Π(1 − p)/σ into the last word of the forward's state;
/// intermediate: face gradients [B, F, 6].
pub fn soft_backward_batch(
    plan: &mut PlanBuilder,
    fwd: &SoftForward,
    csr_start: Value,
    corners: Value,
    g_alpha: Value,
    grad: Value,
) -> Result<()> {
    let s = &fwd.params;
    let batch = fwd.batch;
    let nv = verts_per_mesh(plan, fwd.vertices, batch)?;
    let nf = numel(plan, fwd.faces) / 3;
    check_numel(plan, g_alpha, "∂L/∂α", batch * s.width * s.height)?;
    check_numel(plan, csr_start, "vertex CSR starts", nv + 1)?;
    check_numel(plan, grad, "∂L/∂vertices", batch * nv * 3)?;
    let p = params(s, batch, nf, nv, tiles(s), 0)?;
    let b = check_u32("batch", batch)?;
    let pixels = super::grid(plan, batch * s.width * s.height, 64)?;
    plan.dispatch(&PREP, &[], &p, &[fwd.state, g_alpha], pixels)?;
    let face_grad = plan.temp("soft.face_grad", &[batch, nf, 6])?;
    plan.dispatch(
        &FACE_GRAD,
        &[],
        &p,
        &[face_grad, fwd.records, fwd.state],
        [check_u32("face workgroups", nf.div_ceil(64))?, 1, b],
    )?;
    plan.dispatch(
        &VERTEX_GRAD,
        &[],
        &p,
        &[grad, fwd.vertices, face_grad, csr_start, corners],
        [check_u32("vertex workgroups", nv.div_ceil(64))?, 1, b],
    )
}
