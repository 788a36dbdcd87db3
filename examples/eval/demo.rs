//! `--generate-demo DIR`: synthetic sequences, so the tool can be tried without data.
//!
//! Ground truth: a hand-like point set (21 joints in OpenPose order, 778 vertices on tubes
//! around the bones) that approaches an object, grasps it (the vertices near the surface are
//! snapped to 1.5 mm off it), moves with it, and lets go. Predictions: the same with a constant
//! offset per hand and object, a small object rotation error, per-frame noise, an articulation
//! bias and a few wrong classes.

use std::f32::consts::{FRAC_PI_2, PI};
use std::path::Path;

use glam::{Quat, Vec3};
use hopgpu::error::Result;
use hopgpu::metrics::data::{GroundTruth, HandFrames, Prediction, HAND_JOINTS, MANO_VERTS};
use hopgpu::metrics::format::{write_ground_truth, write_prediction};
use hopgpu::metrics::pose::point_set_diameter;
use hopgpu::metrics::Frames;

/// Deterministic noise (no dependency on a random crate).
struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 + 0.5) / (1u64 << 24) as f32
    }
    /// A normal sample (Box-Muller).
    fn normal(&mut self) -> f32 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
    }
    fn vec(&mut self, sigma: f32) -> Vec3 {
        Vec3::new(self.normal(), self.normal(), self.normal()) * sigma
    }
}

/// A hand in its local frame: joints (fingers along +x, palm facing -z) and vertices on tubes.
fn hand_template(mirror: bool) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut joints = vec![Vec3::ZERO];
    // Thumb, index, middle, ring, pinky: base direction (y spread) and bone lengths (m).
    let fingers: [(f32, f32, [f32; 4]); 5] = [
        (0.030, 0.6, [0.030, 0.030, 0.025, 0.022]),
        (0.020, 0.1, [0.090, 0.035, 0.022, 0.018]),
        (0.000, 0.0, [0.088, 0.040, 0.025, 0.019]),
        (-0.018, -0.1, [0.082, 0.036, 0.024, 0.018]),
        (-0.034, -0.2, [0.075, 0.028, 0.018, 0.016]),
    ];
    for (y, angle, bones) in fingers {
        let dir = Vec3::new(angle.cos(), angle.sin(), 0.0);
        let mut p = Vec3::new(0.0, y, 0.0);
        for (k, len) in bones.iter().enumerate() {
            p += if k == 0 {
                Vec3::new(*len, 0.0, 0.0)
            } else {
                dir * *len
            };
            joints.push(p);
        }
    }
    // Bones: wrist -> MCP (palm) and along each finger; vertices on rings around them.
    let mut bones = Vec::new();
    for f in 0..5 {
        let base = 1 + 4 * f;
        bones.push((0, base, 0.012));
        for k in 0..3 {
            bones.push((base + k, base + k + 1, 0.008));
        }
    }
    let per_bone = MANO_VERTS.div_ceil(bones.len());
    let mut verts = Vec::with_capacity(MANO_VERTS);
    'outer: for (a, b, r) in &bones {
        let (pa, pb) = (joints[*a], joints[*b]);
        let axis = (pb - pa).normalize();
        let e1 = axis.any_orthonormal_vector();
        let e2 = axis.cross(e1);
        for k in 0..per_bone {
            if verts.len() == MANO_VERTS {
                break 'outer;
            }
            let s = (k / 8) as f32 / (per_bone / 8) as f32;
            let phi = std::f32::consts::TAU * (k % 8) as f32 / 8.0;
            verts.push(pa.lerp(pb, s) + *r * (phi.cos() * e1 + phi.sin() * e2));
        }
    }
    let flip = |v: Vec3| if mirror { Vec3::new(v.x, -v.y, v.z) } else { v };
    (
        joints.into_iter().map(flip).collect(),
        verts.into_iter().map(flip).collect(),
    )
}

