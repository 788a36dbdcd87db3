//! Symmetry-aware variants for rotationally symmetric objects (HOPformer supplementary,
//! "Details on symmetry-aware metrics"). They replace fixed vertex correspondences with
//! closest-vertex matching so that a prediction that is right up to the object's symmetry is
//! not penalised:
//!
//! - CDev: the ground-truth contact hand vertices (distance <= 3 mm, as standard CDev) are kept;
//!   the predicted distance is from the predicted hand vertex to the *closest* predicted object
//!   vertex.
//! - SR: after removing each object's root, each predicted vertex is compared with the closest
//!   ground-truth vertex.
//! - ACC_o: after removing the root, each vertex's acceleration is compared with that of the
//!   closest vertex of the other set (matched on root-relative positions at the middle frame),
//!   averaged over pred -> gt and gt -> pred, and the two directions averaged.
//! - MDev: the ground-truth windows are kept; the object motion is that of a fixed predicted
//!   patch, the `patch_size` predicted object vertices closest to the predicted hand vertex at
//!   the window's first valid frame, tracked through the window as their centroid.
//!
//! ACC_h is unchanged (the supplementary says so).

use glam::Vec3;

use super::accel::{check_fps, second_difference, triplet_valid};
use super::contact::ContactField;
use super::frames::{check_len, check_same_shape, Frames};
use super::mdev::{check_window, window_deviation, Window};
use super::nn::KdTree;
use super::pose::fraction_below;
use crate::error::{Error, Result};

/// Symmetry-aware CDev of one hand, `[T]`, metres: over the ground-truth contact vertices
/// (`field.dist <= threshold`), the mean distance from the predicted hand vertex to the closest
/// predicted object vertex. NaN where the hand is not valid or nothing is in contact.
pub fn cdev_symmetric(
    pred_hand: &Frames,
    pred_object: &Frames,
    field: &ContactField,
    valid: &[bool],
    threshold: f32,
) -> Result<Vec<f64>> {
    field.check_against(pred_hand, pred_object)?;
    check_len("hand validity", valid.len(), field.num_frames())?;
    let mut out = vec![f64::NAN; field.num_frames()];
    for (t, value) in out.iter_mut().enumerate() {
        if !valid[t] {
            continue;
        }
        let contacts: Vec<usize> = (0..field.num_verts())
            .filter(|&v| field.is_cdev_contact(t, v, threshold))
            .collect();
        if contacts.is_empty() {
            continue;
        }
        let tree = KdTree::build(pred_object.frame(t));
        let (mut sum, mut n) = (0.0f64, 0usize);
        for v in contacts {
            if let Some(nb) = tree.nearest(pred_hand.at(t, v)) {
                sum += nb.dist as f64;
                n += 1;
            }
        }
        if n > 0 {
            *value = sum / n as f64;
        }
    }
    Ok(out)
}

/// Symmetry-aware success rate, one `[T]` series per alpha, fraction in `[0, 1]`: each
/// root-relative predicted vertex against the closest root-relative ground-truth vertex,
/// succeeding when strictly closer than `alpha * diameter`.
pub fn success_rates_symmetric(
    pred: &Frames,
    gt: &Frames,
    pred_root: &[Vec3],
    gt_root: &[Vec3],
    diameter: f32,
    alphas: &[f64],
    valid: &[bool],
) -> Result<Vec<Vec<f64>>> {
    check_same_shape("predicted object.v.cam", pred, gt)?;
    check_len("object validity", valid.len(), gt.num_frames())?;
    let p = pred.relative_to("predicted object roots", pred_root)?;
    let g = gt.relative_to("ground-truth object roots", gt_root)?;
    let mut out = vec![vec![f64::NAN; gt.num_frames()]; alphas.len()];
    for t in (0..gt.num_frames()).filter(|&t| valid[t]) {
        let tree = KdTree::build(g.frame(t));
        let errors: Vec<f32> = p
            .frame(t)
            .iter()
            .map(|q| tree.nearest(*q).map_or(f32::NAN, |n| n.dist))
            .collect();
        for (series, &alpha) in out.iter_mut().zip(alphas) {
            series[t] = fraction_below(&errors, alpha as f32 * diameter);
        }
    }
    Ok(out)
}

