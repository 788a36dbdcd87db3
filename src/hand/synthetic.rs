//! A synthetic, MANO-structured hand: the repository's stand-in for the licensed MANO model.
//!
//! [`synthetic_hand`] builds, from a handful of design numbers and no randomness, a
//! [`ManoModel`] with exactly MANO's sizes (778 vertices, 1538 faces, 16 joints in MANO's order,
//! 10 shape directions, 135 pose features) so that everything downstream of a MANO file can run
//! and be tested without the licensed model. It is hand-shaped, but it is not MANO: its vertex
//! ids mean nothing except for the 16 wrist-opening vertices of
//! [`WRIST_SEAL_FACES`] and the 5 fingertip vertices of [`FINGERTIP_VERTS`], which are where
//! MANO has them topologically (the opening's rim, the tip-most vertex of each finger).
//!
//! # Frame and units (right hand)
//!
//! Metres. The axes are MANO's right hand in its flat rest pose (as in the official template):
//! the fingers point along **−x**, the palm faces **−y** (the back of the hand is +y), and the
//! thumb is on the **+z** side — a right-handed hand in a right-handed frame, since
//! thumb side = finger direction × palm normal. Unlike MANO, whose wrist joint sits at about
//! (0.096, 0.006, 0.006), the **wrist joint is at the origin**: the wrist opening is a
//! 16-vertex ellipse (0.058 m across in z, 0.035 m in y) in the plane x = 0 centred on it, and
//! the hand occupies −0.190 ≤ x ≤ 0.
//!
//! Internally the geometry is designed in "hand coordinates" `(s, h, w)` = (distance from the
//! wrist along the fingers, height towards the back of the hand, distance towards the thumb) =
//! (−x, y, z).
//!
//! # Geometry
//!
//! * Palm: a rounded slab, 0.089 m wide at its widest, 0.030 m thick at mid-palm (0.024 m at
//!   the knuckles), from the wrist (s = 0) to the knuckle row (s = 0.078–0.096, following the
//!   knuckles' arc).
//! * Four fingers: elliptic tubes (thickness 0.85 × width) with rounded tips, spread a few
//!   degrees, three segments each (lengths in the `DIGITS` table); the middle fingertip is at
//!   s = 0.190.
//! * Thumb: a tube leaving the palm's palmar-radial edge near the wrist (the thenar region),
//!   pointing 50° away from the fingers and bending towards them, tip at s ≈ 0.10, w ≈ 0.09.
//! * Joints (MANO order: wrist, index, middle, pinky, ring, thumb — 3 each): the wrist at the
//!   origin, each finger's MCP inside the palm 4 mm short of where the finger leaves it, PIP
//!   and DIP on the finger axis, the thumb's first joint (MANO's "thumb1", roughly the CMC)
//!   inside the thenar region. The `DIGITS` table holds the numbers.
//!
//! # Mesh
//!
//! A closed genus-0 surface: the wrist ellipse, one transition ring, six palm cross-sections
//! of 30 vertices, a quad-grid cap over the knuckle row with four 8-vertex holes, one 8-vertex
//! hole on the palm's side for the thumb, and a tube of 10-vertex rings ending in a pole (the
//! fingertip vertex) stitched to each hole. Removing the 14 faces that close the wrist ellipse
//! leaves MANO's open 1538-face mesh: closed genus 0 with V = 778 has F = 2V − 4 = 1552 =
//! 1538 + 14. The transition ring takes whatever vertex budget is left, so the count is exact.
//! The vertices are built in a natural order and then renumbered: the wrist ellipse gets the 16
//! ids of the seal faces' rim, in the order that makes [`WRIST_SEAL_FACES`] (right) or its
//! reverse (left, see [`wrist_seal_faces`]) close the surface with outward normals, and each
//! fingertip pole gets its [`FINGERTIP_VERTS`] id; all other vertices keep their order.
//!
//! # Model arrays
//!
//! * `j_regressor`: each joint is a maximum-entropy convex combination of the nearby vertices
//!   of its digit (Gaussian prior, σ = 6 mm) that reproduces the designed joint position
//!   exactly; the wrist is the mean of the wrist ellipse.
//! * `weights`: each vertex belongs to the bone it lies on (a bone runs from a joint to its
//!   child, or to the fingertip), blended with a smoothstep over ±5 mm around each joint along
//!   the digit; palm vertices belong to the wrist except near a knuckle, where they blend into
//!   the nearest digit's first joint.
//! * `shapedirs` (metres per unit β): β0 scales the hand about the wrist (v · 0.01); β1 lengthens
//!   the digits (6 % per unit); β2 widens the palm (6 % per unit, digits carried along);
//!   β3 thickens the digits (12 % of their radius per unit); β4–β9 are smooth deterministic
//!   sine fields of at most 2 mm per coordinate.
//! * `posedirs`: zero (no pose correctives). `hands_components`: the 45 × 45 identity.
//! * `hands_mean`: a gentle relaxed curl — flexion about each bone's flexion axis (see
//!   [`flexion_axes`]) of 0.15 / 0.22 / 0.12 rad at the finger MCP / PIP / DIP joints and
//!   0.10 / 0.15 / 0.12 rad at the thumb's three joints.
//!
//! # Left hand
//!
//! The left hand is the right one mirrored through the plane x = 0, as MANO's left hand is:
//! vertex and joint x negated, shapedirs' x components negated, every face's winding reversed
//! (a mirror turns outward normals inward), and the axis-angle mean pose mirrored as a
//! pseudo-vector ((x, y, z) → (x, −y, −z)). The seal faces have fixed vertex ids, so they must
//! be reversed too: [`WRIST_SEAL_FACES`] closes the right hand; [`wrist_seal_faces`] gives the
//! seal for either side and [`closed_faces`] the closed surface.

use crate::hand::model::{
    ManoModel, Side, FINGERTIP_VERTS, NUM_BETAS, NUM_FACES, NUM_JOINTS, NUM_POSE_FEATURES,
    NUM_VERTS, WRIST_SEAL_FACES,
};

/// `source` of the synthetic right hand.
const SOURCE_RIGHT: &str = "synthetic right hand (hopgpu stand-in, not MANO)";
/// `source` of the synthetic left hand.
const SOURCE_LEFT: &str = "synthetic left hand (hopgpu stand-in, not MANO)";

/// MANO's kinematic tree: wrist, then index, middle, pinky, ring and thumb chains of 3.
const PARENTS: [Option<usize>; NUM_JOINTS] = [
    None,
    Some(0),
    Some(1),
    Some(2),
    Some(0),
    Some(4),
    Some(5),
    Some(0),
    Some(7),
    Some(8),
    Some(0),
    Some(10),
    Some(11),
    Some(0),
    Some(13),
    Some(14),
];

// ---------------------------------------------------------------------------------------------
// Design numbers (metres, hand coordinates (s, h, w) = (along the fingers, dorsal, radial)).
// ---------------------------------------------------------------------------------------------

/// One digit as designed, in hand coordinates.
struct DigitDesign {
    /// First joint (finger MCP, thumb CMC): (s, h, w) (m).
    base: [f64; 3],
    /// Direction of each of the three bones (s, h, w), not necessarily unit.
    dirs: [[f64; 3]; 3],
    /// Bone lengths (m): first → second joint, second → third, third joint → fingertip.
    lengths: [f64; 3],
    /// Half-width of the digit (m) at its three joints and where the rounded tip begins.
    half_width: [f64; 4],
    /// Half-thickness / half-width of the elliptic cross-section.
    flat: f64,
    /// Towards the nail (the digit's "back"), (s, h, w); orthogonalised against the bone.
    back: [f64; 3],
    /// Towards which the digit flexes, (s, h, w); orthogonalised against the bone.
    palmar: [f64; 3],
}

/// The five digits in MANO's chain order: index, middle, pinky, ring, thumb (chain `c` owns
/// joints 1 + 3c, 2 + 3c, 3 + 3c). Fingers lie at h = −1 mm, spread ±3–7° about the middle
/// finger; their lengths are plausible adult ones (middle: 45 + 28 + 25 mm beyond an MCP 92 mm
/// from the wrist).
const DIGITS: [DigitDesign; 5] = [
    // Index.
    DigitDesign {
        base: [0.088, -0.001, 0.030],
        dirs: [[0.9986, 0.0, 0.0523]; 3],
        lengths: [0.040, 0.024, 0.022],
        half_width: [0.0095, 0.0088, 0.0080, 0.0074],
        flat: 0.85,
        back: [0.0, 1.0, 0.0],
        palmar: [0.0, -1.0, 0.0],
    },
    // Middle.
    DigitDesign {
        base: [0.092, -0.001, 0.0095],
        dirs: [[1.0, 0.0, 0.0]; 3],
        lengths: [0.045, 0.028, 0.025],
        half_width: [0.0098, 0.0091, 0.0083, 0.0076],
        flat: 0.85,
        back: [0.0, 1.0, 0.0],
        palmar: [0.0, -1.0, 0.0],
    },
    // Pinky.
    DigitDesign {
        base: [0.080, -0.002, -0.030],
        dirs: [[0.9925, 0.0, -0.1219]; 3],
        lengths: [0.032, 0.020, 0.021],
        half_width: [0.0082, 0.0076, 0.0070, 0.0064],
        flat: 0.85,
        back: [0.0, 1.0, 0.0],
        palmar: [0.0, -1.0, 0.0],
    },
    // Ring.
    DigitDesign {
        base: [0.088, -0.001, -0.011],
        dirs: [[0.9986, 0.0, -0.0523]; 3],
        lengths: [0.042, 0.027, 0.023],
        half_width: [0.0092, 0.0086, 0.0078, 0.0071],
        flat: 0.85,
        back: [0.0, 1.0, 0.0],
        palmar: [0.0, -1.0, 0.0],
    },
    // Thumb: leaves the thenar region at 50° from the fingers, bending towards them; its pad
    // faces the palm side and the index finger, so it flexes that way.
    DigitDesign {
        base: [0.025, -0.007, 0.028],
        dirs: [
            [0.64, -0.10, 0.76],
            [0.81, -0.12, 0.57],
            [0.87, -0.12, 0.47],
        ],
        lengths: [0.040, 0.031, 0.027],
        half_width: [0.0125, 0.0105, 0.0095, 0.0088],
        flat: 0.85,
        back: [0.0, 0.8, 0.6],
        palmar: [0.0, -1.0, -0.7],
    },
];

