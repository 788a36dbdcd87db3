//! Midpoint subdivision (trimesh's `remesh.subdivide` order) and posing the dense mesh from
//! its base mesh on the GPU.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, DType, KernelSpec, PlanBuilder, Value};

/// `shaders/subdivide.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/subdivide.wgsl");

const SPEC: KernelSpec = KernelSpec {
    family: "subdivide",
    source: SOURCE,
    entry: "midpoints",
    bindings: &[
        Access::Uniform,
        Access::ReadWrite,
        Access::Read,
        Access::Read,
    ],
};

/// `base` [B, V, 3] and `edges` (u32 pairs, stored as an f32-typed tensor of 2·E words:
/// upload with [`edge_words`]) → `out` [B, V + E, 3].
pub fn midpoints(
    plan: &mut PlanBuilder,
    batch: usize,
    base_verts: usize,
    edges: Value,
    base: Value,
    out: Value,
) -> Result<()> {
    check_f32(plan, base, "base vertices")?;
    check_numel(plan, base, "base vertices", batch * base_verts * 3)?;
    if plan.dtype(edges) != DType::F32 {
        return Err(Error::Invalid(format!(
            "edge list `{}` must be 32-bit words",
            plan.name(edges)
        )));
    }
    let n_words: usize = plan.shape(edges).iter().product();
    if n_words % 2 != 0 {
        return Err(Error::shape(
            format!("edge list `{}`", plan.name(edges)),
            "[E, 2]",
            format!("{:?}", plan.shape(edges)),
        ));
    }
    let e = n_words / 2;
    check_numel(plan, out, "dense vertices", batch * (base_verts + e) * 3)?;
    let p = words(&[
        check_u32("batch", batch)?,
        check_u32("vertices", base_verts)?,
        check_u32("edges", e)?,
        0,
    ]);
    let g = grid(plan, batch * (base_verts + e), 64)?;
    plan.dispatch(&SPEC, &[], &p, &[out, base, edges], g)
}

/// Edge pairs as the 32-bit words the kernel reads (bit patterns stored in an f32 tensor).
pub fn edge_words(edges: &[[u32; 2]]) -> Vec<f32> {
    edges
        .iter()
        .flat_map(|e| [f32::from_bits(e[0]), f32::from_bits(e[1])])
        .collect()
}

/// CPU twins.
pub mod cpu {
    /// trimesh's `remesh.subdivide` on all faces: one midpoint per unique edge, edges ordered
    /// as trimesh orders them (sorted pairs (lo, hi), by hi then lo — the order of its packed
    /// row hash), and each face split into `[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]`.
    /// Returns (new faces, unique edges); new vertex `V + e` is the midpoint of `edges[e]`.
    pub fn subdivide(num_verts: usize, faces: &[[u32; 3]]) -> (Vec<[u32; 3]>, Vec<[u32; 2]>) {
        let sorted = |a: u32, b: u32| if a < b { [a, b] } else { [b, a] };
        let mut all: Vec<[u32; 2]> = faces
            .iter()
            .flat_map(|f| [sorted(f[0], f[1]), sorted(f[1], f[2]), sorted(f[2], f[0])])
            .collect();
        let key = |e: &[u32; 2]| ((e[1] as u64) << 32) | e[0] as u64;
        let mut unique = all.clone();
        unique.sort_by_key(key);
        unique.dedup();
        let index: std::collections::HashMap<u64, u32> = unique
            .iter()
            .enumerate()
            .map(|(i, e)| (key(e), (num_verts + i) as u32))
            .collect();
        let mid: Vec<u32> = all.drain(..).map(|e| index[&key(&e)]).collect();
        let mut out = Vec::with_capacity(faces.len() * 4);
        for (i, f) in faces.iter().enumerate() {
            let (ab, bc, ca) = (mid[3 * i], mid[3 * i + 1], mid[3 * i + 2]);
            out.push([f[0], ab, ca]);
            out.push([ab, f[1], bc]);
            out.push([ca, bc, f[2]]);
            out.push([ab, bc, ca]);
        }
        (out, unique)
    }

    /// Dense vertices [(V + E) × 3] from base vertices [V × 3].
    pub fn midpoints(base: &[f32], edges: &[[u32; 2]]) -> Vec<f32> {
        let mut out = base.to_vec();
        for e in edges {
            for c in 0..3 {
                out.push(
                    ((base[e[0] as usize * 3 + c] as f64 + base[e[1] as usize * 3 + c] as f64)
                        * 0.5) as f32,
                );
            }
        }
        out
    }
}
