//! Ground-truth contact fields and Contact Deviation (CDev).
//!
//! ARCTIC (`src/callbacks/process/process_generic.py::prepare_interfield`,
//! `src/utils/interfield.py::compute_dist_mano_to_obj`) computes, on the ground truth of every
//! frame, the distance from each MANO vertex to its closest object vertex and that vertex's
//! index. CDev (`src/utils/loss_modules.py::contact_deviation`) then keeps the pairs whose
//! ground-truth distance is at most 3 mm (`dist > 3 mm` is dropped, so exactly 3 mm counts) and
//! averages the *predicted* distance between the same two vertices.

use super::frames::{check_len, Frames};
use super::nn::KdTree;
use crate::error::{Error, Result};

/// ARCTIC's contact threshold, metres.
pub const CONTACT_THRESHOLD_M: f32 = 3e-3;

/// For every frame and hand vertex: the distance to the closest object vertex and its index,
/// `[T, H]` each. Where no object vertex is finite (or the hand vertex is not), the distance is
/// NaN (never in contact) and the index is `u32::MAX`.
///
/// ARCTIC clamps these distances to `[0, 0.1]` m; only comparisons with 3 mm use them, which the
/// clamp cannot change, so they are stored unclamped.
#[derive(Clone, Debug, PartialEq)]
pub struct ContactField {
    frames: usize,
    verts: usize,
    dist: Vec<f32>,
    idx: Vec<u32>,
}

impl ContactField {
    /// Computes the field of `hand` (`[T, H, 3]`) against `object` (`[T, V, 3]`), metres.
    pub fn compute(hand: &Frames, object: &Frames) -> Result<Self> {
        Self::compute_many(&[hand], object).map(|mut v| v.remove(0))
    }

    /// Computes the fields of several hands against the same object, building one tree per frame.
    pub fn compute_many(hands: &[&Frames], object: &Frames) -> Result<Vec<Self>> {
        let t = object.num_frames();
        for h in hands {
            if h.num_frames() != t {
                return Err(Error::shape(
                    "hand vertices for the contact field",
                    format!("{t} frames (as the object)"),
                    format!("{} frames", h.num_frames()),
                ));
            }
        }
        // Frames are independent: split them over the available cores.
        let threads = std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .clamp(1, 8);
        let chunk = t.div_ceil(threads).max(1);
        let parts: Vec<Vec<(Vec<f32>, Vec<u32>)>> = std::thread::scope(|s| {
            let jobs: Vec<_> = (0..t)
                .step_by(chunk)
                .map(|f0| s.spawn(move || nearest_frames(hands, object, f0..(f0 + chunk).min(t))))
                .collect();
            jobs.into_iter()
                .map(|j| j.join().unwrap_or_default())
                .collect()
        });
        let mut out: Vec<Self> = hands
            .iter()
            .map(|h| Self {
                frames: t,
                verts: h.num_points(),
                dist: Vec::with_capacity(t * h.num_points()),
                idx: Vec::with_capacity(t * h.num_points()),
            })
            .collect();
        for part in parts {
            for (field, (dist, idx)) in out.iter_mut().zip(part) {
                field.dist.extend(dist);
                field.idx.extend(idx);
            }
        }
        if out.iter().any(|f| f.dist.len() != t * f.verts) {
            return Err(Error::Invalid(
                "contact field computation failed in a worker thread".into(),
            ));
        }
        Ok(out)
    }

    /// Builds a field from given distances and indices (`[T * H]` each, frame-major), e.g. to
    /// reuse ARCTIC's own `dist.ro` / `idx.ro`.
    pub fn from_parts(frames: usize, verts: usize, dist: Vec<f32>, idx: Vec<u32>) -> Result<Self> {
        check_len("contact distances", dist.len(), frames * verts)?;
        check_len("contact indices", idx.len(), frames * verts)?;
        Ok(Self {
            frames,
            verts,
            dist,
            idx,
        })
    }

    /// Number of frames `T`.
    pub fn num_frames(&self) -> usize {
        self.frames
    }

    /// Number of hand vertices `H`.
    pub fn num_verts(&self) -> usize {
        self.verts
    }

    /// Ground-truth distance (metres; NaN: none) and closest object vertex (`u32::MAX`: none)
    /// of hand vertex `v` in frame `t`, or `None` when `t` or `v` is out of range.
    pub fn get(&self, t: usize, v: usize) -> Option<(f32, u32)> {
        (t < self.frames && v < self.verts).then(|| (self.dist(t, v), self.idx(t, v)))
    }

    /// Distance of hand vertex `v` in frame `t` (indices checked by the caller).
    pub(crate) fn dist(&self, t: usize, v: usize) -> f32 {
        self.dist[t * self.verts + v]
    }