/// Chain index of the thumb in [`DIGITS`].
const THUMB: usize = 4;
/// Slot in [`FINGERTIP_VERTS`] (thumb, index, middle, ring, pinky) of each chain.
const TIP_SLOT: [usize; 5] = [1, 2, 4, 3, 0];

/// Wrist opening: half-width (w) and half-thickness (h) of the ellipse at s = 0 (m).
const WRIST_AXES: (f64, f64) = (0.029, 0.0175);
/// Vertices on the wrist opening (fixed by [`WRIST_SEAL_FACES`]).
const WRIST_VERTS: usize = 16;
/// The transition ring between the wrist ellipse and the palm: (s, half-width, half-thickness).
const TRANSITION: (f64, f64, f64) = (0.011, 0.0340, 0.0170);

/// Columns of the knuckle-row cap: vertices per palm cross-section are `2 W + 4`.
const W: usize = 13;
/// Vertices per palm cross-section: a dorsal row of `W + 1`, one side vertex, a palmar row of
/// `W + 1`, the other side vertex.
const R: usize = 2 * W + 4;
/// The palm cross-sections short of the knuckle row: (s, half-width, half-thickness) (m).
const PALM_RINGS: [(f64, f64, f64); 5] = [
    (0.022, 0.0395, 0.0162),
    (0.036, 0.0435, 0.0155),
    (0.050, 0.0445, 0.0150),
    (0.063, 0.0445, 0.0143),
    (0.075, 0.0440, 0.0132),
];
/// Half-width and half-thickness of the knuckle-row cross-section (m).
const KNUCKLE_AXES: (f64, f64) = (0.0440, 0.0118);
/// Height of the palm's mid-plane and of the cap's middle row (m).
const PALM_MID_H: f64 = -0.001;
/// The knuckle row: (chain, first cap column) of each finger, index side first. A finger's
/// hole spans columns c, c + 1, c + 2 (its +w edge, centre and −w edge).
const FINGER_COLUMNS: [(usize, usize); 4] = [(0, 1), (1, 4), (3, 7), (2, 10)];
/// How far beyond its MCP joint a finger leaves the palm (m).
const CAP_OFFSET: f64 = 0.004;
/// Width of the palm beyond the index and pinky knuckles (m).
const CAP_MARGIN: f64 = 0.003;
/// The thumb's hole in the palm: palm cross-sections `i0 ..= i0 + 2` and perimeter positions
/// `k0 ..= k0 + 2` (palmar column 1, the palmar-radial corner, the radial side).
const THUMB_PATCH: (usize, usize, usize, usize) = (0, 2, 2 * W + 1, 2);

/// Vertices per digit cross-section.
const DIGIT_RING: usize = 10;
/// Longest spacing between digit cross-sections along the digit (m).
const DIGIT_SPACING: f64 = 0.0120;
/// Rings on each rounded fingertip between the last tube ring and the pole.
const TIP_RINGS: usize = 2;
/// Length of the rounded fingertip, relative to its half-width.
const TIP_ROUNDNESS: f64 = 0.95;

/// Skinning blends over ±this around each joint, along the digit (m).
const SKIN_BLEND: f64 = 0.005;
/// Palm vertices farther than this outside a digit's cross-section stay on the wrist (m).
const SKIN_LATERAL: f64 = 0.006;
/// How far towards the back or the palm a finger's knuckle reaches (m): the palm's thickness.
const PALM_REACH: f64 = 0.0165;

// ---------------------------------------------------------------------------------------------
// Small vector helpers (f64 throughout; the model is converted to f32 at the end).
// ---------------------------------------------------------------------------------------------

type V3 = [f64; 3];

fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn mul(a: V3, k: f64) -> V3 {
    [a[0] * k, a[1] * k, a[2] * k]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn unit(a: V3) -> V3 {
    mul(a, 1.0 / norm(a))
}
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}
/// The part of `v` orthogonal to the unit vector `d`, normalised.
fn orthonormal(v: V3, d: V3) -> V3 {
    unit(sub(v, mul(d, dot(v, d))))
}
/// 0 below 0, 1 above 1, C¹ in between.
fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}
/// Hand coordinates (along the fingers, dorsal, radial) → model xyz.
fn shw(p: [f64; 3]) -> V3 {
    [-p[0], p[1], p[2]]
}

// ---------------------------------------------------------------------------------------------
// Digits in model coordinates.
// ---------------------------------------------------------------------------------------------

/// A digit in model coordinates.
struct Digit {
    /// The three joints and the fingertip (the pole of the rounded tip).
    points: [V3; 4],
    /// Unit bone directions.
    dirs: [V3; 3],
    /// Distance along the digit of its joints and tip: 0, l1, l1 + l2, l1 + l2 + l3.
    at: [f64; 4],
    half_width: [f64; 4],
    flat: f64,
    back: V3,
    palmar: V3,
}

impl Digit {
    fn new(d: &DigitDesign) -> Digit {
        let dirs = d.dirs.map(|v| unit(shw(v)));
        let mut points = [shw(d.base); 4];
        let mut at = [0.0; 4];
        for k in 0..3 {
            points[k + 1] = add(points[k], mul(dirs[k], d.lengths[k]));
            at[k + 1] = at[k] + d.lengths[k];
        }
        Digit {
            points,
            dirs,
            at,
            half_width: d.half_width,
            flat: d.flat,
            back: shw(d.back),
            palmar: shw(d.palmar),
        }
    }

    /// Where the rounded tip begins (distance along the digit).
    fn tip_start(&self) -> f64 {
        self.at[3] - TIP_ROUNDNESS * self.half_width[3]
    }

    /// Bone holding distance `t` (0, 1 or 2; before the first joint counts as bone 0).
    fn bone(&self, t: f64) -> usize {
        if t < self.at[1] {
            0
        } else if t < self.at[2] {
            1
        } else {
            2
        }
    }

    /// The point on the digit's axis (a polyline through the joints) at distance `t`.
    fn point(&self, t: f64) -> V3 {
        let k = self.bone(t);
        add(self.points[k], mul(self.dirs[k], t - self.at[k]))
    }

    /// The axis direction at `t`, turned smoothly over ±4 mm around a bent joint so that
    /// neighbouring cross-sections do not cross.
    fn dir(&self, t: f64) -> V3 {
        const TURN: f64 = 0.004;
        for k in 1..3 {
            if (t - self.at[k]).abs() < TURN {
                let a = smoothstep((t - self.at[k] + TURN) / (2.0 * TURN));
                let d = add(mul(self.dirs[k - 1], 1.0 - a), mul(self.dirs[k], a));
                return unit(d);
            }
        }
        self.dirs[self.bone(t)]
    }

    /// Half-width of the digit at `t`: linear between the joints' values, with a 6 % knuckle
    /// swelling at the second and third joints.
    fn half_width_at(&self, t: f64) -> f64 {
        let knots = [self.at[0], self.at[1], self.at[2], self.tip_start()];
        let mut r = self.half_width[3];
        for k in 0..3 {
            if t < knots[k + 1] {
                let a = ((t - knots[k]) / (knots[k + 1] - knots[k])).clamp(0.0, 1.0);
                r = lerp(self.half_width[k], self.half_width[k + 1], a);
                break;
            }
        }
        let swell: f64 = (1..3)
            .map(|k| 0.06 * (-((t - self.at[k]) / 0.005).powi(2)).exp())
            .sum();
        r * (1.0 + swell)
    }

    /// The cross-section frame at `t`: (axis, width direction, nail direction). The width
    /// direction is chosen so that the ring (cos θ · width + sin θ · nail) runs right-handed
    /// about the axis, which makes [`Mesh::stitch`] produce outward faces.
    fn frame(&self, t: f64) -> (V3, V3, V3) {
        let d = self.dir(t);
        let n = orthonormal(self.back, d);
        (d, cross(n, d), n)
    }

    /// The flexion axis of bone `k`: rotating the bone about it by a positive angle curls the
    /// digit towards its palmar side.
    fn flexion_axis(&self, k: usize) -> V3 {
        let d = self.dirs[k];
        unit(cross(d, orthonormal(self.palmar, d)))
    }
}

// ---------------------------------------------------------------------------------------------
// Mesh building.
// ---------------------------------------------------------------------------------------------

/// What a vertex belongs to, for skinning, regression and shape directions.
#[derive(Clone, Copy, Debug)]
enum Part {
    /// Palm (and wrist).
    Palm,
    /// Digit `chain` at distance `t` along its axis from its first joint.
    Digit { chain: usize, t: f64 },
}

/// A triangle mesh under construction, in build order.
#[derive(Default)]
struct Mesh {
    pos: Vec<V3>,
    part: Vec<Part>,
    faces: Vec<[usize; 3]>,
}

impl Mesh {
    fn vertex(&mut self, p: V3, part: Part) -> usize {
        self.pos.push(p);
        self.part.push(part);
        self.pos.len() - 1
    }

