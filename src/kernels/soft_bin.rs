//! Screen-tile binning for the soft rasteriser (`shaders/soft_bin.wgsl`): every run projects
//! the faces of B meshes once and sorts them into lists of the 8 × 8 pixel tiles that their
//! candidate boxes (bounding box grown by the blur radius) touch, in five dispatches — clear,
//! count (integer atomics), scan, fill, sort — with no readback. The sort leaves every list
//! in ascending face order, so the passes that walk the lists (multiplying per-face factors
//! along them) give bit-identical results run to run.
//!
//! Capacity is fixed when the plan is built: `bin_capacity` entries per mesh, by default
//! [`default_capacity`], never more than one storage binding holds. Tiles are laid out in row
//! order and every tile from the first whose list would end past the capacity, and every tile
//! whose sort would pass [`sort_budget`], is marked `u32::MAX` and searched over all F faces (in
//! face order) by the rasteriser: overflow costs time, never faces, and the products are the
//! same bit for bit.

use super::soft_common::{params, verts_per_mesh, SoftParams};
use super::{check_u32, numel};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/soft_bin.wgsl` behind the prelude `soft_common.wgsl`.
pub const SOURCE: &str = concat!(
    include_str!("../../shaders/soft_common.wgsl"),
    include_str!("../../shaders/soft_bin.wgsl")
);

/// Tile side in pixels (`TILE` in soft_common.wgsl).
pub const TILE: usize = 8;
/// Words per face record (`REC` in soft_common.wgsl).
pub const RECORD: usize = 12;

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};
const CLEAR: KernelSpec = KernelSpec {
    family: "soft_bin",
    source: SOURCE,
    entry: "soft_bin_clear",
    bindings: &[U, X, X, W],
};
const COUNT: KernelSpec = KernelSpec {
    family: "soft_bin",
    source: SOURCE,
    entry: "soft_bin_count",
    bindings: &[U, W, X, W, X, X, R, R],
};
const SCAN: KernelSpec = KernelSpec {
    family: "soft_bin",
    source: SOURCE,
    entry: "soft_bin_scan",
    bindings: &[U, X, X, W, W],
};
const FILL: KernelSpec = KernelSpec {
    family: "soft_bin",
    source: SOURCE,
    entry: "soft_bin_fill",
    bindings: &[U, X, R, W, W, W],
};
const SORT: KernelSpec = KernelSpec {
    family: "soft_bin",
    source: SOURCE,
    entry: "soft_bin_sort",
    bindings: &[U, X, X, W, W, W],
};

/// Steps one invocation of `soft_bin_sort` may take (`SORT_BUDGET`): under llvmpipe's silent
/// 65535-iteration loop limit on CPU adapters, effectively unbounded on GPUs. A tile whose sort
/// would need more is searched over all faces instead (same result, slower).
pub fn sort_budget(plan: &PlanBuilder) -> u32 {
    if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        60_000
    } else {
        1 << 24
    }
}

/// The binned faces of B meshes, as plan values (u32 bits in f32 tensors).
#[derive(Clone, Debug)]
pub struct Bins {
    /// [B, F, RECORD]: projected corners (NDC-scaled pixels), depths, tile range.
    pub records: Value,
    /// [B · T + 1]: faces per tile (0 for a tile marked `u32::MAX`); the last word is the
    /// rasteriser's spill counter.
    pub counts: Value,
    /// [B · T]: first list entry of each tile, or `u32::MAX` for a tile searched over all faces.
    pub offsets: Value,
    /// [B, capacity]: face indices, tile after tile.
    pub lists: Value,
    /// Tile columns and rows.
    pub tiles: [usize; 2],
    /// List entries per mesh in `lists`.
    pub capacity: usize,
    /// Meshes B.
    pub batch: usize,
    /// The parameter block the soft kernels read for these bins.
    pub params: Vec<u8>,
}

/// List entries per mesh when `bin_capacity` is `None`: 64 per face plus 16 per tile — about
/// four times what a hand and an object need at 854 × 480 (85k entries for 5192 faces).
pub fn default_capacity(faces: usize, tiles: usize) -> usize {
    64 * faces + 16 * tiles
}

/// Tile columns and rows of an image.
pub fn tiles(s: &SoftParams) -> [usize; 2] {
    [s.width.div_ceil(TILE), s.height.div_ceil(TILE)]
}

/// Records the binning passes for `vertices` [B, V, 3] and `faces` (u32 words, [F, 3]).
pub fn bin_faces(
    plan: &mut PlanBuilder,
    s: &SoftParams,
    batch: usize,
    vertices: Value,
    faces: Value,
) -> Result<Bins> {
    let nv = verts_per_mesh(plan, vertices, batch)?;
    let nf = numel(plan, faces);
    if nf % 3 != 0 || nf == 0 {
        return Err(Error::Invalid(format!(
            "soft rasteriser: {nf} face words (need triples, at least one face)"
        )));
    }
    let nf = nf / 3;
    if s.width == 0 || s.height == 0 {
        return Err(Error::Invalid(format!(
            "soft rasteriser: image {}×{}",
            s.width, s.height
        )));
    }
    let tiles = tiles(s);
    if tiles[0] > 0xffff || tiles[1] > 0xffff {
        return Err(Error::Invalid(format!(
            "soft rasteriser: {tiles:?} tiles exceed the records' 16-bit tile range"
        )));
    }
    let nt = tiles[0] * tiles[1];
    let max_words = (plan.gpu().max_binding_bytes() / 4) as usize;
    let capacity = s
        .bin_capacity
        .unwrap_or_else(|| default_capacity(nf, nt))
        .min(max_words / batch);
    let params = params(s, batch, nf, nv, tiles, capacity)?;
    let records = plan.temp("soft.records", &[batch, nf, RECORD])?;
    let counts = plan.temp("soft.tile_counts", &[batch * nt + 1])?;
    let offsets = plan.temp("soft.tile_offsets", &[batch * nt])?;
    let lists = plan.temp("soft.tile_faces", &[(batch * capacity).max(1)])?;
    let b = check_u32("batch", batch)?;
    let clear = super::grid(plan, batch * nt + 1, 64)?;
    plan.dispatch(&CLEAR, &[], &params, &[counts], clear)?;
    let per_face = [check_u32("face workgroups", nf.div_ceil(64))?, 1, b];
    plan.dispatch(
        &COUNT,
        &[],
        &params,
        &[records, counts, vertices, faces],
        per_face,
    )?;
    plan.dispatch(&SCAN, &[], &params, &[counts, offsets], [b, 1, 1])?;
    plan.dispatch(
        &FILL,
        &[],
        &params,
        &[records, counts, offsets, lists],
        per_face,
    )?;
    let mut per_tile = super::grid(plan, nt, 64)?;
    per_tile[2] = b;
    let budget = [("SORT_BUDGET", sort_budget(plan) as f64)];
    plan.dispatch(&SORT, &budget, &params, &[counts, offsets, lists], per_tile)?;
    Ok(Bins {
        records,
        counts,
        offsets,
        lists,
        tiles,
        capacity,
        batch,
        params,
    })
}

/// CPU twin of the binning (f64), for the tests.
pub mod cpu {
    use super::{tiles, SoftParams, TILE};

    /// For one mesh (`vertices` [V, 3]), the sorted faces of each tile (row order) whose
    /// candidate box — bounding box of the projected corners grown by the blur radius plus
    /// 0.05 px, as the kernel computes it — grown by `slack` more pixels touches the tile.
    /// Degenerate faces (|area| < 1e-20 in NDC-scaled units) are in no tile.
    pub fn tile_faces(
        s: &SoftParams,
        vertices: &[f32],
        faces: &[[u32; 3]],
        slack: f64,
    ) -> Vec<Vec<u32>> {
        let [tx, ty] = tiles(s);
        let sc = s.scale as f64;
        let pr = |i: u32| {
            let v = &vertices[3 * i as usize..3 * i as usize + 3];
            let (x, y, z) = (v[0] as f64, v[1] as f64, v[2] as f64);
            [
                sc * (s.k[0] as f64 * x / z + s.k[2] as f64),
                sc * (s.k[1] as f64 * y / z + s.k[3] as f64),
            ]
        };
        let mut out = vec![Vec::new(); tx * ty];
        for (f, t) in faces.iter().enumerate() {
            let [a, b, c] = t.map(pr);
            let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
            if area.abs() < 1e-20 || !area.is_finite() {
                continue;
            }
            let r = (s.blur as f64).sqrt() / sc + 0.05 + slack;
            let size = [s.width as f64, s.height as f64];
            let mut range = [0i64; 4];
            for k in 0..2 {
                let lo = a[k].min(b[k]).min(c[k]) / sc - r - 0.5;
                let hi = a[k].max(b[k]).max(c[k]) / sc + r - 0.5;
                range[k] = lo.ceil().clamp(0.0, size[k]) as i64;
                range[k + 2] = hi.floor().clamp(-1.0, size[k] - 1.0) as i64;
            }
            if range[0] > range[2] || range[1] > range[3] {
                continue;
            }
            let t = TILE as i64;
            for y in range[1] / t..=range[3] / t {
                for x in range[0] / t..=range[2] / t {
                    out[y as usize * tx + x as usize].push(f as u32);
                }
            }
        }
        out
    }
}
