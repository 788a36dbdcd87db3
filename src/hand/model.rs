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

/// The 14 faces that close MANO's wrist opening (used for the dense 3106-vertex hand and for
/// inside/outside tests).
pub const WRIST_SEAL_FACES: [[u32; 3]; 14] = [
    [92, 38, 234],
    [234, 38, 239],
    [38, 122, 239],
    [239, 122, 279],
    [122, 118, 279],
    [279, 118, 215],
    [118, 117, 215],
    [215, 117, 214],
    [117, 119, 214],
    [214, 119, 121],
    [119, 120, 121],
    [121, 120, 78],
    [120, 108, 78],
    [78, 108, 79],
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
    Right,
    Left,
}

/// A MANO model on the host, in the pickle's layout (all f32, row-major).
#[derive(Clone, Debug)]
pub struct ManoModel {
    /// Where it came from (a file path, or "synthetic right hand" …), for messages.
    pub source: String,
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
    /// [45] mean hand pose (axis-angle), added unless `flat_hand_mean`.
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

    /// Opens a MANO safetensors file (see `weights-format/MANO.md`).
    pub fn open(path: impl AsRef<std::path::Path>, side: Side) -> Result<ManoModel> {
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
