//! Labelled synthetic training images: one or two synthetic stand-in hands grasping a pool
//! object, rendered on the CPU (z-buffer, per-vertex Lambert shading, random backgrounds and
//! light), deterministic from a seed, with full labels ([`Labels`]).
//!
//! # Scene
//!
//! 1. An object of a uniformly random class of the pool, a random rotation and, for an
//!    articulated template, a random articulation in [0, 1.4] rad.
//! 2. Which hands: right only (40 %), left only (20 %) or both (40 %).
//! 3. The first hand: a grasp-like pose (every finger flexed about its own axis by a random
//!    share of a fist, plus noise), random betas in ±1.5, a random global orientation. The
//!    object is placed on its palm side along the palm normal, approached from afar until the
//!    first hand vertex touches its surface (ray casting along the normal), then pushed
//!    [`PENETRATION_M`] further — the same placement idea as `fit::synthetic`, on the CPU.
//! 4. The second hand, if any: its palm normal is turned to face the object from the opposite
//!    side (± 30°), and it approaches the object along that normal the same way. If the two
//!    hands come closer than 5 mm, or a ray misses, the scene is drawn again (up to 8 times,
//!    then one hand).
//! 5. The camera: `fx = fy` = U(0.9, 1.6) × the longer image side, principal point within
//!    ± 5 % of the centre (or one fixed camera, [`SynthConfig::fixed_camera`]); the scene is
//!    moved in front of it (depth U(0.35, 0.8) m, pushed back until it fits in 90 % of the
//!    shorter side; [`SynthConfig::close_framing`]: the depth where its bounding sphere spans
//!    28–45 % of the shorter side), centred at a random pixel of the middle 40 %.
//! 6. Rendering: per-vertex Lambert, skin tones for hands, two random colours for the object's
//!    parts ([`SynthConfig::class_colours`]: its class's colour), a random background
//!    ([`SynthConfig::plain_background`]: grey), sensor noise.
//!
//! Every coordinate is in the camera frame (OpenCV: x right, y down, z forward), metres.
//! MANO parameters use `flat_hand_mean = true` (the pose is relative to the flat hand), the
//! translation is MANO's `transl` (added to every vertex).

use image::RgbImage;

use crate::error::{Error, Result};
use crate::hand::model::{FINGERTIP_VERTS, NUM_BETAS, NUM_VERTS};
use crate::hand::synthetic::flexion_axes;
use crate::hand::{forward_cpu, synthetic_hand, HandPose, ManoModel, Side};
use crate::hopformer::protocol::{HandBox, Intrinsics};
use crate::kernels::object_pose::{cpu::pose as pose_object, Hinge};
use crate::kernels::rotations::cpu as rot;
use crate::object::template::PART_TOP;
use crate::object::TemplatePool;

/// How far the first touching hand vertex is pushed into the object, metres.
pub const PENETRATION_M: f64 = 0.0015;
/// Largest image side the generator accepts.
pub const MAX_SIDE: usize = 4096;
/// Smallest image side the generator accepts.
pub const MIN_SIDE: usize = 16;
/// Segmentation values: background.
pub const SEG_BACKGROUND: u8 = 0;
/// Segmentation values: the object.
pub const SEG_OBJECT: u8 = 1;
/// Segmentation values: the right hand.
pub const SEG_RIGHT: u8 = 2;
/// Segmentation values: the left hand.
pub const SEG_LEFT: u8 = 3;

/// The image size of generated samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SynthConfig {
    /// Image width, pixels ([`MIN_SIDE`]..=[`MAX_SIDE`]).
    pub width: usize,
    /// Image height, pixels ([`MIN_SIDE`]..=[`MAX_SIDE`]).
    pub height: usize,
    /// One camera for every sample: `fx = fy =` [`FIXED_FOCAL_SCALE`] × the longer side, the
    /// principal point at the image centre (the random camera is still drawn and discarded,
    /// so the object, hands, light and background are those of the same seed without it). Training a model whose
    /// weak-perspective cameras assume one focal length (`HopformerConfig::focal_length`)
    /// needs this.
    pub fixed_camera: bool,
    /// A plain grey background instead of the random gradient / noise / stripes (drawn and
    /// discarded, so everything else is that of the same seed without it): an easier task,
    /// what the embedded default model is trained on.
    pub plain_background: bool,
    /// Each class's object painted in its own colour ([`CLASS_COLOURS`], ± 0.06 per channel;
    /// the second part 30 % darker) instead of two random colours: at the embedded default's
    /// 56-pixel object view an object is 2–3 patches wide and its shape alone is a few pixels,
    /// so this is the class cue a model that small can learn in an hour on a CPU.
    pub class_colours: bool,
    /// The scene framed close: its bounding sphere's radius projects to 28–45 % of the
    /// shorter side (the same draw that picks the depth otherwise; the depth follows from the
    /// scene's size), instead of a depth of 0.35–0.8 m, where a scene can be a quarter of the
    /// frame.
    pub close_framing: bool,
    /// Egocentric hand orientations: the first hand's global orientation is
    /// [`egocentric_orientation`] (fingers forward and a little up, the palm turned inwards —
    /// towards the image centre — and a little down, as a head-mounted camera sees a hand
    /// holding something) turned by the seed's uniformly random rotation with its angle scaled
    /// from [0, π] to [0, [`EGOCENTRIC_SPREAD_RAD`]] (the same draw, so nothing else of the seed
    /// changes), instead of that uniformly random rotation itself; the second hand starts from
    /// its side's egocentric orientation turned the same way by its own draw, then, as always,
    /// is turned (the smallest rotation) to face the object from the other side (± 30°) — a
    /// small turn, as the two egocentric palms face each other.
    pub egocentric_hands: bool,
}