/// A cylinder of `n` surface vertices (axis z, base at z = 0), plus an optional handle.
fn cylinder(radius: f32, height: f32, handle: bool) -> Vec<Vec3> {
    let mut v = Vec::new();
    let (rings, segs) = (50, 52);
    for i in 0..rings {
        let z = height * i as f32 / (rings - 1) as f32;
        for j in 0..segs {
            let a = std::f32::consts::TAU * j as f32 / segs as f32;
            v.push(Vec3::new(radius * a.cos(), radius * a.sin(), z));
        }
    }
    for z in [0.0, height] {
        for (k, n) in [(1, 20), (2, 40), (3, 60), (4, 80)] {
            let r = radius * k as f32 / 5.0;
            for j in 0..n {
                let a = std::f32::consts::TAU * j as f32 / n as f32;
                v.push(Vec3::new(r * a.cos(), r * a.sin(), z));
            }
        }
    }
    if handle {
        v.truncate(2800);
        for k in 0..200 {
            let a = std::f32::consts::PI * k as f32 / 199.0;
            v.push(Vec3::new(
                -radius - 0.025 * a.sin(),
                0.0,
                height * 0.5 + 0.03 * a.cos(),
            ));
        }
    }
    v
}

/// A box (base, part 2) with a lid (part 1) hinged at x = -w/2 on top: vertices and part ids.
fn box_with_lid() -> (Vec<Vec3>, Vec<i64>) {
    let (w, d, h, lid) = (0.16f32, 0.10f32, 0.06f32, 0.01f32);
    let mut v = Vec::new();
    let mut parts = Vec::new();
    let mut grid = |z0: f32, z1: f32, n: usize, part: i64| {
        for i in 0..n {
            for j in 0..n {
                let (u, s) = (i as f32 / (n - 1) as f32, j as f32 / (n - 1) as f32);
                for p in [
                    Vec3::new(-w / 2.0 + u * w, -d / 2.0 + s * d, z0),
                    Vec3::new(-w / 2.0 + u * w, -d / 2.0 + s * d, z1),
                    Vec3::new(-w / 2.0 + u * w, -d / 2.0, z0 + s * (z1 - z0)),
                    Vec3::new(-w / 2.0 + u * w, d / 2.0, z0 + s * (z1 - z0)),
                ] {
                    v.push(p);
                    parts.push(part);
                }
            }
        }
    };
    grid(0.0, h, 22, 2); // 1936 base vertices
    grid(h, h + lid, 16, 1); // 1024 lid vertices
    (v, parts)
}

/// Rotates the lid (part 1) about the hinge (axis y through (-0.08, 0, 0.06)) by `angle`.
fn articulate(v: &[Vec3], parts: &[i64], angle: f32) -> Vec<Vec3> {
    let hinge = Vec3::new(-0.08, 0.0, 0.06);
    let q = Quat::from_rotation_y(-angle);
    v.iter()
        .zip(parts)
        .map(|(p, id)| {
            if *id == 1 {
                hinge + q * (*p - hinge)
            } else {
                *p
            }
        })
        .collect()
}

/// Places the hand (local frame) beside the object surface and snaps the near vertices to
/// 1.5 mm outside it: returns hand-in-object-frame joints and vertices.
fn grasp(
    obj: &[Vec3],
    centre: Vec3,
    joints: &[Vec3],
    verts: &[Vec3],
    place: (Quat, Vec3),
) -> (Vec<Vec3>, Vec<Vec3>) {
    let (q, t) = place;
    let j: Vec<Vec3> = joints.iter().map(|p| q * *p + t).collect();
    let mut v: Vec<Vec3> = verts.iter().map(|p| q * *p + t).collect();
    for p in &mut v {
        let (best, d) = obj
            .iter()
            .map(|o| (*o, o.distance(*p)))
            .fold((Vec3::ZERO, f32::MAX), |a, b| if b.1 < a.1 { b } else { a });
        if d < 0.012 {
            let out = (best - centre).normalize_or(Vec3::Z);
            *p = best + out * 0.0015;
        }
    }
    (j, v)
}

/// What one hand does in a sequence.
struct HandPlan {
    /// Placement of the hand template in the object frame for the grasp (None: no grasp).
    place: Option<(Quat, Vec3)>,
    /// First and last frame of the grasp.
    grasp: (usize, usize),
    present: bool,
}

struct Seq {
    name: &'static str,
    frames: usize,
    /// Object vertices in its own frame at each frame (articulation applied).
    object_local: Vec<Vec<Vec3>>,
    parts: Option<Vec<i64>>,
    radian: Option<Vec<f32>>,
    class: i64,
    symmetric: bool,
    /// Right, left.
    hands: [HandPlan; 2],
    /// The lid moves the left hand with it (box only).
    left_on_lid: bool,
}