    /// A quad whose corners `a b c d` run counter-clockwise seen from outside, split along its
    /// shorter diagonal.
    fn quad(&mut self, a: usize, b: usize, c: usize, d: usize) {
        let p = &self.pos;
        if norm(sub(p[a], p[c])) <= norm(sub(p[b], p[d])) {
            self.faces.push([a, b, c]);
            self.faces.push([a, c, d]);
        } else {
            self.faces.push([a, b, d]);
            self.faces.push([b, c, d]);
        }
    }

    /// Joins two closed loops that run the same way (right-handed about the direction from `a`
    /// to `b`) with a band of `a.len() + b.len()` outward triangles. `b` is first rotated to
    /// start at its vertex nearest `a[0]`; the band then advances along whichever loop is
    /// behind in fractional arc length, so loops of different sizes meet evenly.
    fn stitch(&mut self, a: &[usize], b: &[usize]) {
        let nearest = (0..b.len())
            .min_by(|&i, &j| {
                let di = norm(sub(self.pos[b[i]], self.pos[a[0]]));
                let dj = norm(sub(self.pos[b[j]], self.pos[a[0]]));
                di.total_cmp(&dj)
            })
            .unwrap_or(0);
        let b: Vec<usize> = (0..b.len()).map(|i| b[(nearest + i) % b.len()]).collect();
        let fa = self.arc_fractions(a);
        let fb = self.arc_fractions(&b);
        let (na, nb) = (a.len(), b.len());
        let (mut i, mut j) = (0, 0);
        while i < na || j < nb {
            if j == nb || (i < na && fa[i + 1] <= fb[j + 1]) {
                self.faces.push([a[i], a[(i + 1) % na], b[j % nb]]);
                i += 1;
            } else {
                self.faces.push([a[i % na], b[(j + 1) % nb], b[j]]);
                j += 1;
            }
        }
    }

    /// Cumulative arc length of a closed loop at each vertex, as a fraction of its perimeter,
    /// with 1 appended for the return to the start.
    fn arc_fractions(&self, lp: &[usize]) -> Vec<f64> {
        let mut f = vec![0.0];
        for i in 0..lp.len() {
            let step = norm(sub(self.pos[lp[(i + 1) % lp.len()]], self.pos[lp[i]]));
            f.push(f[i] + step);
        }
        let total = f[lp.len()];
        f.iter().map(|x| x / total).collect()
    }

    /// Closes a loop (right-handed about the direction towards `pole`) with a fan.
    fn fan(&mut self, lp: &[usize], pole: usize) {
        for i in 0..lp.len() {
            self.faces.push([lp[i], lp[(i + 1) % lp.len()], pole]);
        }
    }

    /// An elliptic ring of `n` vertices of digit `chain` at distance `t`, radii scaled by
    /// `scale`, its axis offset by `along` (used for the rounded tip).
    fn digit_ring(
        &mut self,
        dg: &Digit,
        chain: usize,
        t: f64,
        scale: f64,
        along: f64,
    ) -> Vec<usize> {
        let (d, a, b) = dg.frame(t);
        let centre = add(dg.point(t), mul(d, along));
        let rw = dg.half_width_at(t) * scale;
        let rb = rw * dg.flat;
        (0..DIGIT_RING)
            .map(|k| {
                let th = std::f64::consts::TAU * k as f64 / DIGIT_RING as f64;
                let p = add(centre, add(mul(a, rw * th.cos()), mul(b, rb * th.sin())));
                self.vertex(
                    p,
                    Part::Digit {
                        chain,
                        t: t + along,
                    },
                )
            })
            .collect()
    }

    /// Extrudes digit `chain` from `hole` (a loop in the palm running right-handed about the
    /// digit's direction): rings from `t_first` to the tip, the rounded tip, and the pole.
    /// Returns the pole's vertex id.
    fn digit(&mut self, dg: &Digit, chain: usize, hole: &[usize], t_first: f64) -> usize {
        let mut prev = hole.to_vec();
        for t in stations(t_first, dg) {
            let ring = self.digit_ring(dg, chain, t, 1.0, 0.0);
            self.stitch(&prev, &ring);
            prev = ring;
        }
        // The tip: an ellipsoidal cap from the last tube ring to the pole.
        let t_end = dg.tip_start();
        let len = dg.at[3] - t_end;
        for k in 1..=TIP_RINGS {
            let phi = std::f64::consts::FRAC_PI_2 * k as f64 / (TIP_RINGS + 1) as f64;
            let ring = self.digit_ring(dg, chain, t_end, phi.cos(), len * phi.sin());
            self.stitch(&prev, &ring);
            prev = ring;
        }
        let pole = self.vertex(dg.points[3], Part::Digit { chain, t: dg.at[3] });
        self.fan(&prev, pole);
        pole
    }
}

/// Distances along a digit of its tube cross-sections: from `t_first` to the start of the
/// rounded tip, with a ring exactly at each interior joint and no gap over [`DIGIT_SPACING`].
fn stations(t_first: f64, dg: &Digit) -> Vec<f64> {
    let keys = [t_first, dg.at[1], dg.at[2], dg.tip_start()];
    let mut out = vec![t_first];
    for w in keys.windows(2) {
        let n = ((w[1] - w[0]) / DIGIT_SPACING).ceil().max(1.0) as usize;
        out.extend((1..=n).map(|i| lerp(w[0], w[1], i as f64 / n as f64)));
    }
    out
}

/// Where [`seal_cycle`] starts: the rim vertex the synthetic hand's wrist ellipse begins at
/// (the first vertex of the strip seal it was designed with; kept so that its geometry did not
/// change when the seal became EC-fit's triangulation of the same rim).
const RIM_START: u32 = 92;

/// The seal faces' rim in the direction the seal traverses it, starting at [`RIM_START`]:
/// every surface face next to the rim must traverse it the other way.
fn seal_cycle() -> [u32; WRIST_VERTS] {
    let edges: Vec<(u32, u32)> = WRIST_SEAL_FACES
        .iter()
        .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
        .collect();
    let rim: Vec<(u32, u32)> = edges
        .iter()
        .copied()
        .filter(|&(a, b)| !edges.contains(&(b, a)))
        .collect();
    let mut cycle = [RIM_START; WRIST_VERTS];
    for k in 1..WRIST_VERTS {
        let from = cycle[k - 1];
        cycle[k] = rim.iter().find(|e| e.0 == from).map_or(from, |e| e.1);
    }
    cycle
}

/// The right hand in build order, before renumbering.
struct Built {
    mesh: Mesh,
    digits: Vec<Digit>,
    /// The wrist ellipse, right-handed about −x (the surface traverses it in this order).
    wrist: Vec<usize>,
    /// Pole (fingertip) of each chain.
    tips: [usize; 5],
}

/// A palm cross-section: its perimeter position `k` → vertex (`None` inside the thumb's hole).
type PalmRing = Vec<Option<usize>>;