/// The largest turn (radians) of [`SynthConfig::egocentric_hands`] away from the egocentric
/// orientation: 45°.
pub const EGOCENTRIC_SPREAD_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// The base colours of [`SynthConfig::class_colours`], by class index (linear RGB in 0..1):
/// eight hues around the wheel, black and white.
pub const CLASS_COLOURS: [[f64; 3]; 10] = [
    [0.85, 0.15, 0.15],
    [0.15, 0.75, 0.20],
    [0.15, 0.30, 0.90],
    [0.90, 0.85, 0.15],
    [0.80, 0.20, 0.85],
    [0.15, 0.85, 0.85],
    [0.95, 0.55, 0.10],
    [0.10, 0.10, 0.10],
    [0.95, 0.95, 0.95],
    [0.95, 0.35, 0.65],
];

/// The grey of [`SynthConfig::plain_background`].
pub const PLAIN_BACKGROUND: [u8; 3] = [118, 118, 118];

/// Focal length of [`SynthConfig::fixed_camera`], in units of the longer image side.
pub const FIXED_FOCAL_SCALE: f64 = 1.25;

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            width: 224,
            height: 224,
            fixed_camera: false,
            plain_background: false,
            class_colours: false,
            close_framing: false,
            egocentric_hands: false,
        }
    }
}

impl SynthConfig {
    /// Checks the sizes; the error names the field.
    pub fn check(&self) -> Result<()> {
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIDE..=MAX_SIDE).contains(&v) {
                return Err(Error::Invalid(format!(
                    "synthetic data: {name} {v} must lie in {MIN_SIDE}..={MAX_SIDE} pixels"
                )));
            }
        }
        Ok(())
    }
}

/// One hand's labels (camera frame, metres; pixels for 2D).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct HandLabel {
    /// `right` or `left`.
    pub side: String,
    /// Whether the hand is in the scene; when false every array below is empty and `box` null.
    pub present: bool,
    /// MANO global orientation, axis-angle \[3\].
    pub global_orient: Vec<f32>,
    /// MANO hand pose, axis-angle \[45\] (15 joints × 3), `flat_hand_mean = true`.
    pub hand_pose: Vec<f32>,
    /// MANO shape \[10\].
    pub betas: Vec<f32>,
    /// MANO translation \[3\], metres.
    pub transl: Vec<f32>,
    /// Always true: the pose is relative to the flat hand.
    pub flat_hand_mean: bool,
    /// The 778 vertices.
    pub vertices: Vec<[f32; 3]>,
    /// The 21 keypoints (the `ManoLayer`'s order, OpenPose: 0 = wrist).
    pub keypoints_3d: Vec<[f32; 3]>,
    /// The keypoints projected with K, pixels.
    pub keypoints_2d: Vec<[f32; 2]>,
    /// `[x0, y0, x1, y1]` of the projected vertices (not clipped to the image), pixels — what
    /// `infer --hand-boxes` takes.
    #[serde(rename = "box")]
    pub bbox: Option<HandBox>,
}

/// The object's labels.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectLabel {
    /// Class index in [`TemplatePool::procedural`] (faces: that template's).
    pub class: usize,
    /// Its category name (`mug`, …, `box`).
    pub name: String,
    /// Rotation canonical → camera, row-major 3 × 3.
    pub rotation: [[f32; 3]; 3],
    /// PyTorch3D 6D: the first two rows of `rotation`.
    pub rot6d: [f32; 6],
    /// Translation, metres: `v_cam = R · articulate(v) + t`.
    pub translation: [f32; 3],
    /// Articulation, radians (0 for one-part templates).
    pub articulation: f32,
    /// Whether the template is articulated.
    pub articulated: bool,
    /// The posed vertices, in the template's order.
    pub vertices: Vec<[f32; 3]>,
    /// `[x0, y0, x1, y1]` of the projected vertices, pixels.
    #[serde(rename = "box")]
    pub bbox: [f32; 4],
}

/// Every label of one sample.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Labels {
    /// [`FORMAT`].
    pub format: String,
    /// The seed that [`Generator::sample`] makes this sample from.
    pub seed: u64,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// `[fx, fy, cx, cy]`, pixels.
    pub intrinsics: [f32; 4],
    /// K, row-major.
    pub k: [[f32; 3]; 3],
    /// The right hand.
    pub right: HandLabel,
    /// The left hand.
    pub left: HandLabel,
    /// The object.
    pub object: ObjectLabel,
}

/// The `format` tag of [`Labels`].
pub const FORMAT: &str = "hopgpu-synth-v1";

impl Labels {
    /// The intrinsics for HOPformer's protocol.
    pub fn intrinsics(&self) -> Intrinsics {
        let [fx, fy, cx, cy] = self.intrinsics;
        Intrinsics { fx, fy, cx, cy }
    }

    /// The hand boxes (right, left) for HOPformer's protocol (`infer --hand-boxes`).
    pub fn hand_boxes(&self) -> [Option<HandBox>; 2] {
        [self.right.bbox, self.left.bbox]
    }

