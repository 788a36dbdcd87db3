//! Plausibility of a sample's geometry and camera: what is refused (numbers that are finite
//! but cannot describe a photographed grasp, and that would otherwise become infinite crops,
//! scales or losses) and what is only warned about.
//!
//! Bounds, and why:
//! * focal length between 0.05 and 1000 image sides: a field of view between about 0.06° and
//!   170°. Published EC-fit's camera (WiLoR's f = 5000 at 256 px, scaled to the frame) is
//!   about 20 sides, well inside.
//! * the principal point within one image size of the image.
//! * the hand within 100 m of the camera (a MANO translation or a mesh vertex), and in front
//!   of it; the object template within 10 m of its origin.
//! * a visible hand: the hand mask is not empty (stage 3 fits its silhouette to it).

use super::sample::{HandInit, HandMesh, Sample};
use crate::error::{Error, Result};

/// Farthest plausible hand from the camera (metres).
pub const MAX_HAND_DISTANCE_M: f32 = 100.0;
/// Largest plausible template coordinate (metres from the template's origin).
pub const MAX_TEMPLATE_EXTENT_M: f32 = 10.0;

/// Whether two image sizes have the same aspect ratio within 1 %.
pub fn same_aspect(w0: usize, h0: usize, w1: usize, h1: usize) -> bool {
    if w0 == 0 || h0 == 0 || w1 == 0 || h1 == 0 {
        return false;
    }
    let r = (w0 as f64 / h0 as f64) / (w1 as f64 / h1 as f64);
    (r - 1.0).abs() <= 0.01
}

/// Refuses what cannot be a real sample, naming the field.
pub fn check(s: &Sample) -> Result<()> {
    let c = &s.camera;
    let side = c.width.max(c.height) as f32;
    for (n, f) in [("fx", c.fx), ("fy", c.fy)] {
        if !(f.is_finite() && f >= 0.05 * side && f <= 1000.0 * side) {
            return Err(Error::Invalid(format!(
                "camera.{n} = {f} px is implausible for a {}×{} image (expected 0.05 to 1000 \
                 image sides: a field of view between 170° and 0.06°)",
                c.width, c.height
            )));
        }
    }
    let (w, h) = (c.width as f32, c.height as f32);
    if !(c.cx >= -w && c.cx <= 2.0 * w && c.cy >= -h && c.cy <= 2.0 * h) {
        return Err(Error::Invalid(format!(
            "camera principal point ({}, {}) is more than an image size outside the {}×{} image",
            c.cx, c.cy, c.width, c.height
        )));
    }
    if s.hand_mask.area() == 0 {
        return Err(Error::Invalid(
            "masks.hand is empty: the hand must be visible (stage 3 fits its silhouette)".into(),
        ));
    }
    match &s.hand {
        HandInit::Mano(m) => {
            let d = m.transl.iter().map(|x| x * x).sum::<f32>().sqrt();
            if d.is_nan() || d > MAX_HAND_DISTANCE_M {
                return Err(Error::Invalid(format!(
                    "hand.mano.transl is {d} m from the camera (more than {MAX_HAND_DISTANCE_M} m)"
                )));
            }
        }
        HandInit::Mesh(HandMesh { vertices: v, .. }) => {
            let far = v.chunks_exact(3).position(|p| {
                let d = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
                !(d <= MAX_HAND_DISTANCE_M && p[2] > 0.0)
            });
            if let Some(i) = far {
                return Err(Error::Invalid(format!(
                    "hand.mesh vertex {i} at {:?} is behind the camera or more than \
                     {MAX_HAND_DISTANCE_M} m away",
                    &v[3 * i..3 * i + 3]
                )));
            }
        }
    }
    let far = s
        .object
        .mesh
        .vertices
        .iter()
        .position(|p| !p.iter().all(|x| x.abs() <= MAX_TEMPLATE_EXTENT_M));
    if let Some(i) = far {
        return Err(Error::Invalid(format!(
            "object template vertex {i} at {:?} is more than {MAX_TEMPLATE_EXTENT_M} m from the \
             template's origin",
            s.object.mesh.vertices[i]
        )));
    }
    Ok(())
}

/// Suspicious but possible: a hand or object mask covering almost the whole image (inverted?),
/// a hand mask of a few pixels.
pub fn warnings(s: &Sample) -> Vec<String> {
    let mut w = Vec::new();
    let pixels = (s.hand_mask.width * s.hand_mask.height).max(1);
    for (name, m) in [("hand", &s.hand_mask), ("object", &s.object_mask)] {
        let share = m.area() as f64 / pixels as f64;
        if share > 0.9 {
            w.push(format!(
                "masks.{name} covers {:.0} % of the image: is it inverted?",
                100.0 * share
            ));
        }
    }
    if s.hand_mask.area() < 20 {
        w.push(format!(
            "masks.hand has only {} pixels: the hand terms of stage 3 will be noisy",
            s.hand_mask.area()
        ));
    }
    w
}