/// Symmetry-aware ACC_o, `[T]`, m/s²: root-relative vertices; at frame `t` each predicted
/// vertex is matched to the closest ground-truth vertex (positions at `t`) and the mean
/// `|a_pred - a_gt|` taken; the same from the ground truth's side; the two means averaged.
/// NaN where frames `t - 1..=t + 1` are not all valid.
pub fn accel_error_symmetric(
    pred: &Frames,
    gt: &Frames,
    pred_root: &[Vec3],
    gt_root: &[Vec3],
    valid: &[bool],
    fps: f64,
) -> Result<Vec<f64>> {
    check_same_shape("predicted object.v.cam for ACC", pred, gt)?;
    check_len("object validity for ACC", valid.len(), gt.num_frames())?;
    check_fps(fps)?;
    let p = pred.relative_to("predicted object roots", pred_root)?;
    let g = gt.relative_to("ground-truth object roots", gt_root)?;
    let ok = triplet_valid(valid);
    let inv_h2 = fps * fps;
    Ok((0..gt.num_frames())
        .map(|t| {
            if !ok[t] {
                return f64::NAN;
            }
            let ap: Vec<Vec3> = (0..p.num_points())
                .map(|i| second_difference(&p, t, i))
                .collect();
            let ag: Vec<Vec3> = (0..g.num_points())
                .map(|i| second_difference(&g, t, i))
                .collect();
            let forward = matched_mean(p.frame(t), &ap, g.frame(t), &ag);
            let backward = matched_mean(g.frame(t), &ag, p.frame(t), &ap);
            (forward + backward) / 2.0 * inv_h2
        })
        .collect())
}

