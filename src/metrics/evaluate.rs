//! One sequence in, every metric's series out (report units), as ARCTIC's
//! `scripts_method/evaluate_metrics.py` runs `aae`, `mpjpe.ra`, `mrrpe`, `success_rate`,
//! `cdev`, `mdev`, `acc_err_pose` on each sequence — plus HOPformer's SR@0.1, Cls, the pose L2
//! error and the symmetry-aware variants.

use serde::Serialize;

use super::accel::{accel_error, FPS};
use super::aggregate::{keys, nanmean_pairwise, SequenceMetrics};
use super::contact::{cdev, ContactField, CONTACT_THRESHOLD_M};
use super::data::{check_pair, GroundTruth, Prediction, Side};
use super::mdev::{find_windows, mdev, MdevMode, MIN_WINDOW_FRAMES};
use super::pose::{
    articulation_error_deg, class_correct, mpjpe_root_aligned, mrrpe, object_roots, success_rates,
    vertex_l2,
};
use super::symmetric::{
    accel_error_symmetric, cdev_symmetric, mdev_symmetric, success_rates_symmetric,
};
use crate::error::Result;

/// Which sequences get the symmetry-aware variants (in the `…/symaware` series).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum SymmetryMode {
    /// Those whose ground truth says `object.symmetric = 1`.
    FromGroundTruth,
    /// Every sequence.
    Always,
    /// None: the `…/symaware` series equal the standard ones.
    Never,
}

/// Evaluation parameters; `Default` is ARCTIC's protocol.
#[derive(Clone, Debug, Serialize)]
pub struct EvalConfig {
    /// Frames per second for ACC (30).
    pub fps: f64,
    /// Contact threshold, metres (3 mm), for CDev and MDev.
    pub contact_threshold_m: f32,
    /// Minimum MDev window length in frames (15).
    pub min_window_frames: usize,
    /// MDev window search (ARCTIC's, or the corrected one).
    pub mdev_mode: MdevMode,
    /// Which sequences get the symmetry-aware variants.
    pub symmetry: SymmetryMode,
    /// Predicted object vertices in the symmetry-aware MDev patch.
    pub mdev_patch_size: usize,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            fps: FPS,
            contact_threshold_m: CONTACT_THRESHOLD_M,
            min_window_frames: MIN_WINDOW_FRAMES,
            mdev_mode: MdevMode::Arctic,
            symmetry: SymmetryMode::FromGroundTruth,
            mdev_patch_size: 5,
        }
    }
}

/// The success-rate thresholds, as fractions of the diameter, and their keys.
const SR_ALPHAS: [(f64, &str); 2] = [(0.05, keys::SR_05), (0.10, keys::SR_10)];