fn build_mesh() -> Built {
    let digits: Vec<Digit> = DIGITS.iter().map(Digit::new).collect();
    let mut m = Mesh::default();

    // The wrist ellipse, right-handed about −x: from +z (θ = 0) towards +y.
    let ellipse = |m: &mut Mesh, n: usize, s: f64, aw: f64, ah: f64| -> Vec<usize> {
        (0..n)
            .map(|k| {
                let th = std::f64::consts::TAU * k as f64 / n as f64;
                m.vertex(shw([s, ah * th.sin(), aw * th.cos()]), Part::Palm)
            })
            .collect::<Vec<usize>>()
    };
    let wrist = ellipse(&mut m, WRIST_VERTS, 0.0, WRIST_AXES.0, WRIST_AXES.1);

    // The knuckle row: column w and s (cap columns run from the index side, +w, to −w).
    let mut kw = [0.0; W + 1];
    let mut ks = [0.0; W + 1];
    for &(chain, c) in &FINGER_COLUMNS {
        let d = &DIGITS[chain];
        let r = d.half_width[0];
        kw[c] = d.base[2] + r;
        kw[c + 1] = d.base[2];
        kw[c + 2] = d.base[2] - r;
        for s in &mut ks[c..c + 3] {
            *s = d.base[0] + CAP_OFFSET;
        }
    }
    kw[0] = kw[1] + CAP_MARGIN;
    ks[0] = ks[1] - 0.006;
    kw[W] = kw[W - 1] - CAP_MARGIN;
    ks[W] = ks[W - 1] - 0.006;
    let ks_max = ks.iter().copied().fold(f64::MIN, f64::max);

    // Palm cross-sections: rounded rectangles (superellipses) whose columns and s move from
    // even spacing near the wrist to the knuckle row's layout.
    let (i0, nr, k0, nk) = THUMB_PATCH;
    let in_thumb_hole = |i: usize, k: usize| i > i0 && i < i0 + nr && k > k0 && k < k0 + nk;
    let sections: Vec<(f64, f64, f64)> = PALM_RINGS
        .iter()
        .copied()
        .chain([(ks_max, KNUCKLE_AXES.0, KNUCKLE_AXES.1)])
        .collect();
    let n_rings = sections.len();
    let mut palm: Vec<PalmRing> = Vec::new();
    for (i, &(s0, aw, ah)) in sections.iter().enumerate() {
        let alpha = (i as f64 / (n_rings - 1) as f64).powf(1.5);
        let expo = lerp(2.5, 4.0, alpha);
        let column = |c: usize| -> (f64, f64, f64) {
            let even = aw * 0.95 * (1.0 - 2.0 * c as f64 / W as f64);
            let w = lerp(even, kw[c] * aw / KNUCKLE_AXES.0, alpha);
            let s = s0 + alpha * (ks[c] - ks_max);
            let rel = (w.abs() / aw).min(1.0);
            let prof = (1.0 - rel.powf(expo)).max(0.0).powf(1.0 / expo);
            (s, w, ah * prof)
        };
        let mut ring: PalmRing = vec![None; R];
        for (k, slot) in ring.iter_mut().enumerate() {
            if in_thumb_hole(i, k) {
                continue;
            }
            let p = if k <= W {
                let (s, w, h) = column(k);
                [s, PALM_MID_H + h, w]
            } else if k == W + 1 {
                [s0 + alpha * (ks[W] - 0.003 - ks_max), PALM_MID_H, -aw]
            } else if k < 2 * W + 3 {
                let (s, w, h) = column(2 * W + 2 - k);
                [s, PALM_MID_H - h, w]
            } else {
                [s0 + alpha * (ks[0] - 0.003 - ks_max), PALM_MID_H, aw]
            };
            *slot = Some(m.vertex(shw(p), Part::Palm));
        }
        palm.push(ring);
    }
    let at = |palm: &[PalmRing], i: usize, k: usize| palm[i][k % R].expect("palm vertex");

    // Bands between palm cross-sections, leaving out the thumb's patch.
    for i in 0..n_rings - 1 {
        for k in 0..R {
            let ku = (k + R - k0) % R;
            if i >= i0 && i < i0 + nr && ku < nk {
                continue;
            }
            let (a, b) = (at(&palm, i, k), at(&palm, i, k + 1));
            let (c, d) = (at(&palm, i + 1, k + 1), at(&palm, i + 1, k));
            m.quad(a, b, c, d);
        }
    }

    // The knuckle-row cap: a 3 × (W + 1) grid g(r, c) whose outer rows are the last palm
    // cross-section's dorsal and palmar rows and whose middle row is new, except at the two
    // side vertices. Each finger's 2 × 2 block of quads is left out (its centre vertex is never
    // made) and becomes the finger's 8-vertex hole.
    let last = n_rings - 1;
    let mut mid: Vec<Option<usize>> = vec![None; W + 1];
    mid[0] = Some(at(&palm, last, 2 * W + 3));
    mid[W] = Some(at(&palm, last, W + 1));
    let centre_col = |c: usize| FINGER_COLUMNS.iter().any(|&(_, fc)| c == fc + 1);
    for (c, slot) in mid.iter_mut().enumerate().take(W).skip(1) {
        if !centre_col(c) {
            *slot = Some(m.vertex(shw([ks[c] + 0.002, PALM_MID_H, kw[c]]), Part::Palm));
        }
    }
    let g = |palm: &[PalmRing], r: usize, c: usize| -> usize {
        match r {
            0 => at(palm, last, c),
            1 => mid[c].expect("cap vertex"),
            _ => at(palm, last, 2 * W + 2 - c),
        }
    };
    let in_finger = |c: usize| FINGER_COLUMNS.iter().any(|&(_, fc)| c >= fc && c < fc + 2);
    for r in 0..2 {
        for c in (0..W).filter(|&c| !in_finger(c)) {
            let q = [
                g(&palm, r, c),
                g(&palm, r, c + 1),
                g(&palm, r + 1, c + 1),
                g(&palm, r + 1, c),
            ];
            m.quad(q[0], q[1], q[2], q[3]);
        }
    }

    // Fingers, extruded from their holes (which run as the left-out quads did).
    let mut tips = [0; 5];
    for &(chain, c) in &FINGER_COLUMNS {
        let hole = [
            g(&palm, 0, c),
            g(&palm, 0, c + 1),
            g(&palm, 0, c + 2),
            g(&palm, 1, c + 2),
            g(&palm, 2, c + 2),
            g(&palm, 2, c + 1),
            g(&palm, 2, c),
            g(&palm, 1, c),
        ];
        tips[chain] = m.digit(&digits[chain], chain, &hole, CAP_OFFSET + 0.005);
    }

    // The thumb, extruded from the palm patch's boundary (again in the patch's own order).
    let mut hole = Vec::new();
    hole.extend((0..nk).map(|j| at(&palm, i0, k0 + j)));
    hole.extend((0..nr).map(|i| at(&palm, i0 + i, k0 + nk)));
    hole.extend((0..nk).map(|j| at(&palm, i0 + nr, k0 + nk - j)));
    hole.extend((0..nr).map(|i| at(&palm, i0 + nr - i, k0)));
    let thumb = &digits[THUMB];
    let centroid = mul(
        hole.iter().fold([0.0; 3], |acc, &v| add(acc, m.pos[v])),
        1.0 / hole.len() as f64,
    );
    let t_hole = dot(sub(centroid, thumb.points[0]), thumb.dirs[0]);
    tips[THUMB] = m.digit(thumb, THUMB, &hole, t_hole + 0.008);

    // The transition ring takes the vertices left over, so that the total is MANO's.
    let n_transition = NUM_VERTS - m.pos.len();
    assert!(
        (WRIST_VERTS..=2 * R).contains(&n_transition),
        "synthetic hand design: {n_transition} vertices left for the wrist transition ring"
    );
    let transition = ellipse(
        &mut m,
        n_transition,
        TRANSITION.0,
        TRANSITION.1,
        TRANSITION.2,
    );
    let ring0: Vec<usize> = (0..R).map(|k| at(&palm, 0, k)).collect();
    m.stitch(&wrist, &transition);
    m.stitch(&transition, &ring0);

    Built {
        mesh: m,
        digits,
        wrist,
        tips,
    }
}

// ---------------------------------------------------------------------------------------------
// Model arrays.
// ---------------------------------------------------------------------------------------------

/// Designed joint positions (wrist at the origin, then the chains' joints).
fn joint_positions(digits: &[Digit]) -> [V3; NUM_JOINTS] {
    let mut j = [[0.0; 3]; NUM_JOINTS];
    for (c, dg) in digits.iter().enumerate() {
        for k in 0..3 {
            j[1 + 3 * c + k] = dg.points[k];
        }
    }
    j
}

/// The digit a palm vertex is nearest to (by distance to its first bone): (chain, distance
/// along the digit from its first joint, how far the vertex lies outside the digit's
/// cross-section seen from the first bone: across the digit beyond its half-width, or towards
/// its nail or pad beyond its reach, which for a finger is the palm's thickness).
fn nearest_digit(p: V3, digits: &[Digit]) -> (usize, f64, f64) {
    let mut best = (0, 0.0, f64::MAX);
    let mut best_seg = f64::MAX;
    for (c, dg) in digits.iter().enumerate() {
        let rel = sub(p, dg.points[0]);
        let t = dot(rel, dg.dirs[0]);
        let along = t.clamp(0.0, dg.at[1]);
        let seg = norm(sub(rel, mul(dg.dirs[0], along)));
        if seg < best_seg {
            best_seg = seg;
            let (_, across, nail) = dg.frame(0.0);
            // 1 mm of slack: the fingers' splay tilts their holes' sides off the axis.
            let r = dg.half_width[0] + 0.001;
            let reach = if c == THUMB { r * dg.flat } else { PALM_REACH };
            let outside = (dot(rel, across).abs() - r).max(dot(rel, nail).abs() - reach);
            best = (c, t, outside);
        }
    }
    best
}

/// Skinning weights of a digit point at distance `t` along chain `chain`: wrist, then the
/// chain's three joints, each owning its bone and blending with smoothsteps over
/// ±[`SKIN_BLEND`] around the joints (the differences telescope, so they sum to 1).
fn chain_weights(dg: &Digit, t: f64) -> [f64; 4] {
    let s = |x: f64| smoothstep((x + SKIN_BLEND) / (2.0 * SKIN_BLEND));
    let (a, b, c) = (s(t), s(t - dg.at[1]), s(t - dg.at[2]));
    [1.0 - a, a - b, b - c, c]
}

fn skin_weights(mesh: &Mesh, digits: &[Digit]) -> Vec<[f64; NUM_JOINTS]> {
    mesh.pos
        .iter()
        .zip(&mesh.part)
        .map(|(&p, part)| {
            let (chain, t, lateral) = match *part {
                Part::Digit { chain, t } => (chain, t, 1.0),
                Part::Palm => {
                    let (chain, t, outside) = nearest_digit(p, digits);
                    (chain, t, 1.0 - smoothstep(outside / SKIN_LATERAL))
                }
            };
            let cw = chain_weights(&digits[chain], t);
            let mut row = [0.0; NUM_JOINTS];
            row[0] = 1.0 - lateral * (1.0 - cw[0]);
            for k in 0..3 {
                row[1 + 3 * chain + k] = lateral * cw[k + 1];
            }
            row
        })
        .collect()
}

