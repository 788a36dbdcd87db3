//! Soft silhouette on the GPU (PyTorch3D semantics; settings and units in `render::soft`): the
//! forward over screen-tile face lists ([`super::soft_bin`]), for B meshes that share one face
//! list in one dispatch per pass, and the hard mask over the same binning. The backward is in
//! [`super::soft_grad`]; the parameter block they share is in [`super::soft_common`].
//!
//! Shaders: `soft_common.wgsl` is a prelude (parameter block, face records, the candidate
//! test) put in front of `soft_bin.wgsl`, `soft.wgsl` and `soft_grad.wgsl`, so the three
//! families share one candidate test.

use super::soft_common::lanes;
pub use super::soft_common::SoftParams;

use super::soft_bin::{bin_faces, Bins};
use super::{check_f32, check_numel, check_u32};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/soft.wgsl` behind the prelude.
pub const SOURCE: &str = concat!(
    include_str!("../../shaders/soft_common.wgsl"),
    include_str!("../../shaders/soft.wgsl")
);

use Access::{Read as R, ReadWrite as W, Uniform as U};
/// Bindings: 1 α (or the hard mask), 2 records, 3 counts, 4 offsets, 5 lists, 6 state, 7 spill,
/// 8 and 9 soft_select's scratch.
const FORWARD: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "soft_silhouette",
    bindings: &[U, W, R, W, R, R, W, W],
};
const SELECT: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "soft_select",
    bindings: &[U, W, R, W, R, R, W, W, W, W],
};
/// Invocations of soft_select, and the u32 words of scratch each has (`BUF` in soft.wgsl):
/// candidates of four rows, 256 × 4 words each, and two key buffers of 256 × 2.
const SELECT_INVOCATIONS: usize = 512;
const SELECT_ENTRIES: usize = 4 * 256 * 4;
const SELECT_KEYS: usize = 2 * 256 * 2;
const HARD: KernelSpec = KernelSpec {
    family: "soft",
    source: SOURCE,
    entry: "hard_mask",
    bindings: &[U, W, R, W, R, R],
};

/// The largest `faces_per_pixel` the kernels take (soft_select's buffer holds twice as many).
pub const MAX_FACES_PER_PIXEL: usize = 128;

/// What the backward of a forward needs: the forward's inputs, its projected faces and its
/// per-pixel state.
#[derive(Clone, Copy, Debug)]
pub struct SoftForward {
    /// The forward's camera and rasteriser constants.
    pub params: SoftParams,
    /// Meshes B.
    pub batch: usize,
    /// The forward's `vertices` [B, V, 3] (camera frame, metres).
    pub vertices: Value,
    /// The forward's `faces` (u32 words, see `kernels::sdf::face_words`).
    pub faces: Value,
    /// [B, F, 12]: the face records of the forward's binning (`soft_bin::Bins::records`).
    pub records: Value,
    /// [B, H, W, 4]: Π (1 − p) over the kept candidates, then the depth key and face index of
    /// the k-th nearest candidate as u32 bits (`u32::MAX` twice where every candidate is kept),
    /// and a word the backward fills with g·Π(1 − p)/σ.
    pub state: Value,
}

/// `vertices` [V, 3] (camera frame, metres) and `faces` (u32 words, see
/// `kernels::sdf::face_words`) → `alpha` [H, W]. Batch 1 of [`soft_silhouette_batch`].
pub fn soft_silhouette(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    vertices: Value,
    faces: Value,
    alpha: Value,
) -> Result<()> {
    soft_silhouette_batch(plan, s, 1, vertices, faces, alpha).map(|_| ())
}

/// B meshes sharing one face list: `vertices` [B, V, 3] → `alpha` [B, H, W], in one dispatch
/// per pass (bin, scan, fill, rasterise, pixels with more than k candidates). Returns the
/// handle that [`soft_backward_batch`](super::soft_grad::soft_backward_batch) takes.
pub fn soft_silhouette_batch(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    batch: usize,
    vertices: Value,
    faces: Value,
    alpha: Value,
) -> Result<SoftForward> {
    if s.faces_per_pixel == 0 || s.faces_per_pixel > MAX_FACES_PER_PIXEL {
        return Err(Error::Invalid(format!(
            "soft silhouette: faces_per_pixel {} (1..={MAX_FACES_PER_PIXEL})",
            s.faces_per_pixel
        )));
    }
    let pixels = batch * s.width * s.height;
    check_numel(plan, alpha, "silhouette", pixels)?;
    check_f32(plan, alpha, "silhouette")?;
    let bins = bin_faces(plan, s, batch, vertices, faces)?;
    let state = plan.temp("soft.state", &[batch, s.height, s.width, 4])?;
    // One entry per four-row column piece at most.
    let spill = plan.temp("soft.spill", &[batch * s.width * s.height.div_ceil(4)])?;
    let lanes = lanes(plan);
    let values = [
        alpha,
        bins.records,
        bins.counts,
        bins.offsets,
        bins.lists,
        state,
        spill,
    ];
    plan.dispatch(
        &FORWARD,
        &[("LANES", lanes as f64)],
        &bins.params,
        &values,
        tile_grid(plan, &bins, lanes)?,
    )?;
    // Persistent invocations: enough to spread the spill list, few enough for their scratch.
    let entries = plan.temp("soft.select_entries", &[SELECT_INVOCATIONS, SELECT_ENTRIES])?;
    let keys = plan.temp("soft.select_keys", &[SELECT_INVOCATIONS, SELECT_KEYS])?;
    let mut values = values.to_vec();
    values.extend([entries, keys]);
    plan.dispatch(
        &SELECT,
        &[("LANES", lanes as f64)],
        &bins.params,
        &values,
        [
            check_u32("spill workgroups", SELECT_INVOCATIONS / lanes)?,
            1,
            1,
        ],
    )?;
    Ok(SoftForward {
        params: *s,
        batch,
        vertices,
        faces,
        records: bins.records,
        state,
    })
}

/// Hard rasterisation: `out` [H, W, 3] = (coverage 0/1, nearest face id as u32 bits —
/// `u32::MAX` where empty —, depth in metres), over screen tiles binned without blur. Only
/// `width`, `height`, `k` (intrinsics), `scale` and `bin_capacity` of `s` are used.
pub fn hard_mask(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    vertices: Value,
    faces: Value,
    out: Value,
) -> Result<()> {
    let s = SoftParams {
        blur: 0.0,
        faces_per_pixel: 1,
        ..*s
    };
    check_numel(plan, out, "hard mask", s.width * s.height * 3)?;
    let bins = bin_faces(plan, &s, 1, vertices, faces)?;
    let lanes = lanes(plan);
    plan.dispatch(
        &HARD,
        &[("LANES", lanes as f64)],
        &bins.params,
        &[out, bins.records, bins.counts, bins.offsets, bins.lists],
        tile_grid(plan, &bins, lanes)?,
    )
}

/// For each vertex, the (face · 3 + corner) slots where it appears, as CSR (`start` has V + 1
/// entries) — both as u32 words in f32 tensors for
/// [`soft_backward`](super::soft_grad::soft_backward).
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

/// Workgroups of the tile passes: (tiles / (lanes / 8), 1, B).
fn tile_grid(plan: &PlanBuilder, bins: &Bins, lanes: usize) -> Result<[u32; 3]> {
    let tiles = bins.tiles[0] * bins.tiles[1];
    let g = [
        check_u32("tile workgroups", tiles.div_ceil(lanes / 8))?,
        1,
        check_u32("batch", bins.batch)?,
    ];
    let max = plan.gpu().limits().max_compute_workgroups_per_dimension;
    if g[0] > max || g[2] > max {
        return Err(Error::Invalid(format!(
            "soft rasteriser: {tiles} tiles of 8 × 8 pixels × batch {} exceeds the adapter's \
             {max} workgroups per dimension",
            bins.batch
        )));
    }
    Ok(g)
}
