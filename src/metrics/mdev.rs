//! Motion Deviation (MDev): stable-contact windows from the ground truth, and the disagreement
//! between predicted hand and object motion inside them.
//!
//! Follows ARCTIC's `src/utils/mdev.py` (`find_windows`, `compute_mdev`,
//! `eval_motion_deviation`). A window is a run of at least 15 consecutive frames in which one
//! hand vertex stays within 3 mm (strictly: `dist < 3 mm`) of the object in the ground truth.
//! Runs whose matched object vertices drift (mean pairwise distance > 3 mm) are dropped; the
//! window's object vertex is the most frequently matched one (ties: the lowest index, as
//! `torch.mode`). MDev of a window is the NaN-mean over consecutive frame pairs of
//! `|dv_hand - dv_obj|`, a pair counting only when both frames are valid for that hand.
//!
//! [`MdevMode::Arctic`] reproduces three properties of ARCTIC's code that shape its published
//! numbers:
//! 1. a run still in contact at the last frame is never closed, so it is dropped;
//! 2. the drift check places the matched object vertices in the object pose of the sequence's
//!    *first frame* (`vo[0]`), whatever frame the window starts at (this matters for
//!    articulated objects, where the top part moves relative to the bottom);
//! 3. the drift check's mean masks `triu_indices(15, 15)` of the `L x L` distance matrix, i.e.
//!    the upper triangle and diagonal of only the first 15 frames. For `L = 15` this is the
//!    mean over distinct pairs; for longer windows the remaining entries (both triangles, and
//!    the zero diagonal past frame 15) all enter the mean.
//!
//! [`MdevMode::Corrected`] closes a run at the last frame, uses the object pose of the window's
//! first frame, and averages over the `L (L - 1) / 2` distinct pairs.
//!
//! Both modes keep a window that starts at frame 0. (ARCTIC's search keeps it too, but the
//! sanity assertions that follow the search index frame `start - 1 = -1`, which wraps around in
//! Python; such a window makes ARCTIC's script stop with an `AssertionError`.)

use glam::Vec3;

use super::contact::ContactField;
use super::frames::{check_len, Frames};
use crate::error::{Error, Result};

/// ARCTIC's minimum window length (half a second at 30 fps).
pub const MIN_WINDOW_FRAMES: usize = 15;

/// Which window search to run (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum MdevMode {
    /// Reproduces ARCTIC's `find_windows`, quirks included (the default: comparable with the
    /// published numbers).
    Arctic,
    /// Closes runs at the last frame, checks drift in the window's own first frame, averages
    /// over distinct pairs.
    Corrected,
}

/// One stable-contact window, frames `start..=end`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// First frame.
    pub start: usize,
    /// Inclusive.
    pub end: usize,
    /// The hand vertex in contact (index into the hand's vertices).
    pub hand_vertex: usize,
    /// The object vertex it is matched with (the most frequent match over the window).
    pub object_vertex: usize,
}

/// Finds the stable-contact windows of one hand.
///
/// `field`: the ground-truth contact field of that hand; `gt_object`: `[T, V, 3]` ground-truth
/// object vertices (for the drift check); `threshold`: metres (3 mm); `min_frames`: 15.
pub fn find_windows(
    field: &ContactField,
    gt_object: &Frames,
    threshold: f32,
    min_frames: usize,
    mode: MdevMode,
) -> Result<Vec<Window>> {
    let t = field.num_frames();
    check_len(
        "ground-truth object frames for MDev",
        gt_object.num_frames(),
        t,
    )?;
    if min_frames < 2 {
        return Err(Error::Invalid(format!(
            "MDev windows need at least 2 frames, got {min_frames}"
        )));
    }
    let contact = |f: usize, v: usize| {
        field.dist(f, v) < threshold && (field.idx(f, v) as usize) < gt_object.num_points()
    };
    let mut windows = Vec::new();
    for v in 0..field.num_verts() {
        if (0..t).filter(|&f| contact(f, v)).count() < min_frames {
            continue;
        }
        let mut start = None;
        for f in 0..=t {
            let inside = f < t && contact(f, v);
            match (start, inside) {
                (None, true) => start = Some(f),
                (Some(s), false) => {
                    start = None;
                    // f == t: the run reached the last frame; ARCTIC never closes it.
                    if f == t && mode == MdevMode::Arctic {
                        continue;
                    }
                    let e = f - 1;
                    if e + 1 - s < min_frames {
                        continue;
                    }
                    let js: Vec<u32> = (s..=e).map(|k| field.idx(k, v)).collect();
                    let reference = match mode {
                        MdevMode::Arctic => gt_object.frame(0),
                        MdevMode::Corrected => gt_object.frame(s),
                    };
                    // NaN (no finite pair) is not "> threshold": the window is kept, as in numpy.
                    if drift(&js, reference, min_frames, mode) > threshold as f64 {
                        continue;
                    }
                    windows.push(Window {
                        start: s,
                        end: e,
                        hand_vertex: v,
                        object_vertex: most_frequent(&js),
                    });
                }
                _ => {}
            }
        }
    }
    Ok(windows)
}