/// Mean over `from` points of `|acc_from[i] - acc_to[nn(i)]|`, `nn` the closest `to` point.
fn matched_mean(from: &[Vec3], acc_from: &[Vec3], to: &[Vec3], acc_to: &[Vec3]) -> f64 {
    let tree = KdTree::build(to);
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (q, a) in from.iter().zip(acc_from) {
        if let Some(nb) = tree.nearest(*q) {
            let d = (*a - acc_to[nb.index]).length();
            if !d.is_nan() {
                sum += d as f64;
                n += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// Symmetry-aware MDev of each window, metres: the hand vertex is the window's, the object
/// point is the centroid of a fixed predicted patch (the `patch_size` predicted object vertices
/// closest to the predicted hand vertex at the first frame of the window where the hand is
/// valid). NaN for a window without a valid frame pair.
pub fn mdev_symmetric(
    windows: &[Window],
    pred_hand: &Frames,
    pred_object: &Frames,
    valid: &[bool],
    patch_size: usize,
) -> Result<Vec<f64>> {
    let t = pred_hand.num_frames();
    check_len("hand validity", valid.len(), t)?;
    check_len("predicted object frames", pred_object.num_frames(), t)?;
    if patch_size == 0 {
        return Err(Error::Invalid(
            "symmetry-aware MDev needs a patch of at least 1 vertex".into(),
        ));
    }
    windows
        .iter()
        .map(|w| {
            check_window(w, t, pred_hand.num_points(), pred_object.num_points())?;
            let Some(first) = (w.start..=w.end).find(|&f| valid[f]) else {
                return Ok(f64::NAN);
            };
            let tree = KdTree::build(pred_object.frame(first));
            let patch: Vec<usize> = tree
                .k_nearest(pred_hand.at(first, w.hand_vertex), patch_size)
                .iter()
                .map(|n| n.index)
                .collect();
            if patch.is_empty() {
                return Ok(f64::NAN);
            }
            let centroid = |f: usize| {
                patch
                    .iter()
                    .fold(Vec3::ZERO, |s, &i| s + pred_object.at(f, i))
                    / patch.len() as f32
            };
            Ok(window_deviation(
                w,
                valid,
                |f| pred_hand.at(f, w.hand_vertex),
                centroid,
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::accel::{accel_error, FPS};
    use super::super::contact::{cdev, CONTACT_THRESHOLD_M};
    use super::super::pose::success_rates;
    use super::*;
    use std::f32::consts::TAU;

    const N: usize = 36;
    const R: f32 = 0.04;

    /// A ring of `N` vertices of radius `R` around the z axis, rotated by `angle(t)` and
    /// relabelled by `shift` (vertex i sits where vertex i + shift would).
    fn ring(t: usize, shift: usize, angle: impl Fn(usize) -> f32) -> Frames {
        Frames::from_fn(t, N, |f, i| {
            let a = angle(f) + TAU * ((i + shift) % N) as f32 / N as f32;
            Vec3::new(R * a.cos(), R * a.sin(), 0.5)
        })
    }

    fn roots(f: &Frames) -> Vec<Vec3> {
        let all: Vec<usize> = (0..f.num_points()).collect();
        super::super::pose::object_roots(f, &all).unwrap()
    }

    #[test]
    fn success_rate_is_invariant_to_a_symmetry_rotation() {
        let gt = ring(2, 0, |_| 0.0);
        let pred = ring(2, 9, |_| 0.0); // a quarter turn: the same shape, other labels
        let (pr, gr) = (roots(&pred), roots(&gt));
        let d = 2.0 * R;
        let std = success_rates(&pred, &gt, &pr, &gr, d, &[0.05], &[true, false]).unwrap();
        let sym =
            success_rates_symmetric(&pred, &gt, &pr, &gr, d, &[0.05], &[true, false]).unwrap();
        assert_eq!(
            std[0][0], 0.0,
            "every labelled vertex is a quarter turn away"
        );
        assert_eq!(sym[0][0], 1.0);
        assert!(sym[0][1].is_nan());
    }

    #[test]
    fn cdev_symmetric_uses_closest_predicted_vertex() {
        // Hand vertex 1 mm outside ring vertex 0 in the ground truth.
        let gt_obj = ring(3, 0, |_| 0.0);
        let hand = Frames::from_fn(3, 1, |_, _| Vec3::new(R + 0.001, 0.0, 0.5));
        let field = ContactField::compute(&hand, &gt_obj).unwrap();
        // The prediction is the ring relabelled by a symmetry: standard CDev sees the labelled
        // vertex (far away), the symmetric one sees 1 mm.
        let pred_obj = ring(3, 9, |_| 0.0);
        let std = cdev(&hand, &pred_obj, &field, &[true; 3], CONTACT_THRESHOLD_M).unwrap();
        let sym = cdev_symmetric(
            &hand,
            &pred_obj,
            &field,
            &[true, true, false],
            CONTACT_THRESHOLD_M,
        )
        .unwrap();
        assert!(std[0] > 0.05);
        assert!((sym[0] - 0.001).abs() < 1e-6, "{}", sym[0]);
        assert!(sym[2].is_nan());
    }

    #[test]
    fn accel_symmetric_is_zero_for_a_relabelled_spinning_ring() {
        // The ring spins with angular acceleration; the prediction is the same motion with
        // labels shifted by a symmetry. Standard ACC_o compares different physical points.
        let spin = |f: usize| 0.5 * 3.0 * (f as f32 / 30.0).powi(2) + 0.1 * f as f32;
        let gt = ring(10, 0, spin);
        let pred = ring(10, 9, spin);
        let (pr, gr) = (roots(&pred), roots(&gt));
        let valid = [true; 10];
        let std = accel_error(&pred, &gt, &pr, &gr, &valid, FPS).unwrap();
        let sym = accel_error_symmetric(&pred, &gt, &pr, &gr, &valid, FPS).unwrap();
        assert!(std[1..9].iter().all(|v| *v > 0.1), "{std:?}");
        assert!(sym[1..9].iter().all(|v| v.abs() < 0.01), "{sym:?}");
        assert!(sym[0].is_nan() && sym[9].is_nan());
        // Against a still ring, it is the spinning ring's own mean acceleration magnitude.
        let still = ring(10, 0, |_| 0.0);
        let own = accel_error(&gt, &still, &gr, &roots(&still), &valid, FPS).unwrap();
        let sym = accel_error_symmetric(&gt, &still, &gr, &roots(&still), &valid, FPS).unwrap();
        assert!(
            (sym[4] - own[4]).abs() < 1e-3 * own[4].max(1.0),
            "{} vs {}",
            sym[4],
            own[4]
        );
    }

    #[test]
    fn accel_symmetric_averages_both_directions() {
        // Prediction: P0 at the origin accelerating at 2 m/s^2, P1 and P2 still, 1 m away.
        // Ground truth: three still points at the origin. Roots fixed at zero.
        // pred -> gt: (2 + 0 + 0) / 3; gt -> pred: every point matches P0: 2. Mean: 4/3.
        let h = 1.0 / 30.0;
        let pred = Frames::from_fn(5, 3, |t, i| match i {
            0 => Vec3::new((t as f64 * h).powi(2) as f32, 0.0, 0.0),
            1 => Vec3::new(1.0, 0.0, 0.0),
            _ => Vec3::new(1.0, 0.001, 0.0),
        });
        let gt = Frames::from_fn(5, 3, |_, i| {
            Vec3::new(0.001 * (i % 2) as f32, 0.001 * (i / 2) as f32, 0.0)
        });
        let zero = vec![Vec3::ZERO; 5];
        let e = accel_error_symmetric(&pred, &gt, &zero, &zero, &[true; 5], FPS).unwrap();
        assert!(
            e[1..4].iter().all(|v| (v - 4.0 / 3.0).abs() < 1e-2),
            "{e:?}"
        );
    }

    #[test]
    fn mdev_symmetric_follows_the_patch_not_the_label() {
        // Ring turning at constant speed, hand vertex riding on ring vertex 0 (in the ground
        // truth). The prediction is relabelled: its vertex 0 is a quarter turn away and moves in
        // another direction, so standard MDev is large; the patch under the hand moves with it.
        let turn = |f: usize| 0.05 * f as f32;
        let pred_obj = ring(20, 9, turn);
        let hand = Frames::from_fn(20, 1, |f, _| {
            Vec3::new(R * turn(f).cos(), R * turn(f).sin(), 0.5)
        });
        let w = Window {
            start: 0,
            end: 19,
            hand_vertex: 0,
            object_vertex: 0,
        };
        let valid = [true; 20];
        let std = super::super::mdev::mdev(&[w], &hand, &pred_obj, &valid).unwrap()[0];
        let sym = mdev_symmetric(&[w], &hand, &pred_obj, &valid, 1).unwrap()[0];
        assert!(std > 1e-3, "{std}");
        assert!(sym < 1e-6, "{sym}");
        // A hand sliding 1 mm per frame over a still object: 1 mm, whatever the patch size.
        let still = ring(20, 0, |_| 0.0);
        let slide = Frames::from_fn(20, 1, |f, _| Vec3::new(R, 0.0, 0.5 + 0.001 * f as f32));
        for k in [1, 3, 5] {
            let m = mdev_symmetric(&[w], &slide, &still, &valid, k).unwrap()[0];
            assert!((m - 0.001).abs() < 1e-6, "{m}");
        }
        assert!(mdev_symmetric(&[w], &slide, &still, &[false; 20], 3).unwrap()[0].is_nan());
        assert!(mdev_symmetric(&[w], &slide, &still, &valid, 0).is_err());
    }
}
