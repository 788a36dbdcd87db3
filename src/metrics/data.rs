//! What one sequence's predictions and ground truth hold, and the checks that they fit together.
//!
//! Everything is in the camera frame, in metres. Hands follow MANO: 778 vertices and 21 joints
//! in OpenPose order (wrist = joint 0). The object root is the centroid of its bottom part
//! (part id 2 for ARCTIC's two-part objects, every vertex for a one-part object).

use glam::Vec3;

use super::frames::{check_len, check_same_shape, Frames};
use crate::error::{Error, Result};

/// MANO vertex count.
pub const MANO_VERTS: usize = 778;
/// Hand keypoints per hand (OpenPose order, wrist = 0).
pub const HAND_JOINTS: usize = 21;
/// The part id of the bottom (root) part of an articulated object, as in ARCTIC.
pub const BOTTOM_PART: i64 = 2;

/// Which hand (the library's one `Side`).
pub use crate::hand::Side;

/// One hand over a sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct HandFrames {
    /// `[T, 778, 3]` MANO vertices, metres.
    pub verts: Frames,
    /// `[T, 21, 3]` keypoints, OpenPose order, wrist = 0, metres.
    pub joints: Frames,
}

impl HandFrames {
    /// The wrist (joint 0) of every frame, `[T]`, metres.
    pub fn wrists(&self) -> Vec<Vec3> {
        (0..self.joints.num_frames())
            .map(|t| self.joints.at(t, 0))
            .collect()
    }
}

/// A model's output for one sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// The right hand's predictions.
    pub right: HandFrames,
    /// The left hand's predictions.
    pub left: HandFrames,
    /// `[T, V, 3]` posed object vertices, metres, same vertex order as the ground truth.
    pub object: Frames,
    /// `[T]` articulation angle, radians (absent: AAE is not computed).
    pub radian: Option<Vec<f32>>,
    /// `[T]` predicted object class index (absent: Cls is not computed).
    pub class: Option<Vec<i64>>,
}

impl Prediction {
    /// The hand on `side`.
    pub fn hand(&self, side: Side) -> &HandFrames {
        match side {
            Side::Right => &self.right,
            Side::Left => &self.left,
        }
    }
}

/// The ground truth of one sequence.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    /// The right hand's ground truth.
    pub right: HandFrames,
    /// The left hand's ground truth.
    pub left: HandFrames,
    /// `[T, V, 3]` posed object vertices, metres.
    pub object: Frames,
    /// `[T]` articulation angle, radians (absent: AAE is NaN).
    pub radian: Option<Vec<f32>>,
    /// `[T]` object class index (absent: Cls is NaN).
    pub class: Option<Vec<i64>>,
    /// `[T]` frame (and object) validity: ARCTIC's `is_valid`.
    pub is_valid: Vec<bool>,
    /// `[T]` right hand present: ARCTIC's `right_valid` (used together with `is_valid`).
    pub right_valid: Vec<bool>,
    /// `[T]` left hand present: ARCTIC's `left_valid` (used together with `is_valid`).
    pub left_valid: Vec<bool>,
    /// `[V]` part id per object vertex (1 = top, 2 = bottom); absent: one part.
    pub part_ids: Option<Vec<i64>>,
    /// Object diameter, metres; absent: the largest vertex distance of the first valid frame.
    pub diameter: Option<f32>,
    /// Whether the object is rotationally symmetric (bottle, can): selects the symmetry-aware
    /// variants when the evaluation is asked to follow the ground truth's flag.
    pub symmetric: bool,
}

impl GroundTruth {
    /// Number of frames `T`.
    pub fn num_frames(&self) -> usize {
        self.object.num_frames()
    }

    /// The hand on `side`.
    pub fn hand(&self, side: Side) -> &HandFrames {
        match side {
            Side::Right => &self.right,
            Side::Left => &self.left,
        }
    }

    /// `[T]` hand validity as ARCTIC uses it: the hand's flag AND the frame's `is_valid`.
    pub fn hand_valid(&self, side: Side) -> Vec<bool> {
        let flag = match side {
            Side::Right => &self.right_valid,
            Side::Left => &self.left_valid,
        };
        flag.iter()
            .zip(&self.is_valid)
            .map(|(h, f)| *h && *f)
            .collect()
    }

    /// Indices of the vertices whose centroid is the object root: part 2 when any vertex has
    /// part id 2, otherwise every vertex.
    pub fn root_indices(&self) -> Vec<usize> {
        let n = self.object.num_points();
        match &self.part_ids {
            Some(ids) if ids.contains(&BOTTOM_PART) => (0..n)
                .filter(|&i| ids.get(i) == Some(&BOTTOM_PART))
                .collect(),
            _ => (0..n).collect(),
        }
    }

    /// The object diameter in metres: the stored one, else the largest distance between two
    /// vertices of the first valid frame (NaN when no frame is valid).
    pub fn diameter_m(&self) -> f32 {
        if let Some(d) = self.diameter {
            return d;
        }
        match (0..self.num_frames()).find(|&t| self.is_valid.get(t) == Some(&true)) {
            Some(t) => super::pose::point_set_diameter(self.object.frame(t)),
            None => f32::NAN,
        }
    }