/// Mean pairwise distance of the matched object vertices `js` placed at `verts` (see the
/// module documentation for the two modes). Computed over the distinct matched vertices with
/// multiplicities, so long windows on few vertices stay cheap.
fn drift(js: &[u32], verts: &[Vec3], masked: usize, mode: MdevMode) -> f64 {
    let d = |a: u32, b: u32| -> f32 {
        let (p, q) = (verts[a as usize], verts[b as usize]);
        if a == b && p.is_finite() {
            0.0
        } else {
            p.distance(q)
        }
    };
    let counts = counts(js);
    let (mut sum, mut n) = (0.0f64, 0.0f64);
    for &(a, ca) in &counts {
        for &(b, cb) in &counts {
            let x = d(a, b);
            if !x.is_nan() {
                sum += (ca * cb) as f64 * x as f64;
                n += (ca * cb) as f64;
            }
        }
    }
    match mode {
        MdevMode::Arctic => {
            let m = masked.min(js.len());
            for i in 0..m {
                for j in i..m {
                    let x = d(js[i], js[j]);
                    if !x.is_nan() {
                        sum -= x as f64;
                        n -= 1.0;
                    }
                }
            }
        }
        MdevMode::Corrected => {
            let diagonal = js
                .iter()
                .filter(|&&j| verts[j as usize].is_finite())
                .count() as f64;
            sum /= 2.0;
            n = (n - diagonal) / 2.0;
        }
    }
    if n > 0.0 {
        sum / n
    } else {
        f64::NAN
    }
}

/// `(value, count)` for each distinct value, ascending.
fn counts(js: &[u32]) -> Vec<(u32, u64)> {
    let mut sorted = js.to_vec();
    sorted.sort_unstable();
    let mut out: Vec<(u32, u64)> = Vec::new();
    for j in sorted {
        match out.last_mut() {
            Some((v, c)) if *v == j => *c += 1,
            _ => out.push((j, 1)),
        }
    }
    out
}

/// The most frequent value; ties go to the smallest (as `torch.mode` on CPU).
fn most_frequent(js: &[u32]) -> usize {
    let mut best = (0u32, 0u64);
    for (v, c) in counts(js) {
        if c > best.1 {
            best = (v, c);
        }
    }
    best.0 as usize
}

/// MDev of each window, metres (NaN for a window without any valid frame pair): the NaN-mean
/// over `t in start..end` of `|(h[t+1] - h[t]) - (o[t+1] - o[t])|`, with `h` the predicted
/// hand vertex and `o` the predicted object vertex of the window, counted where `valid[t]` and
/// `valid[t+1]`.
///
/// `pred_hand`: `[T, H, 3]`; `pred_object`: `[T, V, 3]`; `valid`: `[T]` hand validity.
pub fn mdev(
    windows: &[Window],
    pred_hand: &Frames,
    pred_object: &Frames,
    valid: &[bool],
) -> Result<Vec<f64>> {
    check_len("hand validity", valid.len(), pred_hand.num_frames())?;
    check_len(
        "predicted object frames",
        pred_object.num_frames(),
        pred_hand.num_frames(),
    )?;
    windows
        .iter()
        .map(|w| {
            check_window(
                w,
                pred_hand.num_frames(),
                pred_hand.num_points(),
                pred_object.num_points(),
            )?;
            Ok(window_deviation(
                w,
                valid,
                |t| pred_hand.at(t, w.hand_vertex),
                |t| pred_object.at(t, w.object_vertex),
            ))
        })
        .collect()
}