/// Non-negative weights summing to 1 over `pts` whose combination is `target`, as close to
/// `prior` as possible in relative entropy: w_i ∝ prior_i · exp(λ · (p_i − target)), with λ
/// found by Newton's method. `None` when `target` is not inside the points' convex hull.
fn maxent_weights(pts: &[V3], prior: &[f64], target: V3) -> Option<Vec<f64>> {
    // Fewer than four points span no volume around the target; ask for two rings' worth, so
    // that the joint is spread over its surroundings.
    if pts.len() < 2 * DIGIT_RING {
        return None;
    }
    let rel: Vec<V3> = pts.iter().map(|&p| sub(p, target)).collect();
    let eval = |lam: V3| -> (f64, Vec<f64>) {
        let e: Vec<f64> = rel
            .iter()
            .zip(prior)
            .map(|(r, k)| k.ln() + dot(lam, *r))
            .collect();
        let top = e.iter().copied().fold(f64::MIN, f64::max);
        let w: Vec<f64> = e.iter().map(|x| (x - top).exp()).collect();
        let sum: f64 = w.iter().sum();
        (top + sum.ln(), w.into_iter().map(|x| x / sum).collect())
    };
    let mut lam = [0.0; 3];
    for _ in 0..200 {
        let (f, w) = eval(lam);
        let mut g = [0.0; 3];
        let mut h = [[0.0; 3]; 3];
        for (wi, r) in w.iter().zip(&rel) {
            for a in 0..3 {
                g[a] += wi * r[a];
                for b in 0..3 {
                    h[a][b] += wi * r[a] * r[b];
                }
            }
        }
        if norm(g) < 1e-10 {
            return Some(w);
        }
        for a in 0..3 {
            for b in 0..3 {
                h[a][b] -= g[a] * g[b];
            }
            h[a][a] += 1e-12;
        }
        let step = solve3(h, g)?;
        // Backtrack until the (convex) objective decreases.
        let mut scale = 1.0;
        loop {
            let next = sub(lam, mul(step, scale));
            if eval(next).0 < f || scale < 1e-6 {
                lam = next;
                break;
            }
            scale *= 0.5;
        }
        if norm(lam) > 1e7 {
            return None;
        }
    }
    None
}

/// Solves the 3 × 3 system `m x = b` by Cramer's rule.
fn solve3(m: [[f64; 3]; 3], b: V3) -> Option<V3> {
    let det = dot(m[0], cross(m[1], m[2]));
    if det.abs() < 1e-300 {
        return None;
    }
    let col = |i: usize| [m[0][i], m[1][i], m[2][i]];
    let (c0, c1, c2) = (col(0), col(1), col(2));
    Some([
        dot(b, cross(c1, c2)) / det,
        dot(c0, cross(b, c2)) / det,
        dot(c0, cross(c1, b)) / det,
    ])
}

/// Joint regressor rows (build order): the wrist is the mean of the wrist ellipse; every other
/// joint a maximum-entropy combination of its digit's vertices near it.
fn regressor(b: &Built, joints: &[V3; NUM_JOINTS]) -> Vec<Vec<(usize, f64)>> {
    const SIGMA: f64 = 0.006;
    let m = &b.mesh;
    let mut rows: Vec<Vec<(usize, f64)>> = vec![b
        .wrist
        .iter()
        .map(|&v| (v, 1.0 / WRIST_VERTS as f64))
        .collect()];
    for (j, &target) in joints.iter().enumerate().skip(1) {
        let chain = (j - 1) / 3;
        let mine: Vec<usize> = (0..m.pos.len())
            .filter(|&v| match m.part[v] {
                Part::Digit { chain: c, .. } => c == chain,
                Part::Palm => nearest_digit(m.pos[v], &b.digits).0 == chain,
            })
            .collect();
        let row = [0.012, 0.016, 0.020, 0.025, 0.032, 0.045]
            .iter()
            .find_map(|&radius| {
                let near: Vec<usize> = mine
                    .iter()
                    .copied()
                    .filter(|&v| norm(sub(m.pos[v], target)) < radius)
                    .collect();
                let pts: Vec<V3> = near.iter().map(|&v| m.pos[v]).collect();
                let prior: Vec<f64> = pts
                    .iter()
                    .map(|&p| (-dot(sub(p, target), sub(p, target)) / (2.0 * SIGMA * SIGMA)).exp())
                    .collect();
                maxent_weights(&pts, &prior, target).map(|w| near.into_iter().zip(w).collect())
            });
        rows.push(
            row.unwrap_or_else(|| {
                panic!("synthetic hand design: joint {j} is outside its vertices")
            }),
        );
    }
    rows
}

/// Small deterministic pseudo-random numbers in [0, 1) (splitmix64), for the shape fields.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Shape directions (build order), indexed by vertex, coordinate and beta; metres per unit beta.
fn shape_dirs(
    mesh: &Mesh,
    digits: &[Digit],
    joints: &[V3; NUM_JOINTS],
    weights: &[[f64; NUM_JOINTS]],
) -> Vec<[[f64; NUM_BETAS]; 3]> {
    // β4–β9: per component, three plane waves of random direction and wavelength 0.1–0.3 m
    // whose amplitudes sum to 2 mm.
    let mut rng = SplitMix(0x5EED_CAFE_F00D_0001);
    let waves: Vec<Vec<[(V3, f64, f64); 3]>> = (4..NUM_BETAS)
        .map(|_| {
            (0..3)
                .map(|_| {
                    let amps = [rng.next() + 0.5, rng.next() + 0.5, rng.next() + 0.5];
                    let total: f64 = amps.iter().sum();
                    let mut comp = [([0.0; 3], 0.0, 0.0); 3];
                    for (wave, amp) in comp.iter_mut().zip(amps) {
                        let dir = unit([rng.next() - 0.5, rng.next() - 0.5, rng.next() - 0.5]);
                        let k = std::f64::consts::TAU / (0.1 + 0.2 * rng.next());
                        let phase = std::f64::consts::TAU * rng.next();
                        *wave = (mul(dir, k), phase, 0.002 * amp / total);
                    }
                    comp
                })
                .collect()
        })
        .collect();
    let bone_dir = |j: usize| digits[(j - 1) / 3].dirs[(j - 1) % 3];
    mesh.pos
        .iter()
        .zip(weights)
        .map(|(&p, w)| {
            let mut out = [[0.0; NUM_BETAS]; 3];
            let mut set = |beta: usize, v: V3| {
                for c in 0..3 {
                    out[c][beta] = v[c];
                }
            };
            // β0: uniform scale about the wrist (the origin), 1 % per unit.
            set(0, mul(p, 0.01));
            // β1: every bone 6 % longer per unit: a vertex moves with its joint, which slides
            // along the chain, plus its own stretch along its bone.
            let mut v1 = [0.0; 3];
            // β2: the palm 6 % wider per unit, the digits carried along with their bases.
            let mut digit_share = 0.0;
            let mut carried = 0.0;
            // β3: the digits 12 % thicker per unit (radially from their bones), fading in over
            // the first 15 mm of each digit so that the webs between the fingers stay put.
            let mut v3 = [0.0; 3];
            for (j, &wj) in w.iter().enumerate().skip(1) {
                if wj == 0.0 {
                    continue;
                }
                let (first, d) = (joints[1 + 3 * ((j - 1) / 3)], bone_dir(j));
                let rel = sub(p, joints[j]);
                let axial = dot(rel, d);
                let slide = add(sub(joints[j], first), mul(d, axial));
                v1 = add(v1, mul(slide, 0.06 * wj));
                digit_share += wj;
                carried += wj * first[2];
                let fade = smoothstep((digits[(j - 1) / 3].at[(j - 1) % 3] + axial) / 0.015);
                v3 = add(v3, mul(sub(rel, mul(d, axial)), 0.12 * wj * fade));
            }
            set(1, v1);
            set(2, [0.0, 0.0, 0.06 * ((1.0 - digit_share) * p[2] + carried)]);
            set(3, v3);
            for (i, beta) in waves.iter().enumerate() {
                let mut v = [0.0; 3];
                for (c, comp) in beta.iter().enumerate() {
                    v[c] = comp
                        .iter()
                        .map(|(k, ph, a)| a * (dot(*k, p) + ph).sin())
                        .sum();
                }
                set(4 + i, v);
            }
            out
        })
        .collect()
}

/// Flexion angles of the mean pose (rad) at each chain's three joints (fingers, thumb).
const MEAN_CURL: [[f64; 3]; 2] = [[0.15, 0.22, 0.12], [0.10, 0.15, 0.12]];

/// The flexion axis of each non-root joint (joints 1–15, unit, model coordinates): a positive
/// rotation about it (axis-angle, in the rest frame as MANO's pose parameters are) curls that
/// joint's bone towards the palm. For the right hand's fingers it is close to +z.
pub fn flexion_axes(side: Side) -> [[f32; 3]; NUM_JOINTS - 1] {
    let digits: Vec<Digit> = DIGITS.iter().map(Digit::new).collect();
    let mut out = [[0.0; 3]; NUM_JOINTS - 1];
    for (j, axis) in out.iter_mut().enumerate() {
        let a = digits[j / 3].flexion_axis(j % 3);
        // A mirror maps a rotation vector (a pseudo-vector) to (x, −y, −z).
        let a = match side {
            Side::Right => a,
            Side::Left => [a[0], -a[1], -a[2]],
        };
        *axis = a.map(|x| x as f32);
    }
    out
}

/// The 14 faces that close the wrist opening of the synthetic hand of `side`, oriented like the
/// rest of its surface: [`WRIST_SEAL_FACES`] for the right hand, each reversed for the left
/// (whose faces are the right's mirrored, hence reversed).
pub fn wrist_seal_faces(side: Side) -> [[u32; 3]; 14] {
    match side {
        Side::Right => WRIST_SEAL_FACES,
        Side::Left => WRIST_SEAL_FACES.map(|[a, b, c]| [a, c, b]),
    }
}

/// The model's faces plus the seal: a closed, consistently outward surface. (Delegates to
/// [`ManoModel::closed_faces`], which orients the seal from the mesh; for the synthetic hands
/// that equals [`wrist_seal_faces`] of the side, as the tests check.)
pub fn closed_faces(model: &ManoModel) -> Vec<[u32; 3]> {
    model.closed_faces()
}