/// Object pose at frame t: a slow turn about z and a drift.
fn object_pose(t: usize) -> (Quat, Vec3) {
    let s = t as f32 / 30.0;
    (
        Quat::from_rotation_z(0.4 * s) * Quat::from_rotation_x(0.2),
        Vec3::new(0.05 * s, 0.02 * (1.5 * s).sin(), 0.55),
    )
}

fn build(seq: &Seq) -> GroundTruth {
    let t = seq.frames;
    let mut gt_hands = Vec::new();
    for (
        side,
        HandPlan {
            place,
            grasp: (g0, g1),
            present,
        },
    ) in seq.hands.iter().enumerate()
    {
        let (tj, tv) = hand_template(side == 1);
        let local0 = &seq.object_local[*g0];
        let centre = local0.iter().copied().sum::<Vec3>() / local0.len() as f32;
        let (hj, hv) = match place {
            Some(p) => grasp(local0, centre, &tj, &tv, *p),
            None => (tj.clone(), tv.clone()),
        };
        // Before / after the grasp the hand backs off, away from the object's centre.
        let hand_centre = hv.iter().copied().sum::<Vec3>() / hv.len() as f32;
        let away_dir = (hand_centre - centre).normalize_or(Vec3::Z);
        let mut joints = Vec::with_capacity(t * HAND_JOINTS);
        let mut verts = Vec::with_capacity(t * MANO_VERTS);
        for f in 0..t {
            let (q, tr) = object_pose(f);
            let off = if f < *g0 {
                (*g0 - f) as f32 * 0.004
            } else if f > *g1 {
                (f - *g1) as f32 * 0.004
            } else {
                0.0
            };
            let away = away_dir * off;
            let lid = if side == 1 && seq.left_on_lid {
                let a = seq
                    .radian
                    .as_ref()
                    .map_or(0.0, |r| r[f.clamp(*g0, *g1)] - r[*g0]);
                let hinge = Vec3::new(-0.08, 0.0, 0.06);
                Some((Quat::from_rotation_y(-a), hinge))
            } else {
                None
            };
            let to_cam = |p: Vec3| {
                let p = p + away;
                let p = lid.map_or(p, |(lq, h)| h + lq * (p - h));
                q * p + tr
            };
            joints.extend(
                hj.iter()
                    .map(|p| if *present { to_cam(*p) } else { Vec3::ZERO }),
            );
            verts.extend(
                hv.iter()
                    .map(|p| if *present { to_cam(*p) } else { Vec3::ZERO }),
            );
        }
        gt_hands.push(HandFrames {
            verts: Frames::new("demo hand", t, MANO_VERTS, verts).expect("demo sizes"),
            joints: Frames::new("demo joints", t, HAND_JOINTS, joints).expect("demo sizes"),
        });
    }
    let nv = seq.object_local[0].len();
    let object = Frames::from_fn(t, nv, |f, i| {
        let (q, tr) = object_pose(f);
        q * seq.object_local[f][i] + tr
    });
    let mut is_valid = vec![true; t];
    if seq.frames > 60 {
        is_valid[41..44].iter_mut().for_each(|v| *v = false);
    }
    let left = gt_hands.pop().expect("two hands");
    let right = gt_hands.pop().expect("two hands");
    GroundTruth {
        right,
        left,
        object,
        radian: seq.radian.clone(),
        class: Some(vec![seq.class; t]),
        is_valid,
        right_valid: vec![seq.hands[0].present; t],
        left_valid: vec![seq.hands[1].present; t],
        part_ids: seq.parts.clone(),
        diameter: Some(point_set_diameter(&seq.object_local[0])),
        symmetric: seq.symmetric,
    }
}

