//! The MANO model file: safetensors holding the official pickle's keys, validated on load.

use crate::error::{Error, Result};
use crate::nn::WeightStore;

/// Number of MANO vertices.
pub const NUM_VERTS: usize = 778;
/// Number of MANO faces (the open wrist; see [`WRIST_SEAL_FACES`]).
pub const NUM_FACES: usize = 1538;
/// Number of MANO joints (wrist + 15 finger joints).
pub const NUM_JOINTS: usize = 16;
/// Shape coefficients.
pub const NUM_BETAS: usize = 10;
/// Pose-corrective features: 15 non-root joints × 9 entries of (R − I).
pub const NUM_POSE_FEATURES: usize = 135;

/// The 14 faces that close MANO's wrist opening, as published EC-fit closes the right hand
/// (`src/constants.py` of ZJHTerry18/ec-fit) and in its order. The dense 3106-vertex hand of
/// EPIC-Contact's annotations is the midpoint subdivision of MANO's faces plus these, so its
/// numbering (trimesh's edge order) depends on this triangulation of the rim; any other one
/// (this crate used a strip until 2026-12) numbers hundreds of the 2328 midpoints differently
/// (561 on MANO, 508 on the synthetic hand).
/// Also closes the hand for inside/outside tests ([`ManoModel::closed_faces`] orients it).
pub const WRIST_SEAL_FACES: [[u32; 3]; 14] = [
    [79, 78, 214],
    [92, 38, 122],
    [108, 79, 215],
    [117, 119, 279],
    [118, 117, 279],
    [118, 239, 122],
    [119, 120, 108],
    [121, 214, 78],
    [214, 215, 79],
    [215, 119, 108],
    [215, 279, 119],
    [234, 92, 122],
    [239, 234, 122],
    [279, 239, 118],
];

/// Published EC-fit's seal for the left hand: the right hand's triangles, each reversed (the
/// same triangulation, so the same dense numbering), in EC-fit's order.
pub const WRIST_SEAL_FACES_LEFT: [[u32; 3]; 14] = [
    [79, 108, 215],
    [79, 214, 78],
    [92, 234, 122],
    [108, 120, 119],
    [117, 118, 279],
    [118, 122, 239],
    [119, 117, 279],
    [122, 38, 92],
    [214, 121, 78],
    [215, 108, 119],
    [215, 119, 279],
    [215, 214, 79],
    [234, 239, 122],
    [239, 279, 118],
];

/// Fingertip vertex ids (smplx): thumb, index, middle, ring, pinky.
pub const FINGERTIP_VERTS: [usize; 5] = [744, 320, 443, 554, 671];

/// Order of the 21 keypoints (OpenPose) as indices into [16 joints ‖ 5 fingertips in the
/// order of [`FINGERTIP_VERTS`]].
pub const OPENPOSE_ORDER: [usize; 21] = [
    0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
];

/// Which hand a model is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    /// The right hand (`MANO_RIGHT.pkl`).
    Right,
    /// The left hand (`MANO_LEFT.pkl`).
    Left,
}

/// A MANO model on the host, in the pickle's layout (all f32, row-major).
#[derive(Clone, Debug)]
pub struct ManoModel {
    /// Where it came from (a file path, or "synthetic right hand" …), for messages.
    pub source: String,
    /// Which hand the model is.
    pub side: Side,
    /// Whether this is the repository's generated stand-in rather than the licensed MANO.
    pub synthetic: bool,
    /// [778, 3] metres.
    pub v_template: Vec<f32>,
    /// [778, 3, 10].
    pub shapedirs: Vec<f32>,
    /// [778, 3, 135].
    pub posedirs: Vec<f32>,
    /// [16, 778] (dense).
    pub j_regressor: Vec<f32>,
    /// [778, 16] skinning weights, rows sum to 1.
    pub weights: Vec<f32>,
    /// Parent of each joint, `None` for the root (kintree_table row 0).
    pub parents: [Option<usize>; NUM_JOINTS],
    /// [1538, 3] vertex ids.
    pub faces: Vec<[u32; 3]>,
    /// [45, 45] PCA basis of the hand pose (rows are components).
    pub hands_components: Vec<f32>,
    /// \[45\] mean hand pose (axis-angle), added unless `flat_hand_mean`.
    pub hands_mean: Vec<f32>,
}

