//! `wilor_output.pkl`, the hand initialisation that published EC-fit's inputs carry: a pickle
//! (read by [`crate::io::pickle`], no Python) of a dict `{"right": {...}, "left": {...}}` whose
//! per-side dicts hold numpy arrays as WiLoR's demo writes them. Fields (shapes checked):
//!
//! | key | shape | meaning |
//! | --- | --- | --- |
//! | `rot` | `[3, 3]` | global orientation as a rotation matrix |
//! | `hand_params_original` | `[45]` | MANO hand pose, axis-angle per joint (flat mean) |
//! | `hand_params` | `[45]` | the same after WiLoR's own processing (not used by EC-fit) |
//! | `betas` | `[10]` | MANO shape |
//! | `pred_cam_t` | `[3]` | translation, camera frame, metres |
//! | `focal_length` | `[]` | focal length scaled to the frame (pixels) |
//! | `img_size` | `[2]` | the frame's width, height (pixels) |
//! | `box_center` | `[2]` | WiLoR's hand box centre (pixels) |
//! | `box_size` | `[]` | its side (pixels) |
//! | `vertices` | `[778, 3]` | WiLoR's posed MANO vertices |
//! | `kps` | `[21, 3]` | keypoints |
//!
//! [`WilorHand::mano_params`] turns a side into MANO parameters exactly as EC-fit's
//! `load_hand_params` does: `global_orient` = the rotation vector of `rot`, with its y and z
//! negated for a left hand; `hand_pose` = `hand_params_original` as it is; `betas`;
//! `transl` = `pred_cam_t`; flat hand mean.

use std::path::Path;

use super::sample::{check_rotation, ManoParams};
use crate::error::{Error, Result};
use crate::hand::Side;
use crate::io::pickle::{Allow, Pickle};
use crate::kernels::rotations::cpu::matrix_to_axis_angle;

/// One side of `wilor_output.pkl`.
#[derive(Clone, Debug, PartialEq)]
pub struct WilorHand {
    /// Global orientation, row-major rotation matrix.
    pub rot: [f32; 9],
    /// `hand_params_original`: 15 joints × axis-angle (radians).
    pub hand_pose: Vec<f32>,
    /// MANO shape coefficients \[10\].
    pub betas: Vec<f32>,
    /// `pred_cam_t`: translation, camera frame, metres.
    pub pred_cam_t: [f32; 3],
    /// Focal length scaled to the frame, pixels.
    pub focal_length: f32,
    /// The frame's (width, height), pixels.
    pub img_size: [f32; 2],
    /// WiLoR's hand box centre, pixels.
    pub box_center: [f32; 2],
    /// WiLoR's hand box side, pixels.
    pub box_size: f32,
    /// WiLoR's posed vertices [778 × 3].
    pub vertices: Vec<f32>,
}

/// Both sides of a `wilor_output.pkl` (either may be missing).
#[derive(Clone, Debug, PartialEq)]
pub struct WilorOutput {
    /// The right hand, if WiLoR found one.
    pub right: Option<WilorHand>,
    /// The left hand, if WiLoR found one.
    pub left: Option<WilorHand>,
}

impl WilorOutput {
    /// Reads `path`.
    pub fn load(path: &Path) -> Result<WilorOutput> {
        Self::from_pickle(&Pickle::open(path, &Allow::default())?)
    }

    /// From a parsed pickle; errors name the file, the side and the field.
    pub fn from_pickle(p: &Pickle) -> Result<WilorOutput> {
        if p.dict(p.root).is_none() {
            return Err(Error::format(
                p.source(),
                "wilor_output: the top level is not a dict of sides",
            ));
        }
        let side = |name: &str| -> Result<Option<WilorHand>> {
            match p.get(p.root, name) {
                None => Ok(None),
                Some(id) if matches!(p.node(id), crate::io::pickle::Node::None) => Ok(None),
                Some(id) => hand(p, id, name).map(Some),
            }
        };
        let out = WilorOutput {
            right: side("right")?,
            left: side("left")?,
        };
        if out.right.is_none() && out.left.is_none() {
            return Err(Error::format(
                p.source(),
                "wilor_output: neither `right` nor `left` is present",
            ));
        }
        Ok(out)
    }

    /// The hand of `side`.
    pub fn side(&self, side: Side) -> Option<&WilorHand> {
        match side {
            Side::Right => self.right.as_ref(),
            Side::Left => self.left.as_ref(),
        }
    }
}

fn hand(p: &Pickle, id: usize, side: &str) -> Result<WilorHand> {
    let bad = |m: String| Error::format(p.source(), format!("wilor_output `{side}`: {m}"));
    if p.dict(id).is_none() {
        return Err(bad("not a dict of arrays".into()));
    }
    let field = |key: &str, shape: &[usize]| -> Result<Vec<f32>> {
        let v = p.get(id, key).ok_or_else(|| bad(format!("no `{key}`")))?;
        let a = p.array(v, key)?;
        if a.shape != shape {
            return Err(bad(format!(
                "`{key}` has shape {:?}, expected {shape:?}",
                a.shape
            )));
        }
        let x = a.to_f32();
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(bad(format!("`{key}`[{i}] is not finite")));
        }
        Ok(x)
    };
    let arr = |v: Vec<f32>| -> [f32; 3] { [v[0], v[1], v[2]] };
    let rot: [f32; 9] = field("rot", &[3, 3])?
        .try_into()
        .map_err(|_| bad("`rot` is not 3 × 3".into()))?;
    check_rotation(&rot).map_err(|e| bad(format!("`rot`: {e}")))?;
    let f = field("focal_length", &[])?[0];
    let size = field("img_size", &[2])?;
    if !(f > 0.0 && size.iter().all(|&s| s >= 1.0)) {
        return Err(bad(format!(
            "focal_length {f} and img_size {size:?} must be positive"
        )));
    }
    let bc = field("box_center", &[2])?;
    Ok(WilorHand {
        rot,
        hand_pose: field("hand_params_original", &[45])?,
        betas: field("betas", &[10])?,
        pred_cam_t: arr(field("pred_cam_t", &[3])?),
        focal_length: f,
        img_size: [size[0], size[1]],
        box_center: [bc[0], bc[1]],
        box_size: field("box_size", &[])?[0],
        vertices: field("vertices", &[crate::hand::model::NUM_VERTS, 3])?,
    })
}

impl WilorHand {
    /// MANO parameters as published EC-fit builds them for `side` (module docs).
    pub fn mano_params(&self, side: Side) -> ManoParams {
        let mut go = matrix_to_axis_angle(self.rot.map(|x| x as f64));
        if side == Side::Left {
            go[1] = -go[1];
            go[2] = -go[2];
        }
        ManoParams {
            global_orient: go.iter().map(|&x| x as f32).collect(),
            hand_pose: self.hand_pose.clone(),
            betas: self.betas.clone(),
            transl: self.pred_cam_t.to_vec(),
            flat_hand_mean: true,
        }
    }
}