    /// Closest object vertex of hand vertex `v` in frame `t` (indices checked by the caller).
    pub(crate) fn idx(&self, t: usize, v: usize) -> u32 {
        self.idx[t * self.verts + v]
    }

    /// Whether hand vertex `v` is a CDev contact in frame `t`: distance `<= threshold`.
    pub(crate) fn is_cdev_contact(&self, t: usize, v: usize, threshold: f32) -> bool {
        let d = self.dist(t, v);
        d <= threshold && self.idx(t, v) != u32::MAX
    }

    pub(crate) fn check_against(&self, hand: &Frames, object: &Frames) -> Result<()> {
        if self.frames != hand.num_frames() || self.verts != hand.num_points() {
            return Err(Error::shape(
                "predicted hand vertices",
                format!(
                    "[{}, {}, 3] (as the contact field)",
                    self.frames, self.verts
                ),
                format!("[{}, {}, 3]", hand.num_frames(), hand.num_points()),
            ));
        }
        if let Some(&bad) = self
            .idx
            .iter()
            .find(|&&j| j != u32::MAX && j as usize >= object.num_points())
        {
            return Err(Error::Invalid(format!(
                "contact field refers to object vertex {bad}, but the object has {} vertices",
                object.num_points()
            )));
        }
        check_len("predicted object frames", object.num_frames(), self.frames)
    }
}

/// Nearest object vertex of every hand vertex, for frames `range`: per hand, (dist, idx).
fn nearest_frames(
    hands: &[&Frames],
    object: &Frames,
    range: std::ops::Range<usize>,
) -> Vec<(Vec<f32>, Vec<u32>)> {
    let mut out: Vec<(Vec<f32>, Vec<u32>)> =
        hands.iter().map(|_| (Vec::new(), Vec::new())).collect();
    for f in range {
        let tree = KdTree::build(object.frame(f));
        for ((dist, idx), hand) in out.iter_mut().zip(hands) {
            for q in hand.frame(f) {
                let n = tree.nearest(*q);
                dist.push(n.map_or(f32::NAN, |n| n.dist));
                idx.push(n.map_or(u32::MAX, |n| n.index as u32));
            }
        }
    }
    out
}

