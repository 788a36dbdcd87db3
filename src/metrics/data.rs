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

/// Largest coordinate (absolute, metres) a point entering a metric may have: larger values
/// are not metres (or are corrupt), and their squared distances overflow.
pub const MAX_COORDINATE_M: f32 = 1e4;

/// A value that enters a metric but is NaN, infinite or implausibly large.
#[derive(Clone, Debug, PartialEq)]
pub struct BadValue {
    /// In the prediction (else in the ground truth).
    pub in_prediction: bool,
    /// The tensor, by its file name (see `format::names`).
    pub tensor: &'static str,
    /// The frame (0-based) that holds it.
    pub frame: usize,
    /// The point within the frame (`None` for per-frame values such as `object.radian`).
    pub point: Option<usize>,
    /// The offending value.
    pub value: f32,
    /// Why the frame enters a metric (which flags are set).
    pub because: &'static str,
}

impl std::fmt::Display for BadValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = if self.in_prediction {
            "predicted"
        } else {
            "ground-truth"
        };
        let at = match self.point {
            Some(i) => format!("frame {}, point {i}", self.frame),
            None => format!("frame {}", self.frame),
        };
        let kind = if self.value.is_finite() {
            format!(
                "the implausible value {} (over {MAX_COORDINATE_M} m: not metres?)",
                self.value
            )
        } else {
            format!("{}", self.value)
        };
        write!(
            f,
            "{what} tensor `{}` holds {kind} at {at} (the first such value), in a frame that \
             enters the metrics ({}); NaN and infinities are only allowed in frames whose \
             flags are 0, and would otherwise silently drop out of the means",
            self.tensor, self.because
        )
    }
}

/// Checks that every value entering a metric is finite (and points within
/// [`MAX_COORDINATE_M`]): the object and `object.radian` in frames with `is_valid`, each hand
/// where its flag and `is_valid` are set, in both files. Values in other frames are never
/// used and may be anything (the format lets users fill them with NaN). Shapes must have
/// been checked ([`check_pair`]); frames past a tensor's end are skipped.
pub fn check_finite(pred: &Prediction, gt: &GroundTruth) -> std::result::Result<(), BadValue> {
    use super::format::names;
    let (rv, lv) = (gt.hand_valid(Side::Right), gt.hand_valid(Side::Left));
    const OBJECT: &str = "is_valid set";
    const RIGHT: &str = "right_valid and is_valid set";
    const LEFT: &str = "left_valid and is_valid set";
    let checks: [(bool, &'static str, &Frames, &[bool], &'static str); 10] = [
        (false, names::OBJECT_VERTS, &gt.object, &gt.is_valid, OBJECT),
        (
            true,
            names::OBJECT_VERTS,
            &pred.object,
            &gt.is_valid,
            OBJECT,
        ),
        (false, names::RIGHT_VERTS, &gt.right.verts, &rv, RIGHT),
        (false, names::RIGHT_JOINTS, &gt.right.joints, &rv, RIGHT),
        (true, names::RIGHT_VERTS, &pred.right.verts, &rv, RIGHT),
        (true, names::RIGHT_JOINTS, &pred.right.joints, &rv, RIGHT),
        (false, names::LEFT_VERTS, &gt.left.verts, &lv, LEFT),
        (false, names::LEFT_JOINTS, &gt.left.joints, &lv, LEFT),
        (true, names::LEFT_VERTS, &pred.left.verts, &lv, LEFT),
        (true, names::LEFT_JOINTS, &pred.left.joints, &lv, LEFT),
    ];
    for (in_prediction, tensor, frames, used, because) in checks {
        for (t, _) in used.iter().enumerate().filter(|(_, u)| **u) {
            let Some(points) = frames.get_frame(t) else {
                continue;
            };
            let bad = points.iter().enumerate().find_map(|(i, p)| {
                p.to_array()
                    .into_iter()
                    .find(|x| !x.is_finite() || x.abs() > MAX_COORDINATE_M)
                    .map(|x| (i, x))
            });
            if let Some((i, value)) = bad {
                return Err(BadValue {
                    in_prediction,
                    tensor,
                    frame: t,
                    point: Some(i),
                    value,
                    because,
                });
            }
        }
    }
    for (in_prediction, radian) in [(false, &gt.radian), (true, &pred.radian)] {
        let Some(r) = radian else { continue };
        for (t, _) in gt.is_valid.iter().enumerate().filter(|(_, u)| **u) {
            if let Some(&value) = r.get(t).filter(|x| !x.is_finite()) {
                return Err(BadValue {
                    in_prediction,
                    tensor: names::RADIAN,
                    frame: t,
                    point: None,
                    value,
                    because: OBJECT,
                });
            }
        }
    }
    Ok(())
}

/// Checks that a prediction fits its ground truth: same frames, same vertex counts, same
/// optional fields present where a metric needs them to be comparable, and every value that
/// enters a metric finite ([`check_finite`]).
pub fn check_pair(pred: &Prediction, gt: &GroundTruth) -> Result<()> {
    check_shapes(pred, gt)?;
    check_finite(pred, gt).map_err(|b| Error::Invalid(b.to_string()))
}

/// The shape part of [`check_pair`].
pub fn check_shapes(pred: &Prediction, gt: &GroundTruth) -> Result<()> {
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
    fn non_finite_values_entering_a_metric_are_errors_naming_tensor_and_frame() {
        let mut gt = blank_gt(4, 3, 5);
        gt.right_valid = vec![true, true, false, true];
        gt.is_valid = vec![true, true, true, false];
        let pred = pred_from(&gt);
        assert!(check_pair(&pred, &gt).is_ok());
        // All-NaN right-hand vertices used to drop out of the means (a better CDev!).
        let mut p = pred.clone();
        p.right.verts = Frames::from_fn(4, 3, |_, _| Vec3::NAN);
        let e = check_pair(&p, &gt).unwrap_err().to_string();
        assert!(
            e.contains("predicted")
                && e.contains("mano.v3d.cam.r")
                && e.contains("frame 0, point 0"),
            "{e}"
        );
        // Only in frames the flags leave out, they are allowed (the format says so).
        let mut p = pred.clone();
        p.right.verts = Frames::from_fn(4, 3, |t, _| if t >= 2 { Vec3::NAN } else { Vec3::ZERO });
        assert!(check_pair(&p, &gt).is_ok());
        let mut g = gt.clone();
        g.object = Frames::from_fn(4, 5, |t, i| {
            if (t, i) == (2, 4) {
                Vec3::new(0.0, f32::INFINITY, 0.0)
            } else {
                Vec3::ZERO
            }
        });
        let e = check_pair(&pred, &g).unwrap_err().to_string();
        assert!(
            e.contains("ground-truth")
                && e.contains("object.v.cam")
                && e.contains("frame 2, point 4")
                && e.contains("inf"),
            "{e}"
        );
        let mut g = gt.clone();
        g.left.joints = Frames::from_fn(4, HAND_JOINTS, |t, i| {
            if (t, i) == (1, 20) {
                Vec3::splat(3.4e38)
            } else {
                Vec3::ZERO
            }
        });
        let e = check_pair(&pred, &g).unwrap_err().to_string();
        assert!(
            e.contains("mano.j3d.cam.l") && e.contains("implausible"),
            "{e}"
        );
        let mut p = pred.clone();
        p.radian = Some(vec![0.0, f32::NAN, 0.0, f32::NAN]);
        let mut g = gt.clone();
        g.radian = Some(vec![0.0; 4]);
        let e = check_pair(&p, &g).unwrap_err().to_string();
        assert!(e.contains("object.radian") && e.contains("frame 1"), "{e}");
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