/// `v` as an integer; errors name the file (`source`) and the element.
fn int_of(v: f32, what: &str, source: &str) -> Result<i64> {
    if !v.is_finite() || v.fract() != 0.0 {
        return Err(Error::format(
            source,
            format!("`{what}` holds {v}, not an integer"),
        ));
    }
    Ok(v as i64)
}

impl ManoModel {
    /// Reads a MANO safetensors file (keys as in the official pickle, optionally under
    /// `prefix`, e.g. `weights.` in the golden cases). Every missing or mis-shaped key and every
    /// non-finite value is reported at once, by name.
    pub fn from_store(store: &WeightStore, prefix: &str, side: Side) -> Result<ManoModel> {
        let mut problems = Vec::new();
        let mut get = |key: &str, shape: &[usize]| -> Vec<f32> {
            let full = format!("{prefix}{key}");
            match store.get(&full) {
                None => {
                    problems.push(format!("missing `{full}` (expected shape {shape:?})"));
                    vec![0.0; shape.iter().product()]
                }
                Some(t) if t.shape != shape => {
                    problems.push(format!(
                        "`{full}` has shape {:?}, expected {shape:?}",
                        t.shape
                    ));
                    vec![0.0; shape.iter().product()]
                }
                Some(t) => {
                    let v = t.to_f32();
                    let bad = v.iter().filter(|x| !x.is_finite()).count();
                    if bad > 0 {
                        problems.push(format!("`{full}` holds {bad} NaN or infinite value(s)"));
                    }
                    v
                }
            }
        };
        let v_template = get("v_template", &[NUM_VERTS, 3]);
        let shapedirs = get("shapedirs", &[NUM_VERTS, 3, NUM_BETAS]);
        let posedirs = get("posedirs", &[NUM_VERTS, 3, NUM_POSE_FEATURES]);
        let j_regressor = get("J_regressor", &[NUM_JOINTS, NUM_VERTS]);
        let weights = get("weights", &[NUM_VERTS, NUM_JOINTS]);
        let kintree = get("kintree_table", &[2, NUM_JOINTS]);
        let f = get("f", &[NUM_FACES, 3]);
        let hands_components = get("hands_components", &[45, 45]);
        let hands_mean = get("hands_mean", &[45]);
        let want_side = match side {
            Side::Right => "right",
            Side::Left => "left",
        };
        if let Some(s) = store.metadata("side") {
            if s != want_side {
                problems.push(format!(
                    "the file is a {s} hand (metadata `side`), a {want_side} hand was asked for"
                ));
            }
        }
        if !problems.is_empty() {
            return Err(Error::Weights {
                source: store.source().to_string(),
                problems,
            });
        }
        // Each joint is regressed from the vertices: a row that sums to zero (an all-zero
        // regressor) would put every joint at the origin and fold the whole hand onto it.
        // (MANO's rows sum to 1; a synthetic model's need not, so only ≤ 0 is refused.)
        for (j, row) in j_regressor.chunks_exact(NUM_VERTS).enumerate() {
            let sum: f64 = row.iter().map(|&x| x as f64).sum();
            if sum <= 1e-6 {
                return Err(Error::Invalid(format!(
                    "{}: `{prefix}J_regressor` row {j} sums to {sum:e}: joint {j} is regressed \
                     from no vertex (MANO's rows sum to 1)",
                    store.source()
                )));
            }
        }
        // Skinning weights blend joints per vertex: a vertex whose weights sum to zero would
        // collapse to the origin.
        if let Some(i) = weights
            .chunks_exact(NUM_JOINTS)
            .position(|w| w.iter().map(|&x| x as f64).sum::<f64>() <= 1e-6)
        {
            return Err(Error::Invalid(format!(
                "{}: `{prefix}weights` of vertex {i} sum to zero: it follows no joint (MANO's \
                 rows sum to 1)",
                store.source()
            )));
        }
        let mut parents = [None; NUM_JOINTS];
        for (j, p) in parents.iter_mut().enumerate() {
            let v = int_of(
                kintree[j],
                &format!("{prefix}kintree_table[0][{j}]"),
                store.source(),
            )?;
            if j == 0 {
                continue;
            }
            if v < 0 || v as usize >= j {
                return Err(Error::Invalid(format!(
                    "{}: `{prefix}kintree_table` gives joint {j} the parent {v}; parents must precede their children",
                    store.source()
                )));
            }
            *p = Some(v as usize);
        }
        let mut faces = Vec::with_capacity(NUM_FACES);
        for (i, tri) in f.chunks_exact(3).enumerate() {
            let mut t = [0u32; 3];
            for k in 0..3 {
                let v = int_of(tri[k], &format!("{prefix}f[{i}][{k}]"), store.source())?;
                if v < 0 || v as usize >= NUM_VERTS {
                    return Err(Error::Invalid(format!(
                        "{}: `{prefix}f[{i}]` refers to vertex {v}, outside 0..{NUM_VERTS}",
                        store.source()
                    )));
                }
                t[k] = v as u32;
            }
            faces.push(t);
        }
        Ok(ManoModel {
            source: store.source().to_string(),
            side,
            synthetic: store.metadata("synthetic") == Some("true"),
            v_template,
            shapedirs,
            posedirs,
            j_regressor,
            weights,
            parents,
            faces,
            hands_components,
            hands_mean,
        })
    }