/// The synthetic right hand, or the left one (its mirror image through x = 0). Named as
/// synthetic (`source` "synthetic right hand (hopgpu stand-in, not MANO)" or "… left …"),
/// `synthetic` = true. See the module documentation for the frame, geometry and arrays.
pub fn synthetic_hand(side: Side) -> ManoModel {
    let built = build_mesh();
    let mesh = &built.mesh;
    let n = mesh.pos.len();
    assert_eq!(n, NUM_VERTS);

    // Renumbering: wrist rim → the seal's ids (the surface traverses the rim as
    // wrist[0] → wrist[1] → …, so the seal must traverse it backwards: wrist[k] gets
    // cycle[−k]); fingertip poles → their ids; everything else in build order.
    let cycle = seal_cycle();
    let mut new_id: Vec<Option<u32>> = vec![None; n];
    for (k, &v) in built.wrist.iter().enumerate() {
        new_id[v] = Some(cycle[(WRIST_VERTS - k) % WRIST_VERTS]);
    }
    for (chain, &v) in built.tips.iter().enumerate() {
        new_id[v] = Some(FINGERTIP_VERTS[TIP_SLOT[chain]] as u32);
    }
    let mut taken = vec![false; n];
    for id in new_id.iter().flatten() {
        taken[*id as usize] = true;
    }
    let mut free = (0..n as u32).filter(|&i| !taken[i as usize]);
    let new_id: Vec<usize> = new_id
        .into_iter()
        .map(|id| id.unwrap_or_else(|| free.next().expect("enough ids")) as usize)
        .collect();

    let joints = joint_positions(&built.digits);
    let weights = skin_weights(mesh, &built.digits);
    let regress = regressor(&built, &joints);
    let shapes = shape_dirs(mesh, &built.digits, &joints, &weights);

    let mut v_template = vec![0.0f32; NUM_VERTS * 3];
    let mut skin = vec![0.0f32; NUM_VERTS * NUM_JOINTS];
    let mut shapedirs = vec![0.0f32; NUM_VERTS * 3 * NUM_BETAS];
    for v in 0..n {
        let i = new_id[v];
        for c in 0..3 {
            v_template[3 * i + c] = mesh.pos[v][c] as f32;
            for (beta, &x) in shapes[v][c].iter().enumerate() {
                shapedirs[(3 * i + c) * NUM_BETAS + beta] = x as f32;
            }
        }
        for (j, &x) in weights[v].iter().enumerate() {
            skin[i * NUM_JOINTS + j] = x as f32;
        }
    }
    let mut j_regressor = vec![0.0f32; NUM_JOINTS * NUM_VERTS];
    for (j, row) in regress.iter().enumerate() {
        for &(v, w) in row {
            j_regressor[j * NUM_VERTS + new_id[v]] = w as f32;
        }
    }
    let faces: Vec<[u32; 3]> = mesh
        .faces
        .iter()
        .map(|f| f.map(|v| new_id[v] as u32))
        .collect();
    assert_eq!(faces.len(), NUM_FACES);

    let axes = flexion_axes(Side::Right);
    let mut hands_mean = vec![0.0f32; 45];
    for (j, axis) in axes.iter().enumerate() {
        let angle = MEAN_CURL[usize::from(j / 3 == THUMB)][j % 3] as f32;
        for c in 0..3 {
            hands_mean[3 * j + c] = axis[c] * angle;
        }
    }
    let mut hands_components = vec![0.0f32; 45 * 45];
    for i in 0..45 {
        hands_components[i * 45 + i] = 1.0;
    }

    let right = ManoModel {
        source: SOURCE_RIGHT.to_string(),
        side: Side::Right,
        synthetic: true,
        v_template,
        shapedirs,
        posedirs: vec![0.0; NUM_VERTS * 3 * NUM_POSE_FEATURES],
        j_regressor,
        weights: skin,
        parents: PARENTS,
        faces,
        hands_components,
        hands_mean,
    };
    match side {
        Side::Right => right,
        Side::Left => mirror(right),
    }
}