    /// Checks shapes, finiteness and consistency; `what` names the source, and the error the
    /// field (`right.vertices`, `intrinsics`, …).
    pub fn check(&self, what: &str) -> Result<()> {
        let bad = |field: &str, msg: String| Error::Invalid(format!("{what}: {field}: {msg}"));
        if self.format != FORMAT {
            return Err(bad(
                "format",
                format!("`{}`, expected `{FORMAT}`", self.format),
            ));
        }
        for (name, v) in [("width", self.width), ("height", self.height)] {
            if !(MIN_SIDE..=MAX_SIDE).contains(&v) {
                return Err(bad(name, format!("{v} outside {MIN_SIDE}..={MAX_SIDE}")));
            }
        }
        self.intrinsics()
            .check(&format!("{what}: intrinsics"))
            .map_err(|e| bad("intrinsics", e.to_string()))?;
        let k = self.intrinsics().matrix();
        if k != self.k {
            return Err(bad("k", "does not match `intrinsics`".into()));
        }
        let finite = |field: &str, v: &mut dyn Iterator<Item = f32>| -> Result<()> {
            for x in v {
                if !x.is_finite() {
                    return Err(bad(field, "holds a non-finite value".into()));
                }
            }
            Ok(())
        };
        for (side, h) in [("right", &self.right), ("left", &self.left)] {
            if h.side != side {
                return Err(bad(&format!("{side}.side"), format!("`{}`", h.side)));
            }
            let n = |x: usize| if h.present { x } else { 0 };
            let lens = [
                ("global_orient", h.global_orient.len(), n(3)),
                ("hand_pose", h.hand_pose.len(), n(45)),
                ("betas", h.betas.len(), n(NUM_BETAS)),
                ("transl", h.transl.len(), n(3)),
                ("vertices", h.vertices.len(), n(NUM_VERTS)),
                ("keypoints_3d", h.keypoints_3d.len(), n(21)),
                ("keypoints_2d", h.keypoints_2d.len(), n(21)),
            ];
            for (f, got, want) in lens {
                if got != want {
                    return Err(bad(
                        &format!("{side}.{f}"),
                        format!("{got} entries, expected {want} (present = {})", h.present),
                    ));
                }
            }
            if h.bbox.is_some() != h.present {
                return Err(bad(
                    &format!("{side}.box"),
                    format!("must be given exactly when present (= {})", h.present),
                ));
            }
            let mut all = h
                .global_orient
                .iter()
                .chain(&h.hand_pose)
                .chain(&h.betas)
                .chain(&h.transl)
                .copied()
                .chain(h.vertices.iter().flatten().copied())
                .chain(h.keypoints_3d.iter().flatten().copied())
                .chain(h.keypoints_2d.iter().flatten().copied())
                .chain(h.bbox.iter().flatten().copied());
            finite(side, &mut all)?;
            if let Some(b) = h.bbox {
                if b[2] < b[0] || b[3] < b[1] {
                    return Err(bad(
                        &format!("{side}.box"),
                        format!("{b:?} is not x0 ≤ x1, y0 ≤ y1"),
                    ));
                }
            }
        }
        let o = &self.object;
        if o.vertices.is_empty() {
            return Err(bad("object.vertices", "empty".into()));
        }
        let mut all = o
            .rotation
            .iter()
            .flatten()
            .chain(&o.rot6d)
            .chain(&o.translation)
            .chain(std::iter::once(&o.articulation))
            .chain(o.vertices.iter().flatten())
            .chain(&o.bbox)
            .copied();
        finite("object", &mut all)?;
        let r: [f64; 9] = std::array::from_fn(|i| o.rotation[i / 3][i % 3] as f64);
        let rrt = rot::matmul3(&r, &transpose(&r));
        let err = (0..9)
            .map(|i| (rrt[i] - if i % 4 == 0 { 1.0 } else { 0.0 }).abs())
            .fold(0.0, f64::max);
        let det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6])
            + r[2] * (r[3] * r[7] - r[4] * r[6]);
        if err > 1e-4 || (det - 1.0).abs() > 1e-4 {
            return Err(bad("object.rotation", "is not a rotation".into()));
        }
        if (0..6).any(|i| (o.rot6d[i] - o.rotation[i / 3][i % 3]).abs() > 1e-6) {
            return Err(bad(
                "object.rot6d",
                "is not the first two rows of `rotation`".into(),
            ));
        }
        Ok(())
    }
}

/// A rendered sample: the image, its segmentation and labels.
#[derive(Clone, Debug)]
pub struct SynthSample {
    /// The picture.
    pub image: RgbImage,
    /// Per pixel: [`SEG_BACKGROUND`], [`SEG_OBJECT`], [`SEG_RIGHT`] or [`SEG_LEFT`] (the
    /// nearest surface), row-major, `width × height`.
    pub segmentation: Vec<u8>,
    /// The labels.
    pub labels: Labels,
}

/// The generator: the two hands and the template pool.
#[derive(Clone, Debug)]
pub struct Generator {
    hands: [ManoModel; 2],
    hand_faces: [Vec<[u32; 3]>; 2],
    /// The template pool (class index = position).
    pub pool: TemplatePool,
}

/// splitmix64: deterministic, dependency-free.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.unit()
    }
    fn below(&mut self, n: usize) -> usize {
        ((self.unit() * n as f64) as usize).min(n - 1)
    }
    fn dir(&mut self) -> [f64; 3] {
        loop {
            let v = [
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            ];
            let n = norm(v);
            if n > 0.1 && n <= 1.0 {
                return v.map(|x| x / n);
            }
        }
    }
    /// A uniformly random rotation (random unit quaternion).
    fn rotation(&mut self) -> [f64; 9] {
        let (u1, u2, u3) = (self.unit(), self.unit(), self.unit());
        let tau = std::f64::consts::TAU;
        let q = [
            (1.0 - u1).sqrt() * (tau * u2).sin(),
            (1.0 - u1).sqrt() * (tau * u2).cos(),
            u1.sqrt() * (tau * u3).sin(),
            u1.sqrt() * (tau * u3).cos(),
        ];
        let [x, y, z, w] = q;
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ]
    }
}

/// Mixes a dataset seed and a sample index into the sample's own seed.
pub fn sample_seed(dataset_seed: u64, index: u64) -> u64 {
    let mut r = Rng(dataset_seed ^ index.wrapping_mul(0xD6E8_FEB8_6659_FD93));
    r.next();
    r.next()
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: [f64; 3], s: f64) -> [f64; 3] {
    a.map(|x| x * s)
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn unit(a: [f64; 3]) -> [f64; 3] {
    scale(a, 1.0 / norm(a).max(1e-300))
}
fn transpose(m: &[f64; 9]) -> [f64; 9] {
    [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]]
}
fn pt(v: &[f64], i: usize) -> [f64; 3] {
    [v[i * 3], v[i * 3 + 1], v[i * 3 + 2]]
}

