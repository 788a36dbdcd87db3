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
    /// For each dense vertex, the MANO vertex a `sparse`-mode contact on it pulls: itself for
    /// the first 778; for the midpoint of edge (a, b), the template vertex nearest to the edge's
    /// Loop-subdivision point ⅜(a + b) + ⅛(c + d), c and d the opposite corners of its two
    /// faces (ties → the lower id). Measured against published EC-fit's
    /// `sparse_dense_mapping.json` on nine posed WiLoR hands (the licensed template was not at
    /// hand): 1689–1940 of the 2328 midpoints agree (mean 1836, 79 %; 1.3–1.9 mm mean, 19–29 mm
    /// largest distance between the two picks), where the nearest vertex to the plain midpoint
    /// agrees for ≈ 992 and the higher-id endpoint for 1146. The table is not reproduced
    /// exactly: about 700 edges are near-ties. Pass the user's table for EC-fit's exact picks.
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
        let closed = model.closed_faces();
        let mut opposite: std::collections::HashMap<[u32; 2], Vec<u32>> =
            std::collections::HashMap::new();
        for f in &closed {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                opposite
                    .entry([a.min(b), a.max(b)])
                    .or_default()
                    .push(f[(k + 2) % 3]);
            }
        }
        let t = &model.v_template;
        let p = |i: u32| {
            let i = i as usize;
            [t[i * 3] as f64, t[i * 3 + 1] as f64, t[i * 3 + 2] as f64]
        };
        let mut dense_to_sparse: Vec<u32> = (0..NUM_VERTS as u32).collect();
        let mut sparse_to_dense: Vec<Vec<u32>> = (0..NUM_VERTS as u32).map(|i| vec![i]).collect();
        for (e, &[a, b]) in edges.iter().enumerate() {
            let (pa, pb) = (p(a), p(b));
            let q: [f64; 3] = match opposite.get(&[a.min(b), a.max(b)]).map(Vec::as_slice) {
                Some(&[c, d]) => {
                    let (pc, pd) = (p(c), p(d));
                    std::array::from_fn(|k| 0.375 * (pa[k] + pb[k]) + 0.125 * (pc[k] + pd[k]))
                }
                // Not two faces on the edge: the plain midpoint.
                _ => std::array::from_fn(|k| 0.5 * (pa[k] + pb[k])),
            };
            let nearest = (0..NUM_VERTS as u32)
                .map(|v| {
                    let y = p(v);
                    let d2: f64 = (0..3).map(|k| (q[k] - y[k]).powi(2)).sum();
                    (d2, v)
                })
                .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
                .map_or(a, |(_, v)| v);
            dense_to_sparse.push(nearest);
            sparse_to_dense[nearest as usize].push((NUM_VERTS + e) as u32);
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

/// The dense → MANO vertex map of published EC-fit's `sparse_dense_mapping.json` for `side`
/// (`mr_dense2sparse` right, `ml_dense2sparse` left: 3106 MANO vertex ids, the first 778 the
/// identity). EC-fit fits a dense contact on the MANO vertex this map names. Measured on the
/// file against the dense numbering above (with EC-fit's seal): for each midpoint it names an
/// endpoint of its edge 2092 times (946 the lower id, 1146 the higher) and another vertex 236
/// times (of those, 220 an opposite corner of one of the edge's two faces), the same list for
/// both sides; no rule of the topology alone reproduces it. [`DenseHand::dense_to_sparse`] is
/// the closest rule found (nearest vertex to the Loop-subdivision point, 79 % agreement on
/// posed hands). The file is not shipped: pass the user's copy.
pub fn load_dense_to_sparse(path: &std::path::Path, side: super::Side) -> Result<Vec<u32>> {
    let text = crate::io::read_text(path, crate::io::MAX_JSON_FILE_BYTES)?;
    parse_dense_to_sparse(&path.display().to_string(), &text, side)
}

/// [`load_dense_to_sparse`] of JSON text; `source` names it in errors.
pub fn parse_dense_to_sparse(source: &str, text: &str, side: super::Side) -> Result<Vec<u32>> {
    let key = match side {
        super::Side::Right => "mr_dense2sparse",
        super::Side::Left => "ml_dense2sparse",
    };
    let bad = |m: String| Error::format(source, format!("sparse–dense map: {m}"));
    let json: serde_json::Value =
        serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let list = json
        .get(key)
        .and_then(|v| v.as_array())
        .ok_or_else(|| bad(format!("no `{key}` list")))?;
    if list.len() != NUM_DENSE_VERTS {
        return Err(bad(format!(
            "`{key}` has {} entries, expected {NUM_DENSE_VERTS}",
            list.len()
        )));
    }
    let mut map = Vec::with_capacity(NUM_DENSE_VERTS);
    for (d, v) in list.iter().enumerate() {
        let s = v
            .as_u64()
            .filter(|&s| (s as usize) < NUM_VERTS)
            .ok_or_else(|| {
                bad(format!(
                    "`{key}[{d}]` = {v} is not a MANO vertex id (0..{NUM_VERTS})"
                ))
            })?;
        if d < NUM_VERTS && s as usize != d {
            return Err(bad(format!(
                "`{key}[{d}]` = {s}: the first {NUM_VERTS} dense vertices are MANO's own"
            )));
        }
        map.push(s as u32);
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hand::Side;

    #[test]
    fn sparse_dense_map_reads_per_side_and_names_bad_entries() {
        let mut right: Vec<u32> = (0..NUM_VERTS as u32).collect();
        right.extend((0..(NUM_DENSE_VERTS - NUM_VERTS) as u32).map(|i| i % 778));
        let left: Vec<u32> = right
            .iter()
            .map(|&x| if x >= 778 { 0 } else { x })
            .collect();
        let text =
            serde_json::json!({"mr_dense2sparse": right, "ml_dense2sparse": left}).to_string();
        assert_eq!(
            parse_dense_to_sparse("m.json", &text, Side::Right).unwrap(),
            right
        );
        assert_eq!(
            parse_dense_to_sparse("m.json", &text, Side::Left).unwrap(),
            left
        );
        let mut bad = right.clone();
        bad[5] = 6;
        let t = serde_json::json!({ "mr_dense2sparse": bad }).to_string();
        let e = parse_dense_to_sparse("m.json", &t, Side::Right)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("m.json") && e.contains("mr_dense2sparse[5]"),
            "{e}"
        );
        let e = parse_dense_to_sparse("m.json", "{}", Side::Left)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no `ml_dense2sparse`"), "{e}");
        let t = serde_json::json!({ "mr_dense2sparse": [1, 2] }).to_string();
        let e = parse_dense_to_sparse("m.json", &t, Side::Right)
            .unwrap_err()
            .to_string();
        assert!(e.contains("2 entries"), "{e}");
    }
}