/// The left hand: the right one mirrored through x = 0 (see the module documentation).
fn mirror(mut m: ManoModel) -> ManoModel {
    m.source = SOURCE_LEFT.to_string();
    m.side = Side::Left;
    for v in m.v_template.chunks_exact_mut(3) {
        v[0] = -v[0];
    }
    for x in m.shapedirs.chunks_exact_mut(3 * NUM_BETAS) {
        for d in &mut x[..NUM_BETAS] {
            *d = -*d;
        }
    }
    for f in &mut m.faces {
        f.swap(1, 2);
    }
    for r in m.hands_mean.chunks_exact_mut(3) {
        r[1] = -r[1];
        r[2] = -r[2];
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn verts(m: &ManoModel) -> Vec<V3> {
        m.v_template
            .chunks_exact(3)
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64])
            .collect()
    }

    fn weight(m: &ManoModel, v: usize, j: usize) -> f64 {
        m.weights[v * NUM_JOINTS + j] as f64
    }

    /// The joint that dominates vertex `v`.
    fn dominant(m: &ManoModel, v: usize) -> usize {
        (0..NUM_JOINTS)
            .max_by(|&a, &b| weight(m, v, a).total_cmp(&weight(m, v, b)))
            .unwrap()
    }

    fn regressed_joints(m: &ManoModel) -> Vec<V3> {
        let v = verts(m);
        (0..NUM_JOINTS)
            .map(|j| {
                (0..NUM_VERTS).fold([0.0; 3], |acc, i| {
                    add(acc, mul(v[i], m.j_regressor[j * NUM_VERTS + i] as f64))
                })
            })
            .collect()
    }

    /// Designed joints of `side` (the left hand's mirrored).
    fn designed_joints(side: Side) -> [V3; NUM_JOINTS] {
        let digits: Vec<Digit> = DIGITS.iter().map(Digit::new).collect();
        let mut j = joint_positions(&digits);
        if side == Side::Left {
            for p in &mut j {
                p[0] = -p[0];
            }
        }
        j
    }

    fn rodrigues(r: V3) -> [V3; 3] {
        let th = norm(r);
        if th == 0.0 {
            return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        }
        let k = mul(r, 1.0 / th);
        let (s, c) = th.sin_cos();
        let kx = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
        let mut m = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let kk: f64 = (0..3).map(|l| kx[i][l] * kx[l][j]).sum();
                m[i][j] = f64::from(u8::from(i == j)) + s * kx[i][j] + (1.0 - c) * kk;
            }
        }
        m
    }

    fn mat_vec(m: &[V3; 3], v: V3) -> V3 {
        [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
    }

    fn mat_mat(a: &[V3; 3], b: &[V3; 3]) -> [V3; 3] {
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
            }
        }
        r
    }

    /// Standard MANO linear blend skinning (no pose correctives): global transforms along the
    /// chain, A_j = G_j with translation t_j − R_j J_j, v' = Σ_j w_j A_j v.
    fn lbs(m: &ManoModel, pose: &[V3; NUM_JOINTS]) -> Vec<V3> {
        let v = verts(m);
        let jt = regressed_joints(m);
        let mut rot = [[[0.0; 3]; 3]; NUM_JOINTS];
        let mut tr = [[0.0; 3]; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let r = rodrigues(pose[j]);
            match m.parents[j] {
                None => {
                    rot[j] = r;
                    tr[j] = jt[j];
                }
                Some(p) => {
                    rot[j] = mat_mat(&rot[p], &r);
                    tr[j] = add(tr[p], mat_vec(&rot[p], sub(jt[j], jt[p])));
                }
            }
        }
        v.iter()
            .enumerate()
            .map(|(i, &p)| {
                (0..NUM_JOINTS).fold([0.0; 3], |acc, j| {
                    let w = weight(m, i, j);
                    let a = add(mat_vec(&rot[j], sub(p, jt[j])), tr[j]);
                    add(acc, mul(a, w))
                })
            })
            .collect()
    }

    #[test]
    fn sizes_names_and_tree() {
        for side in [Side::Right, Side::Left] {
            let m = synthetic_hand(side);
            assert_eq!(m.side, side);
            assert!(m.synthetic);
            assert!(m.source.starts_with("synthetic"));
            assert!(m.source.contains("not MANO"));
            assert_eq!(m.v_template.len(), NUM_VERTS * 3);
            assert_eq!(m.shapedirs.len(), NUM_VERTS * 3 * NUM_BETAS);
            assert_eq!(m.posedirs.len(), NUM_VERTS * 3 * NUM_POSE_FEATURES);
            assert_eq!(m.j_regressor.len(), NUM_JOINTS * NUM_VERTS);
            assert_eq!(m.weights.len(), NUM_VERTS * NUM_JOINTS);
            assert_eq!(m.faces.len(), NUM_FACES);
            assert_eq!(m.hands_components.len(), 45 * 45);
            assert_eq!(m.hands_mean.len(), 45);
            assert_eq!(m.parents, PARENTS);
            assert!(m.faces.iter().flatten().all(|&v| (v as usize) < NUM_VERTS));
            assert!(m.v_template.iter().all(|x| x.is_finite()));
        }
        assert_eq!(synthetic_hand(Side::Right).source, SOURCE_RIGHT);
        assert_eq!(
            SOURCE_RIGHT,
            "synthetic right hand (hopgpu stand-in, not MANO)"
        );
    }

    #[test]
    fn closed_edge_manifold_and_outward_on_both_sides() {
        for side in [Side::Right, Side::Left] {
            let m = synthetic_hand(side);
            let v = verts(&m);
            let faces = closed_faces(&m);
            assert_eq!(faces.len(), 2 * NUM_VERTS - 4);
            let mut directed: HashMap<(u32, u32), usize> = HashMap::new();
            let mut used = vec![false; NUM_VERTS];
            let mut seen = std::collections::HashSet::new();
            for f in &faces {
                assert!(
                    f[0] != f[1] && f[1] != f[2] && f[2] != f[0],
                    "degenerate {f:?}"
                );
                let mut key = *f;
                key.sort_unstable();
                assert!(seen.insert(key), "duplicate face {f:?}");
                let area = norm(cross(
                    sub(v[f[1] as usize], v[f[0] as usize]),
                    sub(v[f[2] as usize], v[f[0] as usize]),
                ));
                assert!(area > 1e-10, "zero-area face {f:?}");
                for k in 0..3 {
                    used[f[k] as usize] = true;
                    *directed.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
                }
            }
            assert!(used.iter().all(|&u| u), "every vertex is on the surface");
            // Every undirected edge in exactly two faces, traversed in opposite directions.
            for (&(a, b), &n) in &directed {
                assert_eq!(
                    n, 1,
                    "{side:?}: edge {a}→{b} used {n} times in one direction"
                );
                assert_eq!(
                    directed.get(&(b, a)),
                    Some(&1),
                    "{side:?}: edge {a}→{b} unmatched"
                );
            }
            let edges = directed.len() / 2;
            assert_eq!(
                NUM_VERTS as i64 - edges as i64 + faces.len() as i64,
                2,
                "genus 0"
            );
            // Outward: positive signed volume, and the seal faces face away from the hand.
            let volume: f64 = faces
                .iter()
                .map(|f| {
                    let [a, b, c] = f.map(|i| v[i as usize]);
                    dot(a, cross(b, c)) / 6.0
                })
                .sum();
            assert!(volume > 2e-4, "{side:?}: signed volume {volume} m³");
            let out = if side == Side::Right { 1.0 } else { -1.0 };
            for f in wrist_seal_faces(side) {
                let [a, b, c] = f.map(|i| v[i as usize]);
                let n = unit(cross(sub(b, a), sub(c, a)));
                assert!(n[0] * out > 0.99, "{side:?}: seal face {f:?} normal {n:?}");
            }
        }
    }

    #[test]
    fn seal_rim_is_the_wrist_ellipse() {
        let m = synthetic_hand(Side::Right);
        let v = verts(&m);
        let cycle = seal_cycle();
        let mut sorted = cycle;
        sorted.sort_unstable();
        let mut expected: Vec<u32> = WRIST_SEAL_FACES.iter().flatten().copied().collect();
        expected.sort_unstable();
        expected.dedup();
        assert_eq!(
            sorted.to_vec(),
            expected,
            "the rim visits all 16 seal vertices"
        );
        for &id in &cycle {
            let p = v[id as usize];
            assert!(p[0].abs() < 1e-7, "rim vertex {id} at x = {}", p[0]);
            let e = (p[2] / WRIST_AXES.0).powi(2) + (p[1] / WRIST_AXES.1).powi(2);
            assert!((e - 1.0).abs() < 1e-5, "rim vertex {id} off the ellipse");
        }
        // The strip's ends (92 and 79) are the ellipse's ends across the wrist (±z), so the
        // seal's triangles are well shaped.
        assert!(v[92][2] > 0.028 && v[79][2] < -0.028);
    }

    #[test]
    fn fingertips_are_the_tip_most_vertices() {
        for side in [Side::Right, Side::Left] {
            let m = synthetic_hand(side);
            let v = verts(&m);
            let j = designed_joints(side);
            // Chain of each FINGERTIP_VERTS slot (thumb, index, middle, ring, pinky).
            for (slot, chain) in [(0, 4), (1, 0), (2, 1), (3, 3), (4, 2)] {
                let last = 3 + 3 * chain;
                let dir = unit(sub(v[FINGERTIP_VERTS[slot]], j[last]));
                let mine: Vec<usize> = (0..NUM_VERTS)
                    .filter(|&i| (last - 2..=last).contains(&dominant(&m, i)))
                    .collect();
                let tip = mine
                    .iter()
                    .copied()
                    .max_by(|&a, &b| {
                        dot(sub(v[a], j[last]), dir).total_cmp(&dot(sub(v[b], j[last]), dir))
                    })
                    .unwrap();
                assert_eq!(tip, FINGERTIP_VERTS[slot], "{side:?} chain {chain}");
                assert_eq!(weight(&m, tip, last), 1.0);
                // The tip lies straight on along the last bone.
                let bone = Digit::new(&DIGITS[chain]).dirs[2];
                let bone = if side == Side::Left {
                    [-bone[0], bone[1], bone[2]]
                } else {
                    bone
                };
                assert!(
                    dot(dir, bone) > 0.999,
                    "{side:?} chain {chain}: tip off the axis"
                );
            }
        }
    }

    #[test]
    fn hand_dimensions_and_frame() {
        let m = synthetic_hand(Side::Right);
        let v = verts(&m);
        assert!(
            v.iter().all(|p| p[0] <= 1e-7),
            "the hand lies at x ≤ 0, wrist at 0"
        );
        // Wrist to middle fingertip ≈ 0.19 m along −x; the middle finger is the longest.
        let middle_tip = v[FINGERTIP_VERTS[2]];
        assert!(
            (middle_tip[0] + 0.19).abs() < 0.005,
            "middle tip at {middle_tip:?}"
        );
        let min_x = v.iter().map(|p| p[0]).fold(f64::MAX, f64::min);
        assert_eq!(min_x, middle_tip[0]);
        // Palm: width ≈ 0.085–0.09 m (z), thickness ≈ 0.03 m (y) at mid-palm.
        let palm: Vec<V3> = (0..NUM_VERTS)
            .filter(|&i| weight(&m, i, 0) == 1.0 && v[i][0] < -0.045 && v[i][0] > -0.07)
            .map(|i| v[i])
            .collect();
        let extent = |c: usize| {
            let lo = palm.iter().map(|p| p[c]).fold(f64::MAX, f64::min);
            let hi = palm.iter().map(|p| p[c]).fold(f64::MIN, f64::max);
            hi - lo
        };
        assert!(
            (0.082..0.092).contains(&extent(2)),
            "palm width {}",
            extent(2)
        );
        assert!(
            (0.027..0.033).contains(&extent(1)),
            "palm thickness {}",
            extent(1)
        );
        // A right hand: fingers along −x, palm towards −y, thumb on +z = (−x) × (−y).
        let j = regressed_joints(&m);
        assert!(
            j[4][0] < -0.08 && j[4][2].abs() < 0.015,
            "middle MCP {:?}",
            j[4]
        );
        assert!(j[1][2] > j[4][2] && j[4][2] > j[10][2] && j[10][2] > j[7][2]);
        assert!(v[FINGERTIP_VERTS[0]][2] > 0.07, "thumb tip on the +z side");
        assert!(
            j[13][1] < 0.0 && v[FINGERTIP_VERTS[0]][1] < 0.0,
            "thumb on the palm side"
        );
    }

    #[test]
    fn joints_regress_to_the_knuckles() {
        for side in [Side::Right, Side::Left] {
            let m = synthetic_hand(side);
            for row in m.j_regressor.chunks_exact(NUM_VERTS) {
                assert!(row.iter().all(|&w| w >= 0.0));
                let sum: f32 = row.iter().sum();
                assert!((sum - 1.0).abs() < 1e-5, "row sums to {sum}");
                assert!(
                    row.iter().filter(|&&w| w > 0.0).count() >= 8,
                    "spread over a ring"
                );
            }
            let j = regressed_joints(&m);
            let design = designed_joints(side);
            for k in 0..NUM_JOINTS {
                let err = norm(sub(j[k], design[k]));
                assert!(err < 1e-4, "{side:?} joint {k} regresses {err} m off");
            }
            assert_eq!(design[0], [0.0; 3], "the wrist joint is at the origin");
        }
    }

    #[test]
    fn skinning_weights_follow_the_bones() {
        let m = synthetic_hand(Side::Right);
        let v = verts(&m);
        let j = designed_joints(Side::Right);
        let digits: Vec<Digit> = DIGITS.iter().map(Digit::new).collect();
        for i in 0..NUM_VERTS {
            let row = &m.weights[i * NUM_JOINTS..(i + 1) * NUM_JOINTS];
            assert!(row.iter().all(|&w| w >= 0.0));
            assert!((row.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        }
        let mut checked = 0;
        for (c, dg) in digits.iter().enumerate() {
            for k in 0..3 {
                let joint = 1 + 3 * c + k;
                let (start, end) = (dg.points[k], dg.points[k + 1]);
                let len = dg.at[k + 1] - dg.at[k];
                let dir = unit(sub(end, start));
                for (i, &p) in v.iter().enumerate() {
                    let t = dot(sub(p, start), dir);
                    let radial = norm(sub(sub(p, start), mul(dir, t)));
                    // On this digit's surface (its neighbours are a couple of millimetres off).
                    let width = dg.half_width_at(dg.at[k] + t);
                    let on_bone = radial < 1.07 * width && t >= 0.0 && t <= len;
                    let inner = t > SKIN_BLEND && (k == 2 || t < len - SKIN_BLEND);
                    // Vertices well inside a bone's stretch of the digit belong to its joint
                    // (the thumb's first bone runs inside the palm, so only its outer part).
                    let outside_palm = c != THUMB || k > 0 || t > 0.025;
                    if on_bone
                        && inner
                        && outside_palm
                        && (c == THUMB || p[0] < dg.points[0][0] - CAP_OFFSET)
                    {
                        assert_eq!(weight(&m, i, joint), 1.0, "vertex {i} on bone {joint}");
                        checked += 1;
                    }
                }
                // Each joint blends with its parent over ±5 mm: some vertex near it is shared.
                let blended = (0..NUM_VERTS).any(|i| {
                    let w = weight(&m, i, joint);
                    w > 0.2 && w < 0.8
                });
                assert!(blended, "joint {joint} blends");
            }
        }
        assert!(checked > 300, "only {checked} vertices checked");
        // Every vertex dominated by a finger joint lies along that joint's bone.
        for (i, &p) in v.iter().enumerate() {
            let jd = dominant(&m, i);
            if jd == 0 {
                continue;
            }
            let (c, k) = ((jd - 1) / 3, (jd - 1) % 3);
            let dg = &digits[c];
            let dir = dg.dirs[k];
            let t = dot(sub(p, j[jd]), dir);
            let len = dg.at[k + 1] - dg.at[k];
            assert!(
                t > -SKIN_BLEND - 1e-9 && t < len + SKIN_BLEND + 1e-9,
                "vertex {i} t = {t}"
            );
            let radial = norm(sub(sub(p, j[jd]), mul(dir, t)));
            assert!(radial < 0.02, "vertex {i} is {radial} m from bone {jd}");
        }
        // The middle of the palm belongs to the wrist.
        for (i, p) in v.iter().enumerate() {
            if p[0] < -0.03 && p[0] > -0.07 && p[2] < 0.015 {
                assert_eq!(weight(&m, i, 0), 1.0, "palm vertex {i}");
            }
        }
    }

    /// Rotating the index PIP (joint 2) by 1 rad of flexion moves exactly the vertices that are
    /// weighted to joints 2 and 3, and the index fingertip by more than a centimetre, towards
    /// the palm; the left hand does the same, mirrored.
    #[test]
    fn posing_the_index_pip_moves_only_that_finger() {
        let mut moved = [Vec::new(), Vec::new()];
        for (s, side) in [Side::Right, Side::Left].into_iter().enumerate() {
            let m = synthetic_hand(side);
            let rest = verts(&m);
            let mut pose = [[0.0; 3]; NUM_JOINTS];
            pose[2] = flexion_axes(side)[1].map(|x| x as f64);
            let posed = lbs(&m, &pose);
            let (pip, axis) = (regressed_joints(&m)[2], unit(pose[2]));
            for i in 0..NUM_VERTS {
                let d = norm(sub(posed[i], rest[i]));
                let w = weight(&m, i, 2) + weight(&m, i, 3);
                let rel = sub(rest[i], pip);
                let off_axis = norm(sub(rel, mul(axis, dot(rel, axis))));
                if w == 0.0 {
                    assert!(
                        d < 1e-7,
                        "{side:?}: vertex {i} without weight on 2/3 moved {d}"
                    );
                } else if w > 1e-3 && off_axis > 1e-3 {
                    assert!(
                        d > 1e-6,
                        "{side:?}: vertex {i} weighted to 2/3 did not move"
                    );
                }
            }
            let tip = FINGERTIP_VERTS[1];
            let d = sub(posed[tip], rest[tip]);
            assert!(norm(d) > 0.01, "{side:?}: index tip moved {} m", norm(d));
            assert!(
                d[1] < -0.01,
                "{side:?}: index tip curls towards the palm (−y)"
            );
            moved[s] = posed;
        }
        for (r, l) in moved[0].iter().zip(&moved[1]) {
            assert!(
                norm(sub([-r[0], r[1], r[2]], *l)) < 1e-6,
                "left pose = mirrored right"
            );
        }
    }

    #[test]
    fn left_is_the_mirror_of_the_right() {
        let r = synthetic_hand(Side::Right);
        let l = synthetic_hand(Side::Left);
        assert_eq!(l.source, SOURCE_LEFT);
        for i in 0..NUM_VERTS {
            assert_eq!(l.v_template[3 * i], -r.v_template[3 * i]);
            assert_eq!(l.v_template[3 * i + 1], r.v_template[3 * i + 1]);
            assert_eq!(l.v_template[3 * i + 2], r.v_template[3 * i + 2]);
            for b in 0..NUM_BETAS {
                let at = |c: usize| (3 * i + c) * NUM_BETAS + b;
                assert_eq!(l.shapedirs[at(0)], -r.shapedirs[at(0)]);
                assert_eq!(l.shapedirs[at(1)], r.shapedirs[at(1)]);
                assert_eq!(l.shapedirs[at(2)], r.shapedirs[at(2)]);
            }
        }
        assert_eq!(l.weights, r.weights);
        assert_eq!(l.j_regressor, r.j_regressor);
        for (fl, fr) in l.faces.iter().zip(&r.faces) {
            assert_eq!(*fl, [fr[0], fr[2], fr[1]]);
        }
        for k in 0..15 {
            assert_eq!(l.hands_mean[3 * k], r.hands_mean[3 * k]);
            assert_eq!(l.hands_mean[3 * k + 1], -r.hands_mean[3 * k + 1]);
            assert_eq!(l.hands_mean[3 * k + 2], -r.hands_mean[3 * k + 2]);
        }
        // The unreversed seal does not fit the left hand: each of its faces repeats a directed
        // edge of the left hand's own faces.
        let directed: std::collections::HashSet<(u32, u32)> = l
            .faces
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .collect();
        let clash = WRIST_SEAL_FACES
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .filter(|e| directed.contains(e))
            .count();
        assert_eq!(clash, 16, "all 16 rim edges clash");
    }

    #[test]
    fn shape_directions() {
        let m = synthetic_hand(Side::Right);
        let v = verts(&m);
        let sd = |i: usize, beta: usize| -> V3 {
            let at = |c: usize| m.shapedirs[(3 * i + c) * NUM_BETAS + beta] as f64;
            [at(0), at(1), at(2)]
        };
        assert!(m.shapedirs.iter().all(|x| x.is_finite() && x.abs() < 0.01));
        for (i, &p) in v.iter().enumerate() {
            // β0: scale about the wrist.
            assert!(norm(sub(sd(i, 0), mul(p, 0.01))) < 1e-7);
            // β4–β9: small smooth fields.
            for b in 4..NUM_BETAS {
                assert!(norm(sd(i, b)) <= 0.002 * 3f64.sqrt() + 1e-7);
            }
        }
        // β1 lengthens the fingers: the middle tip moves along −x by several millimetres, the
        // palm stays put.
        let tip = sd(FINGERTIP_VERTS[2], 1);
        assert!(tip[0] < -0.004, "β1 at the middle tip {tip:?}");
        for (i, p) in v.iter().enumerate() {
            if weight(&m, i, 0) == 1.0 {
                assert_eq!(sd(i, 1), [0.0; 3]);
                assert_eq!(sd(i, 3), [0.0; 3]);
            }
            let _ = p;
        }
        // β2 widens the palm: index side to +z, pinky side to −z.
        assert!(sd(FINGERTIP_VERTS[1], 2)[2] > 0.001 && sd(FINGERTIP_VERTS[4], 2)[2] < -0.001);
        // β3 thickens the digits: surface vertices move away from their bone.
        let j = designed_joints(Side::Right);
        let mid = (0..NUM_VERTS).find(|&i| weight(&m, i, 5) == 1.0).unwrap();
        let out = sub(v[mid], j[5]);
        assert!(dot(sd(mid, 3), out) > 0.0);
        // Smooth: neighbouring vertices' shape directions differ little.
        for f in &m.faces {
            for k in 0..3 {
                let (a, b) = (f[k] as usize, f[(k + 1) % 3] as usize);
                let edge = norm(sub(v[a], v[b]));
                for beta in 0..NUM_BETAS {
                    let diff = norm(sub(sd(a, beta), sd(b, beta)));
                    assert!(
                        diff < 0.5 * edge + 1e-4,
                        "β{beta} jumps across edge {a}-{b}"
                    );
                }
            }
        }
    }

    #[test]
    fn pose_arrays() {
        let m = synthetic_hand(Side::Right);
        assert!(m.posedirs.iter().all(|&x| x == 0.0));
        for r in 0..45 {
            for c in 0..45 {
                let expected = if r == c { 1.0 } else { 0.0 };
                assert_eq!(m.hands_components[r * 45 + c], expected);
            }
        }
        let axes = flexion_axes(Side::Right);
        for (k, axis) in axes.iter().enumerate() {
            let w = [0, 1, 2].map(|c| m.hands_mean[3 * k + c] as f64);
            let angle = norm(w);
            assert!(
                (0.1..=0.25).contains(&angle),
                "joint {} curls {angle} rad",
                k + 1
            );
            let a = axis.map(|x| x as f64);
            assert!((norm(a) - 1.0).abs() < 1e-6);
            assert!(dot(unit(w), a) > 0.999999, "mean pose is flexion");
            if k < 12 {
                assert!(a[2] > 0.99, "finger flexion axis {a:?} ≈ +z");
            }
        }
        // The mean pose curls every fingertip towards the palm.
        let mut pose = [[0.0; 3]; NUM_JOINTS];
        for (k, p) in pose.iter_mut().skip(1).enumerate() {
            *p = [0, 1, 2].map(|c| m.hands_mean[3 * k + c] as f64);
        }
        let rest = verts(&m);
        let posed = lbs(&m, &pose);
        for &tip in &FINGERTIP_VERTS {
            assert!(
                posed[tip][1] < rest[tip][1] - 0.005,
                "tip {tip} curls towards −y"
            );
        }
    }

    #[test]
    fn deterministic_and_fast() {
        let start = std::time::Instant::now();
        let a = synthetic_hand(Side::Right);
        let took = start.elapsed();
        let b = synthetic_hand(Side::Right);
        assert_eq!(a.v_template, b.v_template);
        assert_eq!(a.faces, b.faces);
        assert_eq!(a.weights, b.weights);
        assert_eq!(a.j_regressor, b.j_regressor);
        assert_eq!(a.shapedirs, b.shapedirs);
        assert_eq!(a.hands_mean, b.hands_mean);
        if !cfg!(debug_assertions) {
            assert!(took.as_millis() < 50, "built in {took:?}");
        }
    }
}