/// The egocentric global orientation of [`SynthConfig::egocentric_hands`] for `side`'s hand
/// model (camera frame: x right, y down, z forward): the rest pose's wrist → middle-MCP
/// direction turned to `(0, −0.3, 1)` (forward, a little up) and its palm normal (the side the
/// fingers flex to) to `(∓1, 0.4, 0)` made orthogonal to it (the right hand's palm towards −x,
/// the left's towards +x, both a little down).
pub fn egocentric_orientation(model: &ManoModel, side: Side) -> [f64; 9] {
    // Half-flexed fingers, so that the palm side is the one the fingertips bend to.
    let flex: Vec<f32> = flexion_axes(side)
        .iter()
        .flat_map(|a| a.map(|v| v * 0.5))
        .collect();
    let o = forward_cpu(
        model,
        HandPose::AxisAngle,
        true,
        &[0.0; NUM_BETAS],
        &[0.0; 3],
        &flex,
        [0.0; 3],
    );
    let (joints, verts) = (o.joints, o.vertices);
    let (_, n0) = palm_frame(&joints, &verts);
    let f0 = unit(sub(pt(&joints, 4), pt(&joints, 0)));
    let n0 = unit(sub(n0, scale(f0, dot(n0, f0))));
    let f_t = unit([0.0, -0.3, 1.0]);
    let sx = if side == Side::Right { -1.0 } else { 1.0 };
    let n_t = [sx, 0.4, 0.0];
    let n_t = unit(sub(n_t, scale(f_t, dot(n_t, f_t))));
    // R = [f_t n_t b_t] · [f0 n0 b0]ᵀ, columns the frames' axes.
    let (b0, b_t) = (cross(f0, n0), cross(f_t, n_t));
    let (src, dst) = ([f0, n0, b0], [f_t, n_t, b_t]);
    std::array::from_fn(|k| {
        let (i, j) = (k / 3, k % 3);
        (0..3).map(|a| dst[a][i] * src[a][j]).sum()
    })
}