/// CDev of one hand, `[T]`, metres: over the hand vertices in ground-truth contact
/// (`field.dist <= threshold`), the mean predicted distance between the hand vertex and the
/// object vertex it was matched to in the ground truth. NaN where the hand is not valid or no
/// vertex is in contact.
///
/// `pred_hand`: `[T, H, 3]`; `pred_object`: `[T, V, 3]`; `valid`: `[T]` hand validity.
pub fn cdev(
    pred_hand: &Frames,
    pred_object: &Frames,
    field: &ContactField,
    valid: &[bool],
    threshold: f32,
) -> Result<Vec<f64>> {
    field.check_against(pred_hand, pred_object)?;
    check_len("hand validity", valid.len(), field.frames)?;
    Ok((0..field.frames)
        .map(|t| {
            if !valid[t] {
                return f64::NAN;
            }
            let (mut sum, mut n) = (0.0f64, 0usize);
            for v in 0..field.verts {
                if field.is_cdev_contact(t, v, threshold) {
                    let j = field.idx(t, v) as usize;
                    let d = (pred_object.at(t, j) - pred_hand.at(t, v)).length();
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
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Object: 3 vertices on the x axis; hand: 2 vertices, vertex 0 touching object vertex 2
    /// (1 mm away), vertex 1 far.
    fn scene(t: usize) -> (Frames, Frames) {
        let obj = Frames::from_fn(t, 3, |_, i| Vec3::new(i as f32 * 0.05, 0.0, 0.5));
        let hand = Frames::from_fn(t, 2, |_, v| {
            if v == 0 {
                Vec3::new(0.10, 0.001, 0.5)
            } else {
                Vec3::new(0.0, 0.2, 0.5)
            }
        });
        (hand, obj)
    }

    #[test]
    fn field_finds_closest_vertex() {
        let (hand, obj) = scene(2);
        let f = ContactField::compute(&hand, &obj).unwrap();
        assert_eq!(f.idx(1, 0), 2);
        assert!((f.dist(1, 0) - 0.001).abs() < 1e-6);
        assert!(f.is_cdev_contact(1, 0, CONTACT_THRESHOLD_M));
        assert!(!f.is_cdev_contact(1, 1, CONTACT_THRESHOLD_M));
        assert_eq!(f.get(1, 0).map(|g| g.1), Some(2));
        assert!(f.get(2, 0).is_none() && f.get(0, 2).is_none());
    }

    #[test]
    fn cdev_zero_for_exact_prediction_and_known_offset() {
        let (hand, obj) = scene(3);
        let f = ContactField::compute(&hand, &obj).unwrap();
        let c = cdev(&hand, &obj, &f, &[true; 3], CONTACT_THRESHOLD_M).unwrap();
        assert!(c.iter().all(|v| (v - 0.001).abs() < 1e-6), "{c:?}");
        // Predicted hand vertex 0 moved to 5 mm along z from object vertex 2: CDev = 5 mm,
        // whatever the far vertex does; a translated copy of hand+object keeps 1 mm.
        let pred_hand = Frames::from_fn(3, 2, |_, v| {
            if v == 0 {
                Vec3::new(0.10, 0.0, 0.505)
            } else {
                Vec3::new(9.0, 9.0, 9.0)
            }
        });
        let c = cdev(
            &pred_hand,
            &obj,
            &f,
            &[true, false, true],
            CONTACT_THRESHOLD_M,
        )
        .unwrap();
        assert!((c[0] - 0.005).abs() < 1e-6);
        assert!(c[1].is_nan(), "hand not valid");
        let shift = [Vec3::new(1.0, 2.0, 3.0); 3];
        let (h2, o2) = (
            hand.relative_to("h", &shift).unwrap(),
            obj.relative_to("o", &shift).unwrap(),
        );
        let c = cdev(&h2, &o2, &f, &[true; 3], CONTACT_THRESHOLD_M).unwrap();
        assert!((c[2] - 0.001).abs() < 1e-5);
    }

    #[test]
    fn cdev_threshold_is_inclusive_and_no_contact_is_nan() {
        // Hand-made field: frame 0 vertex 0 at exactly 3 mm (counts), frame 1 at 3.0001 mm.
        let f = ContactField::from_parts(2, 1, vec![0.003, 0.0030001], vec![0, 0]).unwrap();
        let hand = Frames::from_fn(2, 1, |_, _| Vec3::new(0.0, 0.0, 0.004));
        let obj = Frames::from_fn(2, 1, |_, _| Vec3::ZERO);
        let c = cdev(&hand, &obj, &f, &[true, true], 0.003).unwrap();
        assert!((c[0] - 0.004).abs() < 1e-7);
        assert!(c[1].is_nan(), "no contact in frame 1");
    }

    #[test]
    fn errors_name_the_problem() {
        let (hand, obj) = scene(2);
        let f = ContactField::compute(&hand, &obj).unwrap();
        let wrong = Frames::from_fn(2, 3, |_, _| Vec3::ZERO);
        assert!(cdev(&wrong, &obj, &f, &[true; 2], 0.003).is_err());
        assert!(cdev(&hand, &obj, &f, &[true; 3], 0.003).is_err());
        let small_obj = Frames::from_fn(2, 2, |_, _| Vec3::ZERO);
        let e = cdev(&hand, &small_obj, &f, &[true; 2], 0.003)
            .unwrap_err()
            .to_string();
        assert!(e.contains("object vertex 2"), "{e}");
        assert!(ContactField::from_parts(2, 2, vec![0.0; 3], vec![0; 4]).is_err());
    }

    #[test]
    fn nan_object_frame_gives_no_contact() {
        let hand = Frames::from_fn(1, 1, |_, _| Vec3::ZERO);
        let obj = Frames::from_fn(1, 2, |_, _| Vec3::NAN);
        let f = ContactField::compute(&hand, &obj).unwrap();
        assert!(f.dist(0, 0).is_nan());
        assert!(!f.is_cdev_contact(0, 0, 0.003));
    }

    /// `cargo test --release -- --ignored --nocapture contact_field_timing`: the ARCTIC contact
    /// field (both hands, 778 vertices each, against 3000 object vertices) for 1000 frames,
    /// over the available cores.
    #[test]
    #[ignore]
    fn contact_field_timing_1000_frames() {
        let mut s = 1u64;
        let mut r = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / ((1u64 << 24) as f32) - 0.5
        };
        let mut rp = || Vec3::new(r(), r(), r());
        let obj = Frames::from_fn(1000, 3000, |_, _| rp().normalize_or(Vec3::X) * 0.06);
        let near = |p: Vec3| p * 0.12 + Vec3::new(0.06, 0.0, 0.0);
        let right = Frames::from_fn(1000, 778, |_, _| near(rp()));
        let left = Frames::from_fn(1000, 778, |_, _| near(rp()));
        let start = std::time::Instant::now();
        let f = ContactField::compute_many(&[&right, &left], &obj).unwrap();
        println!(
            "contact field, 1000 frames, 2 x 778 vs 3000 vertices: {:.0} ms ({} threads)",
            start.elapsed().as_secs_f64() * 1e3,
            std::thread::available_parallelism().map_or(1, |n| n.get())
        );
        assert_eq!(f[1].num_frames(), 1000);
    }
}