/// Noisy, shifted copy of the ground truth.
fn predict(gt: &GroundTruth, rng: &mut Rng) -> Prediction {
    let t = gt.num_frames();
    let noisy = |f: &Frames, shift: Vec3, sigma: f32, rng: &mut Rng| {
        Frames::from_fn(t, f.num_points(), |k, i| {
            f.get_frame(k).map_or(Vec3::ZERO, |p| p[i]) + shift + rng.vec(sigma)
        })
    };
    let hand = |h: &HandFrames, shift: Vec3, rng: &mut Rng| HandFrames {
        verts: noisy(&h.verts, shift, 0.001, rng),
        joints: noisy(&h.joints, shift, 0.001, rng),
    };
    // The object: rotated by 5 degrees about its centroid, shifted 10 mm, 1 mm noise.
    let tilt = Quat::from_rotation_x(5f32.to_radians());
    let object = Frames::from_fn(t, gt.object.num_points(), |k, i| {
        let f = gt.object.get_frame(k).unwrap_or(&[]);
        let c = f.iter().copied().sum::<Vec3>() / f.len().max(1) as f32;
        c + tilt * (f[i] - c) + Vec3::new(0.0, 0.01, 0.0)
    });
    let object = noisy(&object, Vec3::ZERO, 0.001, rng);
    Prediction {
        right: hand(&gt.right, Vec3::new(0.008, 0.0, 0.004), rng),
        left: hand(&gt.left, Vec3::new(-0.006, 0.01, 0.0), rng),
        object,
        radian: gt
            .radian
            .as_ref()
            .map(|r| r.iter().map(|x| x + 0.05 + 0.02 * rng.normal()).collect()),
        class: gt.class.as_ref().map(|c| {
            c.iter()
                .map(|x| if rng.uniform() < 0.9 { *x } else { x + 1 })
                .collect()
        }),
    }
}

/// Writes `DIR/gt/NAME.safetensors` and `DIR/pred/NAME.safetensors` for three sequences.
pub fn generate(dir: &Path) -> Result<Vec<String>> {
    let (gt_dir, pred_dir) = (dir.join("gt"), dir.join("pred"));
    for d in [&gt_dir, &pred_dir] {
        std::fs::create_dir_all(d).map_err(|e| hopgpu::error::Error::io(d, e))?;
    }
    // Fingers pointing down along the side of a cylinder, palm towards its axis.
    let side_place = |x: f32, z: f32| {
        let q = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2)
            * Quat::from_rotation_x(std::f32::consts::PI);
        (q, Vec3::new(x, 0.0, z))
    };
    let (box_v, box_parts) = box_with_lid();
    let box_radian: Vec<f32> = (0..90)
        .map(|f| 0.6 * (1.0 - (f as f32 / 20.0).cos()) / 2.0)
        .collect();
    let seqs = [
        Seq {
            name: "arctic_box_grasp",
            frames: 90,
            object_local: box_radian
                .iter()
                .map(|a| articulate(&box_v, &box_parts, *a))
                .collect(),
            parts: Some(box_parts.clone()),
            radian: Some(box_radian.clone()),
            class: 1,
            symmetric: false,
            hands: [
                HandPlan {
                    place: Some((
                        Quat::from_rotation_x(FRAC_PI_2),
                        Vec3::new(-0.03, -0.062, 0.03),
                    )),
                    grasp: (10, 70),
                    present: true,
                },
                HandPlan {
                    place: Some((Quat::from_rotation_x(PI), Vec3::new(-0.02, 0.0, 0.0795))),
                    grasp: (20, 80),
                    present: true,
                },
            ],
            left_on_lid: true,
        },
        Seq {
            name: "epic_bottle_right",
            frames: 60,
            object_local: vec![cylinder(0.035, 0.20, false); 60],
            parts: None,
            radian: None,
            class: 0,
            symmetric: true,
            hands: [
                HandPlan {
                    place: Some(side_place(0.0495, 0.18)),
                    grasp: (5, 50),
                    present: true,
                },
                HandPlan {
                    place: None,
                    grasp: (0, 0),
                    present: false,
                },
            ],
            left_on_lid: false,
        },
        Seq {
            name: "epic_mug_left",
            frames: 45,
            object_local: vec![cylinder(0.04, 0.10, true); 45],
            parts: None,
            radian: None,
            class: 2,
            symmetric: false,
            hands: [
                HandPlan {
                    place: None,
                    grasp: (0, 0),
                    present: false,
                },
                HandPlan {
                    place: Some(side_place(0.0545, 0.12)),
                    grasp: (0, 35),
                    present: true,
                },
            ],
            left_on_lid: false,
        },
    ];
    let mut rng = Rng(2024);
    let mut names = Vec::new();
    for s in &seqs {
        let gt = build(s);
        let pred = predict(&gt, &mut rng);
        write_ground_truth(&gt_dir.join(format!("{}.safetensors", s.name)), &gt)?;
        write_prediction(&pred_dir.join(format!("{}.safetensors", s.name)), &pred)?;
        names.push(s.name.to_string());
    }
    Ok(names)
}
