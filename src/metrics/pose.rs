//! Per-frame pose metrics: MPJPE, MRRPE, success rate, AAE, classification, pose L2.
//!
//! Definitions follow ARCTIC's `src/utils/eval_modules.py` (`eval_mpjpe_ra`, `eval_mrrpe`,
//! `eval_v2v_success`, `eval_degree`) and `common/metrics.py`. Every function returns one value
//! per frame, NaN where the frame is not valid; lengths are in metres (the caller converts).

use glam::Vec3;

use super::frames::{check_len, check_same_shape, Frames};
use crate::error::{Error, Result};

/// Root-aligned MPJPE of one hand, `[T]`, metres: the mean over joints of
/// `|(p_j - p_0) - (g_j - g_0)|` with joint 0 the wrist. NaN where `valid[t]` is false.
///
/// `pred`, `gt`: `[T, 21, 3]` metres; `valid`: `[T]`.
pub fn mpjpe_root_aligned(pred: &Frames, gt: &Frames, valid: &[bool]) -> Result<Vec<f64>> {
    check_same_shape("predicted joints", pred, gt)?;
    check_len("hand validity", valid.len(), gt.num_frames())?;
    if gt.num_points() == 0 {
        return Err(Error::Invalid("MPJPE needs at least one joint".into()));
    }
    Ok((0..gt.num_frames())
        .map(|t| {
            if !valid[t] {
                return f64::NAN;
            }
            let (p, g) = (pred.frame(t), gt.frame(t));
            let sum: f64 = p
                .iter()
                .zip(g)
                .map(|(pj, gj)| (*pj - p[0] - (*gj - g[0])).length() as f64)
                .sum();
            sum / p.len() as f64
        })
        .collect())
}

/// MRRPE, `[T]`, metres: the error of the relative vector `to - from`,
/// `|(pred_to - pred_from) - (gt_to - gt_from)|`. NaN where `valid[t]` is false.
///
/// ARCTIC: MRRPE_rl has `from` = right wrist, `to` = left wrist, valid where both hands are;
/// MRRPE_ro has `from` = right wrist, `to` = object root, valid where the right hand is.
pub fn mrrpe(
    pred_from: &[Vec3],
    pred_to: &[Vec3],
    gt_from: &[Vec3],
    gt_to: &[Vec3],
    valid: &[bool],
) -> Result<Vec<f64>> {
    let t = valid.len();
    check_len("MRRPE predicted start points", pred_from.len(), t)?;
    check_len("MRRPE predicted end points", pred_to.len(), t)?;
    check_len("MRRPE ground-truth start points", gt_from.len(), t)?;
    check_len("MRRPE ground-truth end points", gt_to.len(), t)?;
    Ok((0..t)
        .map(|i| {
            if !valid[i] {
                return f64::NAN;
            }
            ((pred_to[i] - pred_from[i]) - (gt_to[i] - gt_from[i])).length() as f64
        })
        .collect())
}

/// The object root of every frame, `[T]`, metres: the centroid of the vertices `root_idx`
/// (ARCTIC: the bottom part, part id 2). NaN when `root_idx` is empty.
pub fn object_roots(object: &Frames, root_idx: &[usize]) -> Result<Vec<Vec3>> {
    if let Some(&bad) = root_idx.iter().find(|&&i| i >= object.num_points()) {
        return Err(Error::Invalid(format!(
            "object root vertex {bad} is out of range for {} object vertices",
            object.num_points()
        )));
    }
    Ok((0..object.num_frames())
        .map(|t| {
            if root_idx.is_empty() {
                return Vec3::NAN;
            }
            let f = object.frame(t);
            let sum = root_idx
                .iter()
                .fold(glam::DVec3::ZERO, |s, &i| s + f[i].as_dvec3());
            (sum / root_idx.len() as f64).as_vec3()
        })
        .collect())
}

/// Success rate of the object, one `[T]` series per alpha, as a fraction in `[0, 1]`:
/// both vertex sets are made relative to their own root, and the fraction of vertices whose
/// error is strictly below `alpha * diameter` is taken. NaN where `valid[t]` is false.
///
/// `pred`, `gt`: `[T, V, 3]`; `pred_root`, `gt_root`: `[T]`; `diameter` metres.
pub fn success_rates(
    pred: &Frames,
    gt: &Frames,
    pred_root: &[Vec3],
    gt_root: &[Vec3],
    diameter: f32,
    alphas: &[f64],
    valid: &[bool],
) -> Result<Vec<Vec<f64>>> {
    check_same_shape("predicted object.v.cam", pred, gt)?;
    let t = gt.num_frames();
    check_len("object validity", valid.len(), t)?;
    check_len("predicted object roots", pred_root.len(), t)?;
    check_len("ground-truth object roots", gt_root.len(), t)?;
    let mut out = vec![vec![f64::NAN; t]; alphas.len()];
    let mut errors = Vec::with_capacity(gt.num_points());
    for f in 0..t {
        if !valid[f] {
            continue;
        }
        errors.clear();
        errors.extend(
            pred.frame(f)
                .iter()
                .zip(gt.frame(f))
                .map(|(p, g)| ((*p - pred_root[f]) - (*g - gt_root[f])).length()),
        );
        for (series, &alpha) in out.iter_mut().zip(alphas) {
            series[f] = fraction_below(&errors, alpha as f32 * diameter);
        }
    }
    Ok(out)
}