    /// Checks every shape against `T = object frames` and `V = object points`.
    pub fn validate(&self) -> Result<()> {
        let t = self.num_frames();
        check_hand("ground truth right hand", &self.right, t)?;
        check_hand("ground truth left hand", &self.left, t)?;
        check_len("is_valid", self.is_valid.len(), t)?;
        check_len("right_valid", self.right_valid.len(), t)?;
        check_len("left_valid", self.left_valid.len(), t)?;
        if let Some(r) = &self.radian {
            check_len("ground truth object.radian", r.len(), t)?;
        }
        if let Some(c) = &self.class {
            check_len("ground truth object.class", c.len(), t)?;
        }
        if let Some(p) = &self.part_ids {
            check_len("object.parts_ids", p.len(), self.object.num_points())?;
        }
        if let Some(d) = self.diameter {
            if !(d.is_finite() && d > 0.0) {
                return Err(Error::Invalid(format!(
                    "object.diameter must be a positive number of metres, got {d}"
                )));
            }
        }
        Ok(())
    }
}

fn check_hand(what: &str, hand: &HandFrames, frames: usize) -> Result<()> {
    if hand.verts.num_frames() != frames || hand.joints.num_frames() != frames {
        return Err(Error::shape(
            what.to_string(),
            format!("{frames} frames (as object.v.cam)"),
            format!(
                "{} vertex frames and {} joint frames",
                hand.verts.num_frames(),
                hand.joints.num_frames()
            ),
        ));
    }
    if hand.joints.num_points() != HAND_JOINTS {
        return Err(Error::shape(
            format!("{what} joints"),
            format!("[T, {HAND_JOINTS}, 3]"),
            format!("[T, {}, 3]", hand.joints.num_points()),
        ));
    }
    Ok(())
}

/// Checks that a prediction fits its ground truth: same frames, same vertex counts, same
/// optional fields present where a metric needs them to be comparable.
pub fn check_pair(pred: &Prediction, gt: &GroundTruth) -> Result<()> {
    gt.validate()?;
    let t = gt.num_frames();
    check_hand("predicted right hand", &pred.right, t)?;
    check_hand("predicted left hand", &pred.left, t)?;
    check_same_shape(
        "predicted mano.v3d.cam.r",
        &pred.right.verts,
        &gt.right.verts,
    )?;
    check_same_shape("predicted mano.v3d.cam.l", &pred.left.verts, &gt.left.verts)?;
    check_same_shape("predicted object.v.cam", &pred.object, &gt.object)?;
    if let Some(r) = &pred.radian {
        check_len("predicted object.radian", r.len(), t)?;
    }
    if let Some(c) = &pred.class {
        check_len("predicted object.class", c.len(), t)?;
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A small ground truth: `t` frames, hands of `hv` vertices, an object of `ov` vertices,
    /// every point at the origin, everything valid.
    pub(crate) fn blank_gt(t: usize, hv: usize, ov: usize) -> GroundTruth {
        let hand = HandFrames {
            verts: Frames::from_fn(t, hv, |_, _| Vec3::ZERO),
            joints: Frames::from_fn(t, HAND_JOINTS, |_, _| Vec3::ZERO),
        };
        GroundTruth {
            right: hand.clone(),
            left: hand,
            object: Frames::from_fn(t, ov, |_, _| Vec3::ZERO),
            radian: None,
            class: None,
            is_valid: vec![true; t],
            right_valid: vec![true; t],
            left_valid: vec![true; t],
            part_ids: None,
            diameter: Some(1.0),
            symmetric: false,
        }
    }

    pub(crate) fn pred_from(gt: &GroundTruth) -> Prediction {
        Prediction {
            right: gt.right.clone(),
            left: gt.left.clone(),
            object: gt.object.clone(),
            radian: gt.radian.clone(),
            class: gt.class.clone(),
        }
    }

    #[test]
    fn hand_valid_needs_both_flags() {
        let mut gt = blank_gt(3, 2, 2);
        gt.is_valid = vec![true, false, true];
        gt.left_valid = vec![true, true, false];
        assert_eq!(gt.hand_valid(Side::Left), vec![true, false, false]);
        assert_eq!(gt.hand_valid(Side::Right), vec![true, false, true]);
    }

    #[test]
    fn root_indices_bottom_part_or_all() {
        let mut gt = blank_gt(1, 1, 4);
        assert_eq!(gt.root_indices(), vec![0, 1, 2, 3]);
        gt.part_ids = Some(vec![1, 2, 1, 2]);
        assert_eq!(gt.root_indices(), vec![1, 3]);
        gt.part_ids = Some(vec![1, 1, 1, 1]);
        assert_eq!(gt.root_indices(), vec![0, 1, 2, 3]);
    }

    #[test]
    fn check_pair_names_the_mismatch() {
        let gt = blank_gt(4, 3, 5);
        let mut pred = pred_from(&gt);
        assert!(check_pair(&pred, &gt).is_ok());
        pred.object = Frames::from_fn(4, 6, |_, _| Vec3::ZERO);
        let e = check_pair(&pred, &gt).unwrap_err().to_string();
        assert!(e.contains("object.v.cam"), "{e}");
        let mut pred = pred_from(&gt);
        pred.radian = Some(vec![0.0; 3]);
        let e = check_pair(&pred, &gt).unwrap_err().to_string();
        assert!(e.contains("object.radian"), "{e}");
        let mut bad = blank_gt(4, 3, 5);
        bad.left_valid.pop();
        assert!(bad
            .validate()
            .unwrap_err()
            .to_string()
            .contains("left_valid"));
    }

    #[test]
    fn diameter_falls_back_to_first_valid_frame() {
        let mut gt = blank_gt(2, 1, 3);
        gt.diameter = None;
        gt.is_valid = vec![false, true];
        gt.object = Frames::from_fn(2, 3, |t, i| {
            if t == 0 {
                Vec3::splat(100.0 * i as f32)
            } else {
                Vec3::new(i as f32 * 0.1, 0.0, 0.0)
            }
        });
        assert!((gt.diameter_m() - 0.2).abs() < 1e-6);
        gt.is_valid = vec![false, false];
        assert!(gt.diameter_m().is_nan());
    }
}