/// Computes every metric of one sequence. Lengths come out in mm, SR and Cls in %, AAE in
/// degrees, ACC in m/s². Series with nothing to compare (no articulation, no class) are NaN.
pub fn evaluate_sequence(
    name: &str,
    pred: &Prediction,
    gt: &GroundTruth,
    cfg: &EvalConfig,
) -> Result<SequenceMetrics> {
    check_pair(pred, gt)?;
    let t = gt.num_frames();
    let mut m = SequenceMetrics {
        name: name.to_string(),
        num_frames: t,
        ..Default::default()
    };
    let valid = &gt.is_valid;
    let (rv, lv) = (gt.hand_valid(Side::Right), gt.hand_valid(Side::Left));
    let both: Vec<bool> = rv.iter().zip(&lv).map(|(r, l)| *r && *l).collect();

    // Hands: MPJPE.
    let mpjpe_r = mpjpe_root_aligned(&pred.right.joints, &gt.right.joints, &rv)?;
    let mpjpe_l = mpjpe_root_aligned(&pred.left.joints, &gt.left.joints, &lv)?;
    m.insert_scaled(keys::MPJPE, &nanmean_pairwise(&mpjpe_r, &mpjpe_l), 1e3);

    // Relative roots: MRRPE.
    let (pw_r, pw_l, gw_r, gw_l) = (
        pred.right.wrists(),
        pred.left.wrists(),
        gt.right.wrists(),
        gt.left.wrists(),
    );
    let root_idx = gt.root_indices();
    let pred_root = object_roots(&pred.object, &root_idx)?;
    let gt_root = object_roots(&gt.object, &root_idx)?;
    m.insert_scaled(
        keys::MRRPE_RL,
        &mrrpe(&pw_r, &pw_l, &gw_r, &gw_l, &both)?,
        1e3,
    );
    m.insert_scaled(
        keys::MRRPE_RO,
        &mrrpe(&pw_r, &pred_root, &gw_r, &gt_root, &rv)?,
        1e3,
    );
    m.insert_scaled(
        keys::MRRPE_LO,
        &mrrpe(&pw_l, &pred_root, &gw_l, &gt_root, &lv)?,
        1e3,
    );

    // Contact: CDev and MDev from the ground-truth contact fields.
    let fields = ContactField::compute_many(&[&gt.right.verts, &gt.left.verts], &gt.object)?;
    let thr = cfg.contact_threshold_m;
    let cdev_r = cdev(&pred.right.verts, &pred.object, &fields[0], &rv, thr)?;
    let cdev_l = cdev(&pred.left.verts, &pred.object, &fields[1], &lv, thr)?;
    m.insert_scaled(keys::CDEV, &nanmean_pairwise(&cdev_r, &cdev_l), 1e3);
    let find =
        |f: &ContactField| find_windows(f, &gt.object, thr, cfg.min_window_frames, cfg.mdev_mode);
    let (win_r, win_l) = (find(&fields[0])?, find(&fields[1])?);
    let mut mdev_h = mdev(&win_r, &pred.right.verts, &pred.object, &rv)?;
    mdev_h.extend(mdev(&win_l, &pred.left.verts, &pred.object, &lv)?);
    m.insert_scaled(keys::MDEV, &mdev_h, 1e3);

    // Motion: ACC.
    let acc_r = accel_error(
        &pred.right.verts,
        &gt.right.verts,
        &pw_r,
        &gw_r,
        &rv,
        cfg.fps,
    )?;
    let acc_l = accel_error(&pred.left.verts, &gt.left.verts, &pw_l, &gw_l, &lv, cfg.fps)?;
    m.insert_scaled(keys::ACC_H, &nanmean_pairwise(&acc_r, &acc_l), 1.0);
    let acc_o = accel_error(
        &pred.object,
        &gt.object,
        &pred_root,
        &gt_root,
        valid,
        cfg.fps,
    )?;
    m.insert_scaled(keys::ACC_O, &acc_o, 1.0);

    // Object: AAE, success rate, classification, pose L2.
    let aae = match (&pred.radian, &gt.radian) {
        (Some(p), Some(g)) => articulation_error_deg(p, g, valid)?,
        _ => vec![f64::NAN; t],
    };
    m.insert_scaled(keys::AAE, &aae, 1.0);
    let diameter = gt.diameter_m();
    let alphas: Vec<f64> = SR_ALPHAS.iter().map(|a| a.0).collect();
    let sr = success_rates(
        &pred.object,
        &gt.object,
        &pred_root,
        &gt_root,
        diameter,
        &alphas,
        valid,
    )?;
    for ((_, key), s) in SR_ALPHAS.iter().zip(&sr) {
        m.insert_scaled(key, s, 100.0);
    }
    let cls = match (&pred.class, &gt.class) {
        (Some(p), Some(g)) => class_correct(p, g, valid)?,
        _ => vec![f64::NAN; t],
    };
    m.insert_scaled(keys::CLS, &cls, 100.0);
    m.insert_scaled(
        keys::POSE_L2,
        &vertex_l2(&pred.object, &gt.object, valid)?,
        1e3,
    );

    // The symmetry-aware protocol.
    let symmetric = match cfg.symmetry {
        SymmetryMode::FromGroundTruth => gt.symmetric,
        SymmetryMode::Always => true,
        SymmetryMode::Never => false,
    };
    m.symmetric = symmetric;
    let sa = |k: &str| format!("{k}{}", keys::SYMMETRY_AWARE_SUFFIX);
    if symmetric {
        let c_r = cdev_symmetric(&pred.right.verts, &pred.object, &fields[0], &rv, thr)?;
        let c_l = cdev_symmetric(&pred.left.verts, &pred.object, &fields[1], &lv, thr)?;
        m.insert_scaled(&sa(keys::CDEV), &nanmean_pairwise(&c_r, &c_l), 1e3);
        let k = cfg.mdev_patch_size;
        let mut md = mdev_symmetric(&win_r, &pred.right.verts, &pred.object, &rv, k)?;
        md.extend(mdev_symmetric(
            &win_l,
            &pred.left.verts,
            &pred.object,
            &lv,
            k,
        )?);
        m.insert_scaled(&sa(keys::MDEV), &md, 1e3);
        let acc = accel_error_symmetric(
            &pred.object,
            &gt.object,
            &pred_root,
            &gt_root,
            valid,
            cfg.fps,
        )?;
        m.insert_scaled(&sa(keys::ACC_O), &acc, 1.0);
        let sr = success_rates_symmetric(
            &pred.object,
            &gt.object,
            &pred_root,
            &gt_root,
            diameter,
            &alphas,
            valid,
        )?;
        for ((_, key), s) in SR_ALPHAS.iter().zip(&sr) {
            m.insert_scaled(&sa(key), s, 100.0);
        }
    } else {
        for key in [
            keys::CDEV,
            keys::MDEV,
            keys::ACC_O,
            keys::SR_05,
            keys::SR_10,
        ] {
            let copy = m.series[key].clone();
            m.series.insert(sa(key), copy);
        }
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::super::data::tests::{blank_gt, pred_from};
    use super::super::frames::Frames;
    use super::*;
    use glam::Vec3;

    /// 40 frames; the object (a ring of 12 vertices) moves at constant velocity, the right hand
    /// rides on it with vertex 0 touching object vertex 0 (1 mm), the left hand is far away.
    fn scene() -> GroundTruth {
        let mut gt = blank_gt(40, 4, 12);
        let vel = |t: usize| Vec3::new(0.002 * t as f32, 0.0, 0.6);
        gt.object = Frames::from_fn(40, 12, |t, i| {
            let a = std::f32::consts::TAU * i as f32 / 12.0;
            vel(t) + Vec3::new(0.03 * a.cos(), 0.03 * a.sin(), 0.0)
        });
        let hand = |t: usize, off: Vec3| {
            Frames::from_fn(1, 4, move |_, v| {
                vel(t) + off + Vec3::new(0.031 + 0.02 * v as f32, 0.0, 0.0)
            })
        };
        let r: Vec<Vec3> = (0..40)
            .flat_map(|t| hand(t, Vec3::ZERO).as_slice().to_vec())
            .collect();
        gt.right.verts = Frames::new("r", 40, 4, r).unwrap();
        let far = Vec3::new(0.0, 0.3, 0.0);
        let l: Vec<Vec3> = (0..40)
            .flat_map(|t| hand(t, far).as_slice().to_vec())
            .collect();
        gt.left.verts = Frames::new("l", 40, 4, l).unwrap();
        gt.right.joints = Frames::from_fn(40, 21, |t, j| {
            vel(t) + Vec3::new(0.05 + 0.01 * j as f32, 0.0, 0.0)
        });
        gt.left.joints = Frames::from_fn(40, 21, |t, j| {
            vel(t) + far + Vec3::new(0.01 * j as f32, 0.0, 0.0)
        });
        gt.radian = Some(vec![0.2; 40]);
        gt.class = Some(vec![3; 40]);
        gt.diameter = Some(0.06);
        gt
    }

    #[test]
    fn perfect_prediction_scores_perfectly() {
        let gt = scene();
        let m = evaluate_sequence("s", &pred_from(&gt), &gt, &EvalConfig::default()).unwrap();
        let means = m.means();
        for k in [
            keys::MPJPE,
            keys::MRRPE_RL,
            keys::MRRPE_RO,
            keys::ACC_H,
            keys::ACC_O,
            keys::AAE,
            keys::POSE_L2,
        ] {
            assert!(means[k].abs() < 1e-2, "{k}: {}", means[k]);
        }
        assert!(
            (means[keys::CDEV] - 1.0).abs() < 1e-3,
            "GT contacts are 1 mm apart"
        );
        // Contact from frame 0 to the last frame: ARCTIC drops the open run (no window, NaN),
        // Corrected keeps it, and the exact prediction has no motion deviation.
        assert!(m.series[keys::MDEV].is_empty() && means[keys::MDEV].is_nan());
        let cfg = EvalConfig {
            mdev_mode: MdevMode::Corrected,
            ..Default::default()
        };
        let mc = evaluate_sequence("s", &pred_from(&gt), &gt, &cfg).unwrap();
        assert_eq!(mc.series[keys::MDEV].len(), 1);
        assert!(mc.series[keys::MDEV][0].abs() < 1e-3);
        assert_eq!(means[keys::SR_05], 100.0);
        assert_eq!(means[keys::CLS], 100.0);
        assert_eq!(
            m.series[keys::MDEV],
            m.series[&format!("{}/symaware", keys::MDEV)]
        );
    }

    #[test]
    fn absent_hand_and_missing_fields_give_nan() {
        let mut gt = scene();
        gt.left_valid = vec![false; 40];
        gt.radian = None;
        let mut pred = pred_from(&gt);
        pred.class = None;
        // Shift the predicted left hand: it must not matter, the hand is absent.
        pred.left.joints = pred.left.joints.relative_to("l", &[Vec3::ONE; 40]).unwrap();
        let m = evaluate_sequence("s", &pred, &gt, &EvalConfig::default())
            .unwrap()
            .means();
        assert!(m[keys::MRRPE_RL].is_nan());
        assert!(m[keys::MRRPE_LO].is_nan());
        assert!(
            m[keys::MRRPE_RO].abs() < 1e-3,
            "the right hand is still there"
        );
        assert!(m[keys::MPJPE].abs() < 1e-3);
        assert!(m[keys::AAE].is_nan() && m[keys::CLS].is_nan());
    }

    #[test]
    fn symmetric_sequence_uses_symmetric_variants() {
        let mut gt = scene();
        gt.symmetric = true;
        let mut pred = pred_from(&gt);
        // Relabel the ring by a third of a turn: a symmetry of the 12-vertex ring.
        let n = 12;
        pred.object = Frames::from_fn(40, n, |t, i| gt.object.at(t, (i + 4) % n));
        let m = evaluate_sequence("s", &pred, &gt, &EvalConfig::default())
            .unwrap()
            .means();
        assert!(m[keys::SR_05] < 1.0);
        assert!((m["success_rate/0.05/symaware"] - 100.0).abs() < 1e-9);
        assert!(m[keys::CDEV] > 10.0);
        assert!((m["cdev/ho/symaware"] - 1.0).abs() < 1e-3);
        assert!(m["acc/o/symaware"].abs() < 1e-2);
        let never = EvalConfig {
            symmetry: SymmetryMode::Never,
            ..Default::default()
        };
        let m = evaluate_sequence("s", &pred, &gt, &never).unwrap().means();
        assert_eq!(m[keys::SR_05], m["success_rate/0.05/symaware"]);
    }

    #[test]
    fn mismatched_prediction_is_an_error() {
        let gt = scene();
        let mut pred = pred_from(&gt);
        pred.object = Frames::from_fn(39, 12, |_, _| Vec3::ZERO);
        let e = evaluate_sequence("s", &pred, &gt, &EvalConfig::default()).unwrap_err();
        assert!(e.to_string().contains("object.v.cam"), "{e}");
    }
}
