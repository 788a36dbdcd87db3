//! Acceleration error (ACC_h, ACC_o), m/s².
//!
//! Follows ARCTIC's `src/utils/eval_modules.py` (`compute_error_accel`, `eval_acc_pose`):
//! vertices are made root-relative (hands: minus the wrist joint; object: minus the centroid of
//! the bottom part), accelerated with the central stencil `[1, -2, 1] / h²` (`h = 1 / fps`),
//! and the per-vertex L2 norm of `a_pred - a_gt` is averaged over vertices. The value of frame
//! `t` exists only where frames `t - 1`, `t`, `t + 1` are all valid; the first and last frames
//! are always NaN. The hand value is the NaN-mean of the two hands.

use glam::Vec3;

use super::frames::{check_len, check_same_shape, Frames};
use crate::error::{Error, Result};

/// ARCTIC's frame rate.
pub const FPS: f64 = 30.0;

/// `[T]`: whether frames `t - 1`, `t`, `t + 1` are all valid (false at both ends).
pub fn triplet_valid(valid: &[bool]) -> Vec<bool> {
    let n = valid.len();
    (0..n)
        .map(|t| t >= 1 && t + 1 < n && valid[t - 1] && valid[t] && valid[t + 1])
        .collect()
}

/// The second difference of point `i` around frame `t` (no division by h²).
pub(crate) fn second_difference(points: &Frames, t: usize, i: usize) -> Vec3 {
    points.at(t - 1, i) - 2.0 * points.at(t, i) + points.at(t + 1, i)
}

/// Acceleration error, `[T]`, m/s²: `mean_i |a_pred,i(t) - a_gt,i(t)|` on root-relative points.
///
/// `pred`, `gt`: `[T, N, 3]` metres; `pred_root`, `gt_root`: `[T]` metres (the wrist, or the
/// object root); `valid`: `[T]`; `fps`: frames per second (30).
pub fn accel_error(
    pred: &Frames,
    gt: &Frames,
    pred_root: &[Vec3],
    gt_root: &[Vec3],
    valid: &[bool],
    fps: f64,
) -> Result<Vec<f64>> {
    check_same_shape("predicted vertices for ACC", pred, gt)?;
    check_len("validity for ACC", valid.len(), gt.num_frames())?;
    check_fps(fps)?;
    let p = pred.relative_to("predicted roots for ACC", pred_root)?;
    let g = gt.relative_to("ground-truth roots for ACC", gt_root)?;
    let inv_h2 = fps * fps;
    let ok = triplet_valid(valid);
    Ok((0..gt.num_frames())
        .map(|t| {
            if !ok[t] || gt.num_points() == 0 {
                return f64::NAN;
            }
            let sum: f64 = (0..gt.num_points())
                .map(|i| {
                    (second_difference(&p, t, i) - second_difference(&g, t, i)).length() as f64
                })
                .sum();
            sum * inv_h2 / gt.num_points() as f64
        })
        .collect())
}

pub(crate) fn check_fps(fps: f64) -> Result<()> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(Error::Invalid(format!(
            "frame rate must be a positive number, got {fps}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zeros(t: usize) -> Vec<Vec3> {
        vec![Vec3::ZERO; t]
    }

    #[test]
    fn constant_velocity_has_zero_error() {
        // Prediction moves at 1 m/s, ground truth is still: both accelerations are zero.
        let gt = Frames::from_fn(10, 5, |_, i| Vec3::new(i as f32 * 0.01, 0.0, 0.0));
        let pred = Frames::from_fn(10, 5, |t, i| {
            Vec3::new(i as f32 * 0.01, t as f32 / 30.0, 0.0)
        });
        let e = accel_error(&pred, &gt, &zeros(10), &zeros(10), &[true; 10], FPS).unwrap();
        assert!(e[0].is_nan() && e[9].is_nan(), "ends are NaN");
        assert!(e[1..9].iter().all(|v| v.abs() < 1e-3), "{e:?}");
    }

    #[test]
    fn uniform_acceleration_is_recovered() {
        // x(t) = a/2 (t h)^2 with a = 2 m/s^2: the stencil gives exactly a.
        let h = 1.0 / 30.0;
        let gt = Frames::from_fn(8, 3, |_, _| Vec3::ZERO);
        let pred = Frames::from_fn(8, 3, |t, _| {
            Vec3::new(0.0, 0.0, (t as f64 * h).powi(2) as f32)
        });
        let e = accel_error(&pred, &gt, &zeros(8), &zeros(8), &[true; 8], FPS).unwrap();
        assert!(e[1..7].iter().all(|v| (v - 2.0).abs() < 1e-2), "{e:?}");
    }

    #[test]
    fn root_motion_is_removed() {
        // The whole prediction accelerates with its root: root-relative, nothing accelerates.
        let h = 1.0 / 30.0;
        let shift: Vec<Vec3> = (0..8)
            .map(|t| Vec3::new(5.0 * (t as f64 * h).powi(2) as f32, 0.0, 0.0))
            .collect();
        let gt = Frames::from_fn(8, 4, |_, i| Vec3::splat(i as f32 * 0.01));
        let pred = Frames::from_fn(8, 4, |t, i| Vec3::splat(i as f32 * 0.01) + shift[t]);
        let e = accel_error(&pred, &gt, &shift, &zeros(8), &[true; 8], FPS).unwrap();
        assert!(e[1..7].iter().all(|v| v.abs() < 1e-2), "{e:?}");
        let e = accel_error(&pred, &gt, &zeros(8), &zeros(8), &[true; 8], FPS).unwrap();
        assert!(e[1..7].iter().all(|v| (v - 10.0).abs() < 0.05), "{e:?}");
    }

    #[test]
    fn invalid_frame_masks_three_values() {
        let v = [true, true, true, false, true, true, true];
        assert_eq!(
            triplet_valid(&v),
            vec![false, true, false, false, false, true, false]
        );
        assert_eq!(triplet_valid(&[true, true]), vec![false, false]);
        assert!(triplet_valid(&[]).is_empty());
        let f = Frames::from_fn(2, 1, |_, _| Vec3::ZERO);
        let e = accel_error(&f, &f, &zeros(2), &zeros(2), &[true; 2], FPS).unwrap();
        assert!(
            e.iter().all(|x| x.is_nan()),
            "fewer than three frames: no value"
        );
        assert!(accel_error(&f, &f, &zeros(2), &zeros(2), &[true; 2], 0.0).is_err());
        assert!(accel_error(&f, &f, &zeros(1), &zeros(2), &[true; 2], FPS).is_err());
    }
}