/// Fraction of `errors` strictly below `threshold` (NaN for an empty set).
pub(crate) fn fraction_below(errors: &[f32], threshold: f32) -> f64 {
    if errors.is_empty() {
        return f64::NAN;
    }
    errors.iter().filter(|e| **e < threshold).count() as f64 / errors.len() as f64
}

/// Articulation error, `[T]`, degrees: `|pred - gt|` after converting radians to degrees
/// (no wrapping, as ARCTIC). NaN where `valid[t]` is false.
pub fn articulation_error_deg(pred: &[f32], gt: &[f32], valid: &[bool]) -> Result<Vec<f64>> {
    check_len("predicted object.radian", pred.len(), valid.len())?;
    check_len("ground-truth object.radian", gt.len(), valid.len())?;
    Ok((0..valid.len())
        .map(|i| {
            if valid[i] {
                (pred[i] as f64 - gt[i] as f64).abs().to_degrees()
            } else {
                f64::NAN
            }
        })
        .collect())
}

/// Classification correctness, `[T]`: 1 where the predicted class equals the true class,
/// 0 where it does not, NaN where `valid[t]` is false. Its NaN-mean is the accuracy.
pub fn class_correct(pred: &[i64], gt: &[i64], valid: &[bool]) -> Result<Vec<f64>> {
    check_len("predicted object.class", pred.len(), valid.len())?;
    check_len("ground-truth object.class", gt.len(), valid.len())?;
    Ok((0..valid.len())
        .map(|i| {
            if !valid[i] {
                f64::NAN
            } else {
                f64::from(u8::from(pred[i] == gt[i]))
            }
        })
        .collect())
}

/// Mean vertex error without any alignment, `[T]`, metres: the mean over vertices of
/// `|p_i - g_i|` (the supplementary's "Pose L2 error" of the posed object).
pub fn vertex_l2(pred: &Frames, gt: &Frames, valid: &[bool]) -> Result<Vec<f64>> {
    check_same_shape("predicted vertices", pred, gt)?;
    check_len("validity", valid.len(), gt.num_frames())?;
    Ok((0..gt.num_frames())
        .map(|t| {
            if !valid[t] || gt.num_points() == 0 {
                return f64::NAN;
            }
            let s: f64 = pred
                .frame(t)
                .iter()
                .zip(gt.frame(t))
                .map(|(p, g)| (*p - *g).length() as f64)
                .sum();
            s / gt.num_points() as f64
        })
        .collect())
}

