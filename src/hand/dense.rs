//! The dense 3106-vertex hand of the contact annotations: trimesh's midpoint subdivision of
//! MANO's 778 vertices and 1538 faces plus the 14 wrist-sealing faces (778 + 2328 edge
//! midpoints). Posing it is a fixed linear map of the posed 778-vertex hand.

use super::model::{ManoModel, NUM_VERTS};
use crate::error::{Error, Result};
use crate::kernels::subdivide::cpu;

/// Vertices of the dense hand.
pub const NUM_DENSE_VERTS: usize = 3106;

/// Topology of the dense hand and its maps to and from the MANO vertices.
#[derive(Clone, Debug)]
pub struct DenseHand {
    /// 6208 faces (4 per closed MANO face, trimesh's order).
    pub faces: Vec<[u32; 3]>,
    /// Edge `e` gives dense vertex `778 + e` as its midpoint.
    pub edges: Vec<[u32; 2]>,
    /// For each dense vertex, its nearest MANO vertex on the template (ties → the lower id).
    pub dense_to_sparse: Vec<u32>,
    /// For each MANO vertex, the dense vertices whose nearest MANO vertex it is (itself first).
    pub sparse_to_dense: Vec<Vec<u32>>,
}

impl DenseHand {
    /// Builds the dense hand of `model` (its faces closed with the wrist seal).
    pub fn new(model: &ManoModel) -> Result<DenseHand> {
        let (faces, edges) = cpu::subdivide(NUM_VERTS, &model.closed_faces());
        if NUM_VERTS + edges.len() != NUM_DENSE_VERTS {
            return Err(Error::Invalid(format!(
                "{}: the closed hand has {} unique edges, so {} dense vertices instead of {NUM_DENSE_VERTS}; is the mesh MANO's topology?",
                model.source,
                edges.len(),
                NUM_VERTS + edges.len()
            )));
        }
        let dense = cpu::midpoints(&model.v_template, &edges);
        let p = |v: &[f32], i: usize| [v[i * 3] as f64, v[i * 3 + 1] as f64, v[i * 3 + 2] as f64];
        let mut dense_to_sparse = Vec::with_capacity(NUM_DENSE_VERTS);
        let mut sparse_to_dense = vec![Vec::new(); NUM_VERTS];
        for d in 0..NUM_DENSE_VERTS {
            let x = p(&dense, d);
            let nearest = if d < NUM_VERTS {
                d
            } else {
                (0..NUM_VERTS)
                    .map(|s| {
                        let y = p(&model.v_template, s);
                        (
                            (x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2),
                            s,
                        )
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                    .map(|(_, s)| s)
                    .unwrap_or(0)
            };
            dense_to_sparse.push(nearest as u32);
            sparse_to_dense[nearest].push(d as u32);
        }
        Ok(DenseHand {
            faces,
            edges,
            dense_to_sparse,
            sparse_to_dense,
        })
    }

    /// Dense vertices [3106 × 3] of a posed MANO hand [778 × 3] (CPU; the GPU path is
    /// `kernels::subdivide::midpoints`).
    pub fn pose(&self, vertices: &[f32]) -> Result<Vec<f32>> {
        if vertices.len() != NUM_VERTS * 3 {
            return Err(Error::shape(
                "posed MANO vertices",
                format!("[{NUM_VERTS}, 3]"),
                format!("{} values", vertices.len()),
            ));
        }
        Ok(cpu::midpoints(vertices, &self.edges))
    }
}