/// The rotation taking unit `a` to unit `b`.
fn align(a: [f64; 3], b: [f64; 3]) -> [f64; 9] {
    let c = cross(a, b);
    let s = norm(c);
    let cosang = dot(a, b).clamp(-1.0, 1.0);
    if s < 1e-9 {
        if cosang > 0.0 {
            return [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        }
        // Half turn about any axis perpendicular to a.
        let p = if a[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        return rot::axis_angle_to_matrix(scale(unit(cross(a, p)), std::f64::consts::PI));
    }
    rot::axis_angle_to_matrix(scale(c, s.atan2(cosang) / s))
}

/// One hand as placed: parameters and its posed vertices/keypoints without translation.
struct PlacedHand {
    side: Side,
    global_orient: [f64; 3],
    hand_pose: Vec<f32>,
    betas: Vec<f32>,
    /// Vertices at transl = 0.
    v0: Vec<f64>,
    transl: [f64; 3],
}

impl PlacedHand {
    fn vertices(&self) -> Vec<f64> {
        self.v0
            .chunks_exact(3)
            .flat_map(|p| (0..3).map(move |k| p[k] + self.transl[k]))
            .collect()
    }
}

/// The palm centre and the unit normal pointing to the fingertips' side.
fn palm_frame(joints: &[f64], verts: &[f64]) -> ([f64; 3], [f64; 3]) {
    let j = |i: usize| pt(joints, i);
    let mut palm = [0.0; 3];
    for q in [j(0), j(1), j(4), j(7), j(10)] {
        palm = add(palm, scale(q, 0.2));
    }
    let mut n = unit(cross(sub(j(1), j(0)), sub(j(7), j(0))));
    let mut tips = [0.0; 3];
    for &t in &FINGERTIP_VERTS {
        tips = add(tips, scale(pt(verts, t), 0.2));
    }
    if dot(n, sub(tips, palm)) < 0.0 {
        n = scale(n, -1.0);
    }
    (palm, n)
}

/// Smallest `s ≥ 0` such that a point of `points` moved by `s · dir` meets the triangle mesh
/// (ray casting, both faces); `None` when every ray misses.
fn first_hit(points: &[f64], dir: [f64; 3], verts: &[f64], faces: &[[u32; 3]]) -> Option<f64> {
    // Project onto the plane ⟂ dir for a cheap 2D box rejection.
    let a = if dir[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let u = unit(cross(dir, a));
    let v = cross(dir, u);
    let tri: Vec<([f64; 4], [[f64; 3]; 3])> = faces
        .iter()
        .map(|f| {
            let p = f.map(|i| pt(verts, i as usize));
            let (pu, pv) = (p.map(|q| dot(q, u)), p.map(|q| dot(q, v)));
            let bx = [
                pu[0].min(pu[1]).min(pu[2]),
                pu[0].max(pu[1]).max(pu[2]),
                pv[0].min(pv[1]).min(pv[2]),
                pv[0].max(pv[1]).max(pv[2]),
            ];
            (bx, p)
        })
        .collect();
    let mut best: Option<f64> = None;
    for q in points.chunks_exact(3) {
        let o = [q[0], q[1], q[2]];
        let (ou, ov) = (dot(o, u), dot(o, v));
        for (bx, p) in &tri {
            if ou < bx[0] || ou > bx[1] || ov < bx[2] || ov > bx[3] {
                continue;
            }
            // Möller–Trumbore.
            let e1 = sub(p[1], p[0]);
            let e2 = sub(p[2], p[0]);
            let h = cross(dir, e2);
            let det = dot(e1, h);
            if det.abs() < 1e-18 {
                continue;
            }
            let inv = 1.0 / det;
            let s = sub(o, p[0]);
            let bu = inv * dot(s, h);
            if !(0.0..=1.0).contains(&bu) {
                continue;
            }
            let qv = cross(s, e1);
            let bv = inv * dot(dir, qv);
            if bv < 0.0 || bu + bv > 1.0 {
                continue;
            }
            let t = inv * dot(e2, qv);
            if t >= 0.0 && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        }
    }
    best
}

fn centre_radius(v: &[f64]) -> ([f64; 3], f64) {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in v.chunks_exact(3) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let c = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
    let r = v
        .chunks_exact(3)
        .map(|p| norm(sub([p[0], p[1], p[2]], c)))
        .fold(0.0, f64::max);
    (c, r)
}

impl Generator {
    /// The synthetic stand-in hands and the procedural pool.
    pub fn synthetic() -> Result<Generator> {
        Generator::new(
            [synthetic_hand(Side::Right), synthetic_hand(Side::Left)],
            TemplatePool::procedural()?,
        )
    }

    /// Any right and left MANO model and template pool.
    pub fn new(hands: [ManoModel; 2], pool: TemplatePool) -> Result<Generator> {
        if hands[0].side != Side::Right || hands[1].side != Side::Left {
            return Err(Error::Invalid(
                "synthetic data: hands must be [right, left]".into(),
            ));
        }
        if pool.templates.is_empty() {
            return Err(Error::Invalid(
                "synthetic data: the template pool is empty".into(),
            ));
        }
        if let Some(t) = pool.templates.iter().find(|t| t.mesh.faces.is_empty()) {
            return Err(Error::Invalid(format!(
                "synthetic data: template `{}` has no faces",
                t.category.name()
            )));
        }
        let hand_faces = [hands[0].closed_faces(), hands[1].closed_faces()];
        Ok(Generator {
            hands,
            hand_faces,
            pool,
        })
    }

    /// The closed faces of a hand (0 = right, 1 = left).
    pub fn hand_faces(&self, side: Side) -> &[[u32; 3]] {
        &self.hand_faces[(side == Side::Left) as usize]
    }

    fn model(&self, side: Side) -> &ManoModel {
        &self.hands[(side == Side::Left) as usize]
    }

    fn grasp_hand(&self, side: Side, rng: &mut Rng, orient: [f64; 9]) -> PlacedHand {
        let axes = flexion_axes(side);
        let fist = [
            1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 0.4, 0.6, 0.8,
        ];
        let share = rng.range(0.2, 0.6);
        let mut hand_pose = Vec::with_capacity(45);
        for (j, (axis, f)) in axes.iter().zip(fist).enumerate() {
            let finger = share
                + if j % 3 == 0 {
                    rng.range(-0.1, 0.1)
                } else {
                    0.0
                };
            for a in axis {
                hand_pose.push((*a as f64 * f * finger + rng.range(-0.08, 0.08)) as f32);
            }
        }
        let betas: Vec<f32> = (0..NUM_BETAS)
            .map(|_| rng.range(-1.5, 1.5) as f32)
            .collect();
        PlacedHand {
            side,
            global_orient: rot::matrix_to_axis_angle(orient),
            hand_pose,
            betas,
            v0: Vec::new(),
            transl: [0.0; 3],
        }
    }

    /// Forward at transl 0: (vertices, joints).
    fn forward0(&self, h: &PlacedHand) -> (Vec<f64>, Vec<f64>) {
        let go = h.global_orient.map(|x| x as f32);
        let o = forward_cpu(
            self.model(h.side),
            HandPose::AxisAngle,
            true,
            &h.betas,
            &go,
            &h.hand_pose,
            [0.0; 3],
        );
        (o.vertices, o.joints)
    }

    /// Makes the sample of `seed`.
    pub fn sample(&self, seed: u64, cfg: &SynthConfig) -> Result<SynthSample> {
        cfg.check()?;
        let mut rng = Rng(seed ^ 0x005E_ED0F_DA7A);
        let class = rng.below(self.pool.templates.len());
        let t = &self.pool.templates[class];
        let articulation = if t.articulation.is_some() {
            rng.range(0.0, 1.4)
        } else {
            0.0
        };
        let hinge = match t.articulation {
            Some(a) => Hinge {
                pivot: a.pivot,
                axis: a.axis,
            },
            None => Hinge {
                pivot: [0.0; 3],
                axis: [0.0, 0.0, -1.0],
            },
        };
        let top: Vec<f32> = t
            .mesh
            .parts
            .iter()
            .map(|&p| (p == PART_TOP) as u8 as f32)
            .collect();
        let canon = t.mesh.flat_vertices();
        let faces = &t.mesh.faces;
        let which = rng.unit();
        let mut sides: Vec<Side> = if which < 0.4 {
            vec![Side::Right]
        } else if which < 0.6 {
            vec![Side::Left]
        } else {
            vec![Side::Right, Side::Left]
        };
        let mut attempt = 0;
        let (hands, r_obj, t_obj) = loop {
            attempt += 1;
            if attempt > 8 && sides.len() == 2 {
                sides.truncate(1);
                attempt = 1;
            }
            if attempt > 8 {
                return Err(Error::Invalid(format!(
                    "synthetic sample {seed}: no placement found for `{}`",
                    t.category.name()
                )));
            }
            if let Some(s) = self.place(
                &mut rng,
                &sides,
                &hinge,
                &canon,
                &top,
                faces,
                articulation,
                cfg.egocentric_hands,
            ) {
                break s;
            }
        };
        // The camera, and the scene moved in front of it.
        let (w, h) = (cfg.width as f64, cfg.height as f64);
        let f = rng.range(0.9, 1.6) * w.max(h);
        let cx = w / 2.0 + rng.range(-0.05, 0.05) * w;
        let cy = h / 2.0 + rng.range(-0.05, 0.05) * h;
        let (f, cx, cy) = if cfg.fixed_camera {
            (FIXED_FOCAL_SCALE * w.max(h), w / 2.0, h / 2.0)
        } else {
            (f, cx, cy)
        };
        let object0: Vec<f64> = pose_object(
            &hinge,
            &canon,
            &top,
            &std::array::from_fn(|i| r_obj[i] as f32),
            t_obj.map(|x| x as f32),
            articulation as f32,
        )
        .iter()
        .map(|&x| x as f64)
        .collect();
        let mut all = object0.clone();
        for hd in &hands {
            all.extend(hd.vertices());
        }
        let (centre, radius) = centre_radius(&all);
        let depth_draw = rng.range(0.35, 0.8);
        let z = if cfg.close_framing {
            // The same draw mapped onto the projected radius' share of the shorter side.
            let share = 0.28 + (depth_draw - 0.35) / 0.45 * (0.45 - 0.28);
            f * radius / (share * w.min(h))
        } else {
            depth_draw.max(f * radius / (0.45 * w.min(h)))
        };
        let u = rng.range(0.3, 0.7) * w;
        let v = rng.range(0.3, 0.7) * h;
        let target = [(u - cx) * z / f, (v - cy) * z / f, z];
        let shift = sub(target, centre);
        let k = Intrinsics {
            fx: f as f32,
            fy: f as f32,
            cx: cx as f32,
            cy: cy as f32,
        };
        // Labels.
        let translation = add(t_obj, shift);
        let rf: [f32; 9] = std::array::from_fn(|i| r_obj[i] as f32);
        let object_v = pose_object(
            &hinge,
            &canon,
            &top,
            &rf,
            translation.map(|x| x as f32),
            articulation as f32,
        );
        let proj = |p: [f32; 3]| -> [f32; 2] {
            let z = p[2] as f64;
            [
                (f * p[0] as f64 / z + cx) as f32,
                (f * p[1] as f64 / z + cy) as f32,
            ]
        };
        let bbox_of = |v: &[f32]| -> [f32; 4] {
            let mut b = [
                f32::INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NEG_INFINITY,
            ];
            for p in v.chunks_exact(3) {
                let q = proj([p[0], p[1], p[2]]);
                b = [
                    b[0].min(q[0]),
                    b[1].min(q[1]),
                    b[2].max(q[0]),
                    b[3].max(q[1]),
                ];
            }
            b
        };
        let r6 = rot::matrix_to_rot6d(r_obj);
        let object = ObjectLabel {
            class,
            name: t.category.name().to_string(),
            rotation: std::array::from_fn(|i| std::array::from_fn(|j| rf[i * 3 + j])),
            rot6d: r6.map(|x| x as f32),
            translation: translation.map(|x| x as f32),
            articulation: articulation as f32,
            articulated: t.articulation.is_some(),
            vertices: object_v
                .chunks_exact(3)
                .map(|p| [p[0], p[1], p[2]])
                .collect(),
            bbox: bbox_of(&object_v),
        };
        let absent = |side: &str| HandLabel {
            side: side.into(),
            present: false,
            global_orient: vec![],
            hand_pose: vec![],
            betas: vec![],
            transl: vec![],
            flat_hand_mean: true,
            vertices: vec![],
            keypoints_3d: vec![],
            keypoints_2d: vec![],
            bbox: None,
        };
        let mut right = absent("right");
        let mut left = absent("left");
        let mut meshes: Vec<DrawMesh> = Vec::new();
        for hd in &hands {
            let transl = add(hd.transl, shift).map(|x| x as f32);
            let go = hd.global_orient.map(|x| x as f32);
            let o = forward_cpu(
                self.model(hd.side),
                HandPose::AxisAngle,
                true,
                &hd.betas,
                &go,
                &hd.hand_pose,
                transl,
            );
            let vf: Vec<f32> = o.vertices.iter().map(|&x| x as f32).collect();
            let kp: Vec<[f32; 3]> = o
                .keypoints
                .chunks_exact(3)
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect();
            let label = HandLabel {
                side: match hd.side {
                    Side::Right => "right".into(),
                    Side::Left => "left".into(),
                },
                present: true,
                global_orient: go.to_vec(),
                hand_pose: hd.hand_pose.clone(),
                betas: hd.betas.clone(),
                transl: transl.to_vec(),
                flat_hand_mean: true,
                keypoints_2d: kp.iter().map(|&p| proj(p)).collect(),
                keypoints_3d: kp,
                vertices: vf.chunks_exact(3).map(|p| [p[0], p[1], p[2]]).collect(),
                bbox: Some(bbox_of(&vf)),
            };
            let seg = match hd.side {
                Side::Right => {
                    right = label;
                    SEG_RIGHT
                }
                Side::Left => {
                    left = label;
                    SEG_LEFT
                }
            };
            meshes.push((vf, self.hand_faces(hd.side), seg));
        }
        meshes.push((object_v, faces, SEG_OBJECT));
        let labels = Labels {
            format: FORMAT.into(),
            seed,
            width: cfg.width,
            height: cfg.height,
            intrinsics: k.array(),
            k: k.matrix(),
            right,
            left,
            object,
        };
        let (image, segmentation) = render(&mut rng, cfg, class, &k, &meshes, &top);
        Ok(SynthSample {
            image,
            segmentation,
            labels,
        })
    }

    /// One placement try: hands (with transl) and the object's rotation and translation, in a
    /// scene frame; `None` when a ray misses or the hands collide.
    #[allow(clippy::too_many_arguments)]
    fn place(
        &self,
        rng: &mut Rng,
        sides: &[Side],
        hinge: &Hinge,
        canon: &[f32],
        top: &[f32],
        faces: &[[u32; 3]],
        articulation: f64,
        egocentric: bool,
    ) -> Option<(Vec<PlacedHand>, [f64; 9], [f64; 3])> {
        let r_obj = rng.rotation();
        let rf: [f32; 9] = std::array::from_fn(|i| r_obj[i] as f32);
        let obj_c: Vec<f64> = pose_object(hinge, canon, top, &rf, [0.0; 3], articulation as f32)
            .iter()
            .map(|&x| x as f64)
            .collect();
        let (oc, orad) = centre_radius(&obj_c);
        // First hand: the object approaches its palm along the normal.
        // A uniform draw, or (egocentric) the same draw's axis with its angle scaled to the
        // spread, applied to the side's egocentric orientation.
        let orientation = |draw: [f64; 9], side: Side| {
            if !egocentric {
                return draw;
            }
            let aa = rot::matrix_to_axis_angle(draw);
            let turn = scale(aa, EGOCENTRIC_SPREAD_RAD / std::f64::consts::PI);
            let ego = egocentric_orientation(self.model(side), side);
            rot::matmul3(&rot::axis_angle_to_matrix(turn), &ego)
        };
        let o1 = orientation(rng.rotation(), sides[0]);
        let mut h1 = self.grasp_hand(sides[0], rng, o1);
        let (v0, j0) = self.forward0(&h1);
        let (palm, n) = palm_frame(&j0, &v0);
        let (_, hrad) = centre_radius(&v0);
        let far = orad + 2.0 * hrad + 0.02;
        let start = add(palm, scale(n, far));
        let shift_o = sub(start, oc);
        let obj_far: Vec<f64> = obj_c
            .chunks_exact(3)
            .flat_map(|p| (0..3).map(move |k| p[k] + shift_o[k]))
            .collect();
        let s = first_hit(&v0, n, &obj_far, faces)?;
        // Moving the hand by s·n touches; moving the object by −(s + pen)·n instead.
        let t_obj = sub(shift_o, scale(n, s + PENETRATION_M));
        h1.v0 = v0;
        let object: Vec<f64> = obj_c
            .chunks_exact(3)
            .flat_map(|p| (0..3).map(move |k| p[k] + t_obj[k]))
            .collect();
        let mut hands = vec![h1];
        if sides.len() == 2 {
            let o2 = orientation(rng.rotation(), sides[1]);
            let mut h2 = self.grasp_hand(sides[1], rng, o2);
            let (v, j) = self.forward0(&h2);
            let (_, n2) = palm_frame(&j, &v);
            // Face the object from the side opposite the first hand, ± 30°.
            let wobble = rng.dir();
            let m = unit(add(
                scale(n, -1.0),
                scale(
                    unit(sub(wobble, scale(n, dot(wobble, n)))),
                    rng.range(0.0, 0.55),
                ),
            ));
            let q = align(n2, m);
            let g = rot::axis_angle_to_matrix(h2.global_orient);
            h2.global_orient = rot::matrix_to_axis_angle(rot::matmul3(&q, &g));
            let (v, j) = self.forward0(&h2);
            let (palm2, m2) = palm_frame(&j, &v);
            let (_, hrad2) = centre_radius(&v);
            let oc_now = add(oc, t_obj);
            let back = orad + 2.0 * hrad2 + 0.02;
            let t_start = sub(sub(oc_now, scale(m2, back)), palm2);
            let v_start: Vec<f64> = v
                .chunks_exact(3)
                .flat_map(|p| (0..3).map(move |k| p[k] + t_start[k]))
                .collect();
            let s2 = first_hit(&v_start, m2, &object, faces)?;
            h2.transl = add(t_start, scale(m2, s2 + PENETRATION_M));
            h2.v0 = v;
            // The hands must stay apart.
            let (a, b) = (hands[0].vertices(), h2.vertices());
            let close = a.chunks_exact(3).any(|p| {
                b.chunks_exact(3)
                    .any(|q| (0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f64>() < 0.005 * 0.005)
            });
            if close {
                return None;
            }
            hands.push(h2);
        }
        Some((hands, r_obj, t_obj))
    }
}

/// A mesh to draw: flat vertices, faces, segmentation id.
type DrawMesh<'a> = (Vec<f32>, &'a [[u32; 3]], u8);

/// Renders the meshes (z-buffer, per-vertex Lambert, two-sided) over a random background.
#[allow(clippy::needless_range_loop)]
fn render(
    rng: &mut Rng,
    cfg: &SynthConfig,
    class: usize,
    k: &Intrinsics,
    meshes: &[DrawMesh],
    object_top: &[f32],
) -> (RgbImage, Vec<u8>) {
    let (w, h) = (cfg.width, cfg.height);
    let mut rgb = background(rng, w, h);
    if cfg.plain_background {
        rgb = RgbImage::from_pixel(w as u32, h as u32, image::Rgb(PLAIN_BACKGROUND));
    }
    let mut depth = vec![f32::INFINITY; w * h];
    let mut seg = vec![SEG_BACKGROUND; w * h];
    // The direction the light travels: mostly away from the camera (lighting the visible side).
    let light = unit(add(rng.dir(), [0.0, 0.0, 1.2]));
    let ambient = rng.range(0.15, 0.4);
    let diffuse = rng.range(0.6, 1.0);
    let light_rgb = [
        rng.range(0.85, 1.0),
        rng.range(0.85, 1.0),
        rng.range(0.85, 1.0),
    ];
    let (fx, fy, cx, cy) = (k.fx as f64, k.fy as f64, k.cx as f64, k.cy as f64);
    for (verts, faces, id) in meshes {
        // Colours: skin for hands (varying tone), two random colours for the object's parts.
        let (base, other) = if *id == SEG_OBJECT {
            let c = [
                rng.range(0.1, 0.95),
                rng.range(0.1, 0.95),
                rng.range(0.1, 0.95),
            ];
            let d = [
                rng.range(0.1, 0.95),
                rng.range(0.1, 0.95),
                rng.range(0.1, 0.95),
            ];
            if cfg.class_colours {
                // The random colour's draw becomes the jitter (U(0.1, 0.95) → ± 0.06), so the
                // rest of the seed's scene stays what it is without the option.
                let base = CLASS_COLOURS[class % CLASS_COLOURS.len()];
                let c: [f64; 3] = std::array::from_fn(|i| {
                    (base[i] + (c[i] - 0.525) / 0.425 * 0.06).clamp(0.0, 1.0)
                });
                let _ = d;
                (c, c.map(|x| x * 0.7))
            } else {
                (c, d)
            }
        } else {
            let tone = rng.unit();
            let c = [0.95 - 0.45 * tone, 0.76 - 0.45 * tone, 0.64 - 0.42 * tone]
                .map(|x| x + rng.range(-0.03, 0.03));
            (c, c)
        };
        let nv = verts.len() / 3;
        let mut normals = vec![[0.0f64; 3]; nv];
        let p = |i: u32| {
            let i = i as usize * 3;
            [verts[i] as f64, verts[i + 1] as f64, verts[i + 2] as f64]
        };
        for f in faces.iter() {
            let n = cross(sub(p(f[1]), p(f[0])), sub(p(f[2]), p(f[0])));
            for &i in f {
                normals[i as usize] = add(normals[i as usize], n);
            }
        }
        // Per-vertex colour: Lambert (two-sided: the normal turned to the camera).
        let colour: Vec<[f32; 3]> = (0..nv)
            .map(|i| {
                let n = unit(normals[i]);
                let q = p(i as u32);
                let n = if dot(n, q) > 0.0 { scale(n, -1.0) } else { n };
                let lam = ambient + diffuse * dot(n, scale(light, -1.0)).max(0.0);
                let c = if *id == SEG_OBJECT && object_top.get(i).is_some_and(|&t| t != 0.0) {
                    other
                } else {
                    base
                };
                std::array::from_fn(|k| (c[k] * lam * light_rgb[k]).clamp(0.0, 1.0) as f32)
            })
            .collect();
        let screen: Vec<[f64; 3]> = (0..nv)
            .map(|i| {
                let q = p(i as u32);
                [fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy, q[2]]
            })
            .collect();
        for f in faces.iter() {
            let s = f.map(|i| screen[i as usize]);
            if s.iter().any(|q| q[2] < 1e-3) {
                continue;
            }
            let area = (s[1][0] - s[0][0]) * (s[2][1] - s[0][1])
                - (s[2][0] - s[0][0]) * (s[1][1] - s[0][1]);
            if area.abs() < 1e-12 {
                continue;
            }
            let x0 = s.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min);
            let x1 = s.iter().map(|q| q[0]).fold(f64::NEG_INFINITY, f64::max);
            let y0 = s.iter().map(|q| q[1]).fold(f64::INFINITY, f64::min);
            let y1 = s.iter().map(|q| q[1]).fold(f64::NEG_INFINITY, f64::max);
            let xa = (x0 - 0.5).ceil().max(0.0) as usize;
            let xb = ((x1 - 0.5).floor().min(w as f64 - 1.0)).max(-1.0);
            let ya = (y0 - 0.5).ceil().max(0.0) as usize;
            let yb = ((y1 - 0.5).floor().min(h as f64 - 1.0)).max(-1.0);
            if xb < 0.0 || yb < 0.0 {
                continue;
            }
            let (xb, yb) = (xb as usize, yb as usize);
            let iz = s.map(|q| 1.0 / q[2]);
            let c = f.map(|i| colour[i as usize]);
            for y in ya..=yb {
                let py = y as f64 + 0.5;
                for x in xa..=xb {
                    let px = x as f64 + 0.5;
                    let e = |a: [f64; 3], b: [f64; 3]| {
                        (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
                    };
                    let b0 = e(s[1], s[2]) / area;
                    let b1 = e(s[2], s[0]) / area;
                    let b2 = 1.0 - b0 - b1;
                    if b0 < 0.0 || b1 < 0.0 || b2 < 0.0 {
                        continue;
                    }
                    // Perspective-correct: 1/z is linear in screen space.
                    let inv = b0 * iz[0] + b1 * iz[1] + b2 * iz[2];
                    let z = (1.0 / inv) as f32;
                    let i = y * w + x;
                    if z >= depth[i] {
                        continue;
                    }
                    depth[i] = z;
                    seg[i] = *id;
                    let wv = [b0 * iz[0] / inv, b1 * iz[1] / inv, b2 * iz[2] / inv];
                    let px = rgb.get_pixel_mut(x as u32, y as u32);
                    for ch in 0..3 {
                        let v = wv[0] * c[0][ch] as f64
                            + wv[1] * c[1][ch] as f64
                            + wv[2] * c[2][ch] as f64;
                        px.0[ch] = (255.0 * v).round().clamp(0.0, 255.0) as u8;
                    }
                }
            }
        }
    }
    // Sensor noise over everything.
    let amp = rng.range(0.0, 6.0);
    for px in rgb.pixels_mut() {
        for ch in 0..3 {
            let n = amp * rng.range(-1.0, 1.0);
            px.0[ch] = (px.0[ch] as f64 + n).round().clamp(0.0, 255.0) as u8;
        }
    }
    (rgb, seg)
}

/// A random background: a gradient, smooth value noise, or stripes/checks, of random colours.
fn background(rng: &mut Rng, w: usize, h: usize) -> RgbImage {
    let c0 = [rng.unit(), rng.unit(), rng.unit()];
    let c1 = [rng.unit(), rng.unit(), rng.unit()];
    let kind = rng.below(3);
    let ang = rng.range(0.0, std::f64::consts::TAU);
    let (ca, sa) = (ang.cos(), ang.sin());
    let diag = ((w * w + h * h) as f64).sqrt();
    let period = rng.range(0.03, 0.25) * diag;
    let checks = rng.unit() < 0.5;
    // Value noise on a coarse grid.
    let cells = 2 + rng.below(10);
    let grid: Vec<f64> = (0..(cells + 1) * (cells + 1)).map(|_| rng.unit()).collect();
    RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let (xf, yf) = (x as f64 + 0.5, y as f64 + 0.5);
        let t = match kind {
            0 => ((xf - w as f64 / 2.0) * ca + (yf - h as f64 / 2.0) * sa) / diag + 0.5,
            1 => {
                let gx = xf / w as f64 * cells as f64;
                let gy = yf / h as f64 * cells as f64;
                let (ix, iy) = ((gx as usize).min(cells - 1), (gy as usize).min(cells - 1));
                let (fx, fy) = (gx - ix as f64, gy - iy as f64);
                let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
                let g = |i: usize, j: usize| grid[j * (cells + 1) + i];
                let a = g(ix, iy) * (1.0 - sx) + g(ix + 1, iy) * sx;
                let b = g(ix, iy + 1) * (1.0 - sx) + g(ix + 1, iy + 1) * sx;
                a * (1.0 - sy) + b * sy
            }
            _ => {
                let u = (xf * ca + yf * sa) / period;
                let v = (-xf * sa + yf * ca) / period;
                let a = (u.floor() as i64).rem_euclid(2);
                let b = if checks {
                    (v.floor() as i64).rem_euclid(2)
                } else {
                    0
                };
                ((a + b) % 2) as f64
            }
        }
        .clamp(0.0, 1.0);
        image::Rgb(std::array::from_fn(|k| {
            (255.0 * (c0[k] * (1.0 - t) + c1[k] * t)).round() as u8
        }))
    })
}