/// The largest distance between two points of `points` (exact, quadratic), metres.
pub fn point_set_diameter(points: &[Vec3]) -> f32 {
    let mut best = 0.0f32;
    for (i, a) in points.iter().enumerate() {
        for b in &points[i + 1..] {
            best = best.max(a.distance_squared(*b));
        }
    }
    best.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hand_joints(t: usize, shift: Vec3) -> Frames {
        Frames::from_fn(t, 21, |f, j| {
            Vec3::new(j as f32 * 0.01, (j % 4) as f32 * 0.005, f as f32 * 0.002) + shift
        })
    }

    #[test]
    fn mpjpe_zero_for_a_translated_copy() {
        let gt = hand_joints(3, Vec3::ZERO);
        let pred = hand_joints(3, Vec3::new(0.3, -0.2, 0.1));
        let e = mpjpe_root_aligned(&pred, &gt, &[true; 3]).unwrap();
        assert!(e.iter().all(|v| v.abs() < 1e-6), "{e:?}");
    }

    #[test]
    fn mpjpe_one_joint_off_by_21mm_gives_1mm() {
        let gt = hand_joints(2, Vec3::ZERO);
        let mut pts = gt.as_slice().to_vec();
        pts[21 + 7] += Vec3::new(0.0, 0.021, 0.0); // frame 1, joint 7
        let pred = Frames::new("p", 2, 21, pts).unwrap();
        let e = mpjpe_root_aligned(&pred, &gt, &[true, true]).unwrap();
        assert!(e[0].abs() < 1e-7);
        assert!((e[1] - 0.001).abs() < 1e-6, "{}", e[1]);
        // Moving the wrist moves every root-aligned joint: 20 joints off by 21 mm.
        let mut pts = gt.as_slice().to_vec();
        pts[0] += Vec3::new(0.021, 0.0, 0.0);
        let pred = Frames::new("p", 2, 21, pts).unwrap();
        let e = mpjpe_root_aligned(&pred, &gt, &[true, false]).unwrap();
        assert!((e[0] - 0.020).abs() < 1e-6, "{}", e[0]);
        assert!(e[1].is_nan(), "invalid frame");
    }

    #[test]
    fn mrrpe_relative_vector_error() {
        let r = vec![Vec3::ZERO, Vec3::ONE];
        let l = vec![Vec3::X, Vec3::ONE + Vec3::X];
        // Both hands translated together: the relative vector is unchanged.
        let pr: Vec<Vec3> = r.iter().map(|v| *v + Vec3::splat(0.5)).collect();
        let pl: Vec<Vec3> = l.iter().map(|v| *v + Vec3::splat(0.5)).collect();
        let e = mrrpe(&pr, &pl, &r, &l, &[true, true]).unwrap();
        assert!(e.iter().all(|v| v.abs() < 1e-6));
        // Right wrist off by 10 mm: 10 mm.
        let pr: Vec<Vec3> = r.iter().map(|v| *v + Vec3::new(0.0, 0.0, 0.01)).collect();
        let e = mrrpe(&pr, &l, &r, &l, &[true, false]).unwrap();
        assert!((e[0] - 0.01).abs() < 1e-6);
        assert!(e[1].is_nan());
        assert!(mrrpe(&pr, &l, &r, &l, &[true]).is_err());
    }

    #[test]
    fn object_root_is_bottom_centroid() {
        let obj = Frames::from_fn(1, 4, |_, i| Vec3::new(i as f32, 0.0, 0.0));
        assert_eq!(
            object_roots(&obj, &[1, 3]).unwrap()[0],
            Vec3::new(2.0, 0.0, 0.0)
        );
        assert!(object_roots(&obj, &[]).unwrap()[0].is_nan());
        assert!(object_roots(&obj, &[4]).is_err());
    }

    #[test]
    fn success_rate_translated_copy_and_known_fractions() {
        let gt = Frames::from_fn(2, 4, |_, i| Vec3::new(i as f32 * 0.1, 0.0, 0.0));
        let roots = object_roots(&gt, &[0, 1, 2, 3]).unwrap();
        // A translated copy: every vertex succeeds.
        let shifted = gt.relative_to("p", &[Vec3::splat(-1.0); 2]).unwrap();
        let sroots = object_roots(&shifted, &[0, 1, 2, 3]).unwrap();
        let sr = success_rates(
            &shifted,
            &gt,
            &sroots,
            &roots,
            0.3,
            &[0.05, 0.1],
            &[true, false],
        )
        .unwrap();
        assert_eq!(sr[0][0], 1.0);
        assert!(sr[0][1].is_nan() && sr[1][1].is_nan());
        // Two vertices off by 4 % of the diameter, two by 6 %, roots kept fixed (given as gt's):
        // SR@0.05 = 50 %, SR@0.1 = 100 %.
        let d = 0.3f32;
        let pred = Frames::from_fn(2, 4, |t, i| {
            let off = if i < 2 { 0.04 * d } else { 0.06 * d };
            gt.at(t, i) + Vec3::new(0.0, off, 0.0)
        });
        let sr = success_rates(&pred, &gt, &roots, &roots, d, &[0.05, 0.1], &[true, true]).unwrap();
        assert_eq!(sr[0], vec![0.5, 0.5]);
        assert_eq!(sr[1], vec![1.0, 1.0]);
    }

    #[test]
    fn success_needs_an_error_strictly_below_the_threshold() {
        // Diameter 1 m, alpha 1/16: the threshold 0.0625 m and the errors are exact in f32.
        let gt = Frames::from_fn(1, 2, |_, _| Vec3::ZERO);
        let pred = Frames::from_fn(1, 2, |_, i| Vec3::new(0.0625 - 0.01 * i as f32, 0.0, 0.0));
        let zero = [Vec3::ZERO];
        let sr = success_rates(&pred, &gt, &zero, &zero, 1.0, &[0.0625], &[true]).unwrap();
        assert_eq!(
            sr[0][0], 0.5,
            "an error equal to the threshold is not a success"
        );
    }

    #[test]
    fn aae_and_class() {
        let e = articulation_error_deg(&[0.1, 1.0], &[0.0, 0.0], &[true, false]).unwrap();
        assert!((e[0] - 0.1f64.to_degrees()).abs() < 1e-5);
        assert!(e[1].is_nan());
        let c = class_correct(&[1, 2, 3], &[1, 5, 3], &[true, true, false]).unwrap();
        assert_eq!(&c[..2], &[1.0, 0.0]);
        assert!(c[2].is_nan());
        assert!(class_correct(&[1], &[1, 2], &[true, true]).is_err());
    }

    #[test]
    fn vertex_l2_and_diameter() {
        let gt = Frames::from_fn(1, 3, |_, i| Vec3::new(i as f32, 0.0, 0.0));
        let pred = gt.relative_to("p", &[Vec3::new(0.0, 0.0, -0.002)]).unwrap();
        assert!((vertex_l2(&pred, &gt, &[true]).unwrap()[0] - 0.002).abs() < 1e-7);
        assert_eq!(point_set_diameter(gt.as_slice()), 2.0);
        assert_eq!(point_set_diameter(&[]), 0.0);
    }
}
