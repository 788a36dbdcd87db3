//! Penetration between a hand and an object: the differentiable loss (through
//! `kernels::sdf`) and the evaluation quantities of Jiang et al. 2021 — the maximum depth of
//! hand vertices inside the object, and the volume of the object voxelised at 5 mm that lies
//! inside the hand (cm³).

use crate::error::{Error, Result};
use crate::gpu::{Gpu, PlanBuilder};
use crate::kernels::sdf;

/// Voxel pitch of the volume measure, metres.
pub const VOXEL_PITCH_M: f32 = 0.005;
/// Volume of one voxel, cm³ (0.5 cm cubed), exact.
pub const VOXEL_CM3: f64 = 0.125;

/// A closed triangle mesh: vertices [V × 3] metres, faces.
#[derive(Clone, Copy, Debug)]
pub struct MeshRef<'a> {
    /// Vertices [V × 3], metres.
    pub vertices: &'a [f32],
    /// Triangles (vertex ids).
    pub faces: &'a [[u32; 3]],
}

/// ψ and ∇ψ of `points` against `mesh` on the GPU (one submit), rows (ψ, ∂x, ∂y, ∂z).
pub fn signed_distances(gpu: &Gpu, points: &[f32], mesh: MeshRef) -> Result<Vec<f32>> {
    let (n, nv) = (points.len() / 3, mesh.vertices.len() / 3);
    if n == 0 {
        return Ok(Vec::new());
    }
    let tp = gpu.upload("points", &[n, 3], points)?;
    let tv = gpu.upload("mesh vertices", &[nv, 3], mesh.vertices)?;
    let tf = gpu.upload(
        "mesh faces",
        &[mesh.faces.len(), 3],
        &sdf::face_words(mesh.faces, nv)?,
    )?;
    let mut plan = PlanBuilder::new(gpu);
    let (a, b, c) = (plan.external(&tp), plan.external(&tv), plan.external(&tf));
    let out = plan.temp("signed distances", &[n, 4])?;
    sdf::signed_distance(&mut plan, a, b, c, out)?;
    plan.keep(out);
    let plan = plan.build()?;
    plan.run(gpu)?;
    gpu.download(
        plan.output(out)
            .ok_or_else(|| Error::Invalid("kept output missing".into()))?,
    )
}

/// Largest depth of a hand vertex inside the object (metres; 0 when none is inside).
pub fn max_depth(gpu: &Gpu, hand_vertices: &[f32], object: MeshRef) -> Result<f32> {
    let sd = signed_distances(gpu, hand_vertices, object)?;
    Ok(sd.chunks_exact(4).map(|r| r[0]).fold(0.0, f32::max))
}

/// Voxel centres of the object's bounding box at `pitch`.
fn voxel_centres(object: MeshRef, pitch: f32) -> Vec<f32> {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for v in object.vertices.chunks_exact(3) {
        for k in 0..3 {
            lo[k] = lo[k].min(v[k]);
            hi[k] = hi[k].max(v[k]);
        }
    }
    let n: Vec<usize> = (0..3)
        .map(|k| (((hi[k] - lo[k]) / pitch).ceil() as usize).max(1))
        .collect();
    let mut out = Vec::with_capacity(n[0] * n[1] * n[2] * 3);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for l in 0..n[2] {
                out.extend_from_slice(&[
                    lo[0] + (i as f32 + 0.5) * pitch,
                    lo[1] + (j as f32 + 0.5) * pitch,
                    lo[2] + (l as f32 + 0.5) * pitch,
                ]);
            }
        }
    }
    out
}

/// Penetration volume, cm³: voxel centres (5 mm pitch over the object's bounding box) inside
/// both the object and the hand (winding number > ½), times the voxel volume.
pub fn volume_cm3(gpu: &Gpu, hand: MeshRef, object: MeshRef) -> Result<f64> {
    let centres = voxel_centres(object, VOXEL_PITCH_M);
    let in_obj = signed_distances(gpu, &centres, object)?;
    let in_hand = signed_distances(gpu, &centres, hand)?;
    let count = in_obj
        .chunks_exact(4)
        .zip(in_hand.chunks_exact(4))
        .filter(|(o, h)| o[0] > 0.0 && h[0] > 0.0)
        .count();
    Ok(count as f64 * VOXEL_CM3)
}

/// CPU twins.
pub mod cpu {
    use super::{voxel_centres, MeshRef, VOXEL_PITCH_M};
    use crate::kernels::sdf::cpu as sdf;

    /// [`super::max_depth`] on the CPU.
    pub fn max_depth(hand_vertices: &[f32], object: MeshRef) -> f64 {
        hand_vertices
            .chunks_exact(3)
            .map(|p| sdf::signed_distance([p[0], p[1], p[2]], object.vertices, object.faces)[0])
            .fold(0.0, f64::max)
    }

    /// [`super::volume_cm3`] on the CPU.
    pub fn volume_cm3(hand: MeshRef, object: MeshRef) -> f64 {
        let c = voxel_centres(object, VOXEL_PITCH_M);
        let count = c
            .chunks_exact(3)
            .filter(|p| {
                let q = [p[0] as f64, p[1] as f64, p[2] as f64];
                sdf::winding_number(q, object.vertices, object.faces) > 0.5
                    && sdf::winding_number(q, hand.vertices, hand.faces) > 0.5
            })
            .count();
        count as f64 * super::VOXEL_CM3
    }
}