/// Checks that a window lies inside the sequence and the vertex ranges.
pub(crate) fn check_window(
    w: &Window,
    frames: usize,
    hand_verts: usize,
    obj_verts: usize,
) -> Result<()> {
    if w.start > w.end
        || w.end >= frames
        || w.hand_vertex >= hand_verts
        || w.object_vertex >= obj_verts
    {
        return Err(Error::Invalid(format!(
            "MDev window {w:?} does not fit {frames} frames, {hand_verts} hand and {obj_verts} object vertices"
        )));
    }
    Ok(())
}

/// NaN-mean over the window's valid consecutive pairs of the relative motion of two points.
pub(crate) fn window_deviation(
    w: &Window,
    valid: &[bool],
    hand: impl Fn(usize) -> Vec3,
    object: impl Fn(usize) -> Vec3,
) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for t in w.start..w.end {
        if !(valid[t] && valid[t + 1]) {
            continue;
        }
        let d = ((hand(t + 1) - hand(t)) - (object(t + 1) - object(t))).length();
        if !d.is_nan() {
            sum += d as f64;
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const THR: f32 = 3e-3;

    /// A field for one hand vertex: in contact (1 mm) on the frames where `on(t)`, matched to
    /// object vertex `j(t)`; 50 mm away elsewhere.
    fn field(t: usize, on: impl Fn(usize) -> bool, j: impl Fn(usize) -> u32) -> ContactField {
        let dist = (0..t).map(|f| if on(f) { 0.001 } else { 0.05 }).collect();
        let idx = (0..t).map(&j).collect();
        ContactField::from_parts(t, 1, dist, idx).unwrap()
    }

    fn static_object(t: usize, n: usize) -> Frames {
        Frames::from_fn(t, n, |_, i| Vec3::new(i as f32 * 0.01, 0.0, 0.0))
    }

    #[test]
    fn windows_at_both_edges_and_short_runs() {
        // Contact 0..=19, gap, 25..=38 (14 frames, too short), gap, 45..=59 open at the end.
        let on = |f: usize| f < 20 || (25..39).contains(&f) || f >= 45;
        let f = field(60, on, |_| 0);
        let obj = static_object(60, 2);
        let a = find_windows(&f, &obj, THR, 15, MdevMode::Arctic).unwrap();
        assert_eq!(
            a,
            vec![Window {
                start: 0,
                end: 19,
                hand_vertex: 0,
                object_vertex: 0
            }]
        );
        let c = find_windows(&f, &obj, THR, 15, MdevMode::Corrected).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(
            (c[1].start, c[1].end),
            (45, 59),
            "run open at the last frame is closed"
        );
    }

    #[test]
    fn contact_is_strictly_below_threshold() {
        let dist = vec![THR; 20];
        let f = ContactField::from_parts(20, 1, dist, vec![0; 20]).unwrap();
        let w = find_windows(&f, &static_object(20, 1), THR, 15, MdevMode::Corrected).unwrap();
        assert!(w.is_empty(), "exactly 3 mm is not MDev contact");
    }

    #[test]
    fn drifting_match_is_dropped_and_mode_picks_most_frequent() {
        // Matches alternate between vertices 0 and 1 (10 mm apart): mean pairwise ~5 mm > 3 mm.
        let on = |f: usize| (5..25).contains(&f);
        let f = field(30, on, |t| (t % 2) as u32);
        let obj = static_object(30, 3);
        assert!(find_windows(&f, &obj, THR, 15, MdevMode::Corrected)
            .unwrap()
            .is_empty());
        // Vertex 2 matched 12 times and vertex 1 8 times, 1 mm apart (mean of distinct pairs
        // 96 * 1 mm / 190 = 0.5 mm: kept): the window's vertex is the most frequent, 2.
        let obj2 = Frames::from_fn(30, 3, |_, i| Vec3::new(i as f32 * 0.001, 0.0, 0.0));
        let f = field(30, on, |t| if t % 5 < 3 { 2 } else { 1 });
        let w = find_windows(&f, &obj2, THR, 15, MdevMode::Corrected).unwrap();
        assert_eq!(w.len(), 1);
        assert_eq!(w[0].object_vertex, 2);
        // A tie (10 and 10) goes to the smaller index.
        let f = field(30, on, |t| if t % 2 == 0 { 2 } else { 1 });
        let w = find_windows(&f, &obj2, THR, 15, MdevMode::Arctic).unwrap();
        assert_eq!(w[0].object_vertex, 1);
    }

    #[test]
    fn arctic_drift_mean_masks_only_first_fifteen_frames() {
        // L = 20 frames: the first 15 matched to A, the last 5 to B, |A - B| = D = 6.5 mm.
        // ARCTIC's mask leaves 400 - 120 = 280 entries, 150 of them equal to D:
        //   mean = 150 D / 280 = 3.48 mm > 3 mm -> dropped.
        // Distinct pairs: 75 of 190 equal D: mean = 2.57 mm -> kept (Corrected).
        let obj = Frames::from_fn(40, 2, |_, i| Vec3::new(i as f32 * 0.0065, 0.0, 0.0));
        let on = |f: usize| (10..30).contains(&f);
        let f = field(40, on, |t| if t < 25 { 0 } else { 1 });
        assert!(find_windows(&f, &obj, THR, 15, MdevMode::Arctic)
            .unwrap()
            .is_empty());
        let w = find_windows(&f, &obj, THR, 15, MdevMode::Corrected).unwrap();
        assert_eq!(w.len(), 1);
        // The quantities themselves.
        let js: Vec<u32> = (0..20).map(|k| u32::from(k >= 15)).collect();
        let a = drift(&js, obj.frame(0), 15, MdevMode::Arctic);
        let c = drift(&js, obj.frame(0), 15, MdevMode::Corrected);
        assert!((a - 150.0 * 0.0065 / 280.0).abs() < 1e-7, "{a}");
        assert!((c - 75.0 * 0.0065 / 190.0).abs() < 1e-7, "{c}");
        // For L = 15 both are the mean over distinct pairs.
        let js: Vec<u32> = (0..15).map(|k| u32::from(k >= 10)).collect();
        let a = drift(&js, obj.frame(0), 15, MdevMode::Arctic);
        let c = drift(&js, obj.frame(0), 15, MdevMode::Corrected);
        assert!((a - c).abs() < 1e-9 && (c - 50.0 * 0.0065 / 105.0).abs() < 1e-7);
    }

    #[test]
    fn arctic_drift_uses_the_first_frame_pose() {
        // Two object vertices 10 mm apart in frame 0, coincident from frame 1 on (an
        // articulated part closing). A window at frames 20..=39 alternates between them.
        let obj = Frames::from_fn(50, 2, |t, i| {
            if t == 0 && i == 1 {
                Vec3::new(0.01, 0.0, 0.0)
            } else {
                Vec3::ZERO
            }
        });
        let f = field(50, |t| (20..40).contains(&t), |t| (t % 2) as u32);
        assert!(find_windows(&f, &obj, THR, 15, MdevMode::Arctic)
            .unwrap()
            .is_empty());
        assert_eq!(
            find_windows(&f, &obj, THR, 15, MdevMode::Corrected)
                .unwrap()
                .len(),
            1
        );
    }

    #[test]
    fn mdev_of_known_motions() {
        let w = Window {
            start: 0,
            end: 19,
            hand_vertex: 0,
            object_vertex: 0,
        };
        // Hand and object moving together at constant velocity: 0.
        let hand = Frames::from_fn(20, 1, |t, _| Vec3::new(t as f32 * 0.002, 0.0, 0.0));
        let obj = hand.clone();
        assert!(mdev(&[w], &hand, &obj, &[true; 20]).unwrap()[0].abs() < 1e-9);
        // Object still, hand sliding 1 mm per frame: 1 mm.
        let hand = Frames::from_fn(20, 1, |t, _| Vec3::new(0.0, t as f32 * 0.001, 0.0));
        let obj = static_object(20, 1);
        let m = mdev(&[w], &hand, &obj, &[true; 20]).unwrap()[0];
        assert!((m - 0.001).abs() < 1e-7, "{m}");
        // A 50 mm jump between frames 9 and 10 is skipped when frame 10 is not valid.
        let hand = Frames::from_fn(20, 1, |t, _| {
            Vec3::new(
                0.0,
                t as f32 * 0.001 + if t >= 10 { 0.05 } else { 0.0 },
                0.0,
            )
        });
        let mut valid = [true; 20];
        valid[10] = false;
        let m = mdev(&[w], &hand, &obj, &valid).unwrap()[0];
        assert!((m - 0.001).abs() < 1e-7, "{m}");
        // No valid pair: NaN.
        assert!(mdev(&[w], &hand, &obj, &[false; 20]).unwrap()[0].is_nan());
        // A window outside the sequence is an error.
        let bad = Window { end: 20, ..w };
        assert!(mdev(&[bad], &hand, &obj, &[true; 20]).is_err());
    }
}