    /// The faces closed with the 14 wrist-seal faces, the seal oriented like the model's own
    /// faces (a consistent surface runs each shared edge in opposite directions). The seal's
    /// orientation is decided from the mesh, not from the side, because a mirrored left model
    /// may or may not have had its faces reversed.
    pub fn closed_faces(&self) -> Vec<[u32; 3]> {
        let directed: std::collections::HashSet<(u32, u32)> = self
            .faces
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .collect();
        let (mut same, mut opposite) = (0, 0);
        for f in WRIST_SEAL_FACES {
            for (a, b) in [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])] {
                same += directed.contains(&(a, b)) as usize;
                opposite += directed.contains(&(b, a)) as usize;
            }
        }
        let mut out = self.faces.clone();
        if same > opposite {
            out.extend(WRIST_SEAL_FACES.iter().map(|&[a, b, c]| [a, c, b]));
        } else {
            out.extend_from_slice(&WRIST_SEAL_FACES);
        }
        out
    }

    /// Opens a MANO model: the official pickle (`MANO_RIGHT.pkl` / `MANO_LEFT.pkl`, read
    /// directly, see [`super::mano_pickle`]) or a safetensors file (`weights-format/MANO.md`).
    pub fn open(path: impl AsRef<std::path::Path>, side: Side) -> Result<ManoModel> {
        let path = path.as_ref();
        let is_pickle = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("pkl") || e.eq_ignore_ascii_case("pickle"));
        if is_pickle {
            return Self::from_store(&super::mano_pickle::store(path)?, "", side);
        }
        Self::from_store(&WeightStore::open(path)?, "", side)
    }
}

/// The known defect of `MANO_LEFT.pkl`: its shapedirs' x component equals the right hand's,
/// where mirroring requires it negated. ARCTIC and HaMeR test
/// `Σ |left.shapedirs[:, 0, :] − right.shapedirs[:, 0, :]| < 1` and negate the left x row when
/// it holds; this does the same. Returns whether the left model was changed.
pub fn fix_left_shapedirs(left: &mut ManoModel, right: &ManoModel) -> bool {
    let x_row = |m: &ManoModel, v: usize, l: usize| m.shapedirs[(v * 3) * NUM_BETAS + l];
    let mut diff = 0.0f64;
    for v in 0..NUM_VERTS {
        for l in 0..NUM_BETAS {
            diff += (x_row(left, v, l) as f64 - x_row(right, v, l) as f64).abs();
        }
    }
    if diff >= 1.0 {
        return false;
    }
    for v in 0..NUM_VERTS {
        for l in 0..NUM_BETAS {
            left.shapedirs[(v * 3) * NUM_BETAS + l] *= -1.0;
        }
    }
    true
}
