//! Synthetic EC-fit samples and their evaluation: the synthetic stand-in hand in a grasp-like
//! pose, an object from the template pool touching it (placed by bisection until the deepest
//! hand vertex is 2 mm inside), masks rendered with a rectangular occluder in front, contact
//! pairs from the true contact (dense-hand vertices within 3 mm of the surface — ARCTIC's
//! contact threshold — each with its closest surface point), and a hand initialisation perturbed like a single-image estimate
//! (10–20 mm, 10°). The object is initialised only by EC-fit's initialisation scheme.

use super::problem::OBJECT_PARAMS;
use super::sample::{Camera, Contact, HandInit, ManoParams, Mask, Sample};
use super::FitResult;
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::hand::dense::DenseHand;
use crate::hand::model::{FINGERTIP_VERTS, NUM_VERTS};
use crate::hand::synthetic::flexion_axes;
use crate::hand::{forward_cpu, HandPose, ManoModel};
use crate::kernels::rotations::cpu as rot;
use crate::kernels::sdf::cpu::closest_on_triangle;
use crate::object::{Category, Template};
use crate::render::penetration::{signed_distances, MeshRef};
use crate::render::soft::{cpu::hard_mask, SoftSettings};

/// Hand vertices this close to the object surface (or inside it) are in contact, metres.
pub const CONTACT_M: f32 = 0.003;

/// How a synthetic sample is made.
#[derive(Clone, Debug)]
pub struct SyntheticOptions {
    /// The object's category (its procedural template).
    pub category: Category,
    /// Seed of every random choice.
    pub seed: u64,
    /// Perturb the hand initialisation (10–20 mm, 10° global, 0.05 rad per finger angle).
    pub hand_noise: bool,
    /// Move each object contact point to a random surface point within this distance (m).
    pub contact_noise_m: f32,
}

/// A sample and its ground truth.
#[derive(Clone, Debug)]
pub struct SyntheticSample {
    /// The sample, as [`crate::fit::Sample::load`] would give it.
    pub sample: Sample,
    /// The true hand vertices [778 × 3] (camera frame, metres).
    pub true_hand: Vec<f32>,
    /// The true object vertices [V × 3] (camera frame, metres).
    pub true_object: Vec<f32>,
    /// The true MANO parameters (the initialisation perturbs them when `hand_noise`).
    pub true_hand_params: ManoParams,
}

struct Lcg(u64);
impl Lcg {
    fn unit(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn sym(&mut self) -> f64 {
        2.0 * self.unit() - 1.0
    }
    fn dir(&mut self) -> [f64; 3] {
        loop {
            let v = [self.sym(), self.sym(), self.sym()];
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if n > 0.1 && n <= 1.0 {
                return [v[0] / n, v[1] / n, v[2] / n];
            }
        }
    }
}

fn hand_vertices(model: &ManoModel, p: &ManoParams) -> Vec<f32> {
    super::problem::initial_hand(model, &HandInit::Mano(p.clone()))
}

fn mean3(v: &[f32], ids: impl Iterator<Item = usize>) -> [f64; 3] {
    let mut m = [0.0; 3];
    let mut n = 0.0;
    for i in ids {
        for k in 0..3 {
            m[k] += v[i * 3 + k] as f64;
        }
        n += 1.0;
    }
    m.map(|x| x / n)
}

/// The EPIC-sized camera of the synthetic samples.
pub fn camera() -> Camera {
    Camera {
        fx: 480.0,
        fy: 480.0,
        cx: 228.0,
        cy: 128.0,
        width: 456,
        height: 256,
    }
}

/// Makes one sample (GPU for the signed distances of the placement search).
pub fn generate(gpu: &Gpu, model: &ManoModel, o: &SyntheticOptions) -> Result<SyntheticSample> {
    let mut rng = Lcg(o.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5DEE_CE66);
    let side = model.side;
    // A grasp-like pose: every finger flexed about its own axis by a random share of a fist.
    let axes = flexion_axes(side);
    let fist = [
        1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 1.2, 1.4, 1.0, 0.4, 0.6, 0.8,
    ];
    let share = 0.25 + 0.2 * rng.unit();
    let hand_pose: Vec<f32> = (0..15)
        .flat_map(|j| axes[j].map(|a| a * (fist[j] * share) as f32))
        .collect();
    let orient_axis = rng.dir();
    let orient_angle = 0.6 * rng.unit() + 0.3;
    let global_orient: Vec<f32> = orient_axis
        .iter()
        .map(|a| (a * orient_angle) as f32)
        .collect();
    let mut truth = ManoParams {
        global_orient,
        hand_pose,
        betas: vec![0.0; 10],
        transl: vec![0.0; 3],
        flat_hand_mean: true,
    };
    let v0 = hand_vertices(model, &truth);
    let c0 = mean3(&v0, 0..NUM_VERTS);
    let goal = [0.01 * rng.sym(), 0.01 * rng.sym(), 0.6];
    truth.transl = (0..3).map(|k| (goal[k] - c0[k]) as f32).collect();
    let hand = hand_vertices(model, &truth);
    let host = forward_cpu(
        model,
        HandPose::AxisAngle,
        true,
        &truth.betas,
        &truth.global_orient,
        &truth.hand_pose,
        [truth.transl[0], truth.transl[1], truth.transl[2]],
    );
    let j = |i: usize| {
        [
            host.joints[i * 3],
            host.joints[i * 3 + 1],
            host.joints[i * 3 + 2],
        ]
    };
    let (wrist, index, pinky) = (j(0), j(1), j(7));
    // Palm centre: the wrist and the four finger roots.
    let mut palm = [0.0f64; 3];
    for q in [j(0), j(1), j(4), j(7), j(10)] {
        for k in 0..3 {
            palm[k] += q[k] / 5.0;
        }
    }
    let a = [
        index[0] - wrist[0],
        index[1] - wrist[1],
        index[2] - wrist[2],
    ];
    let b = [
        pinky[0] - wrist[0],
        pinky[1] - wrist[1],
        pinky[2] - wrist[2],
    ];
    let mut n = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let nl = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    n = n.map(|x| x / nl);
    let tips = mean3(&hand, FINGERTIP_VERTS.into_iter());
    if (0..3).map(|k| n[k] * (tips[k] - palm[k])).sum::<f64>() < 0.0 {
        n = n.map(|x| -x);
    }
    // The object: a random rotation, pushed along the palm normal until it touches.
    let template = Template::procedural(&o.category)?;
    let r = rot::axis_angle_to_matrix(rng.dir().map(|x| x * std::f64::consts::PI * rng.unit()));
    let tv: Vec<f32> = template.mesh.flat_vertices();
    let place = |d: f64| -> Vec<f32> {
        tv.chunks_exact(3)
            .flat_map(|p| {
                (0..3).map(move |i| {
                    ((0..3).map(|k| r[i * 3 + k] * p[k] as f64).sum::<f64>() + palm[i] + n[i] * d)
                        as f32
                })
            })
            .collect()
    };
    let faces = &template.mesh.faces;
    let depth = |d: f64| -> Result<f32> {
        let v = place(d);
        let sd = signed_distances(
            gpu,
            &hand,
            MeshRef {
                vertices: &v,
                faces,
            },
        )?;
        Ok(sd
            .chunks_exact(4)
            .map(|r| r[0])
            .fold(f32::NEG_INFINITY, f32::max))
    };
    let (mut lo, mut hi) = (0.0f64, 0.4f64);
    if depth(hi)? > 0.0 {
        return Err(Error::Invalid(
            "synthetic placement: object still inside at 40 cm".into(),
        ));
    }
    for _ in 0..18 {
        let mid = 0.5 * (lo + hi);
        if depth(mid)? > 0.002 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let d = hi;
    let object = place(d);
    // Contacts: dense-hand vertices within CONTACT_M of the surface (or inside), with their
    // closest surface points on the template.
    let dense = DenseHand::new(model)?;
    let dense_v = dense.pose(&hand)?;
    let sd = signed_distances(
        gpu,
        &dense_v,
        MeshRef {
            vertices: &object,
            faces,
        },
    )?;
    let mut contacts = Vec::new();
    let ov = |i: u32| {
        let i = i as usize * 3;
        [object[i] as f64, object[i + 1] as f64, object[i + 2] as f64]
    };
    for (i, row) in sd.chunks_exact(4).enumerate() {
        if row[0] < -CONTACT_M {
            continue;
        }
        let q = [
            dense_v[i * 3] as f64,
            dense_v[i * 3 + 1] as f64,
            dense_v[i * 3 + 2] as f64,
        ];
        let mut best = (f64::INFINITY, 0usize, [0.0; 3]);
        for (fi, f) in faces.iter().enumerate() {
            let c = closest_on_triangle(q, ov(f[0]), ov(f[1]), ov(f[2]));
            let dd = (0..3).map(|k| (c[k] - q[k]).powi(2)).sum::<f64>();
            if dd < best.0 {
                best = (dd, fi, c);
            }
        }
        let (fi, c) = (best.1, best.2);
        let mut fi = fi;
        let mut bary = barycentric(c, ov(faces[fi][0]), ov(faces[fi][1]), ov(faces[fi][2]));
        if o.contact_noise_m > 0.0 {
            // A random face whose centroid is within the noise radius, random barycentrics.
            let near: Vec<usize> = (0..faces.len())
                .filter(|&g| {
                    let m =
                        [0, 1, 2].map(|k| (0..3).map(|c| ov(faces[g][c])[k]).sum::<f64>() / 3.0);
                    (0..3).map(|k| (m[k] - c[k]).powi(2)).sum::<f64>().sqrt()
                        <= o.contact_noise_m as f64
                })
                .collect();
            if !near.is_empty() {
                fi = near[(rng.unit() * near.len() as f64) as usize % near.len()];
                let (u, v) = (rng.unit(), rng.unit());
                let (u, v) = if u + v > 1.0 {
                    (1.0 - u, 1.0 - v)
                } else {
                    (u, v)
                };
                bary = [u, v];
            }
        }
        contacts.push(Contact {
            hand_vertex: i as u32,
            face: fi as u32,
            bary: [bary[0] as f32, bary[1] as f32],
        });
    }
    if contacts.len() < 3 {
        return Err(Error::Invalid(format!(
            "synthetic sample {}: only {} contacts",
            o.seed,
            contacts.len()
        )));
    }
    let cam = camera();
    let (hand_mask, object_mask, occlusion_mask, image) =
        render_masks(&cam, &hand, &model.closed_faces(), &object, faces, &mut rng);
    let init = if o.hand_noise {
        perturb(&truth, &mut rng)
    } else {
        truth.clone()
    };
    let sample = Sample {
        name: format!("synthetic {} seed {}", o.category.name(), o.seed),
        image: Some(image),
        camera: cam,
        hand_mask,
        object_mask,
        occlusion_mask,
        side,
        hand: HandInit::Mano(init),
        object: template,
        contacts,
        pose_priors: Vec::new(),
        dense_to_sparse: None,
    };
    sample.validate()?;
    Ok(SyntheticSample {
        sample,
        true_hand: hand,
        true_object: object,
        true_hand_params: truth,
    })
}

fn barycentric(p: [f64; 3], a: [f64; 3], b: [f64; 3], c: [f64; 3]) -> [f64; 2] {
    let sub = |x: [f64; 3], y: [f64; 3]| [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (v0, v1, v2) = (sub(b, a), sub(c, a), sub(p, a));
    let (d00, d01, d11, d20, d21) = (
        dot(v0, v0),
        dot(v0, v1),
        dot(v1, v1),
        dot(v2, v0),
        dot(v2, v1),
    );
    let den = d00 * d11 - d01 * d01;
    if den.abs() < 1e-30 {
        return [1.0, 0.0];
    }
    let v = (d11 * d20 - d01 * d21) / den;
    let w = (d00 * d21 - d01 * d20) / den;
    // (b0, b1) weigh corners 0 and 1: b0 = 1 − v − w, b1 = v.
    [(1.0 - v - w).clamp(0.0, 1.0), v.clamp(0.0, 1.0)]
}

/// A single-image-like error: 10–20 mm translation, 10° global rotation, 0.05 rad per finger
/// angle.
fn perturb(t: &ManoParams, rng: &mut Lcg) -> ManoParams {
    let mut p = t.clone();
    let dir = rng.dir();
    let mag = 0.010 + 0.010 * rng.unit();
    for (t, d) in p.transl.iter_mut().zip(dir) {
        *t += (d * mag) as f32;
    }
    let noise = rot::axis_angle_to_matrix(rng.dir().map(|x| x * 10f64.to_radians()));
    let g = rot::axis_angle_to_matrix([
        t.global_orient[0] as f64,
        t.global_orient[1] as f64,
        t.global_orient[2] as f64,
    ]);
    let aa = rot::matrix_to_axis_angle(rot::matmul3(&noise, &g));
    p.global_orient = aa.iter().map(|&x| x as f32).collect();
    for v in p.hand_pose.iter_mut() {
        *v += (0.05 * rng.sym()) as f32;
    }
    p
}

/// Hand and object masks (nearest surface wins), an occluding rectangle over part of the
/// object, the occlusion mask (rectangle ∪ hand), and a picture.
fn render_masks(
    cam: &Camera,
    hand: &[f32],
    hand_faces: &[[u32; 3]],
    object: &[f32],
    object_faces: &[[u32; 3]],
    rng: &mut Lcg,
) -> (Mask, Mask, Mask, image::RgbImage) {
    let (w, h) = (cam.width, cam.height);
    let mut verts = hand.to_vec();
    verts.extend_from_slice(object);
    let base = (hand.len() / 3) as u32;
    let mut faces = hand_faces.to_vec();
    faces.extend(object_faces.iter().map(|f| f.map(|v| v + base)));
    let s = SoftSettings {
        width: w,
        height: h,
        fx: cam.fx,
        fy: cam.fy,
        cx: cam.cx,
        cy: cam.cy,
        sigma_ndc2: 1e-4,
        blur_radius_ndc: 0.0,
        faces_per_pixel: 1,
        ndc_side: None,
    };
    let (_, face) = hard_mask(&s, &verts, &faces);
    let nh = hand_faces.len() as i64;
    let mut hm = Mask::zeros(w, h);
    let mut om = Mask::zeros(w, h);
    for (i, &f) in face.iter().enumerate() {
        if f >= 0 && f < nh {
            hm.data[i] = 1.0;
        } else if f >= nh {
            om.data[i] = 1.0;
        }
    }
    // The occluder: a box over a corner of the object's bounding box.
    let (mut lo, mut hi) = ([w, h], [0usize, 0usize]);
    for (i, &v) in om.data.iter().enumerate() {
        if v > 0.5 {
            let (x, y) = (i % w, i / w);
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x + 1), hi[1].max(y + 1)];
        }
    }
    let mut occ = Mask::zeros(w, h);
    let mut rect = Mask::zeros(w, h);
    if hi[0] > lo[0] {
        let (bw, bh) = ((hi[0] - lo[0]) as f64, (hi[1] - lo[1]) as f64);
        let right = rng.unit() < 0.5;
        let (x0, x1) = if right {
            (hi[0] as f64 - 0.35 * bw, hi[0] as f64 + 4.0)
        } else {
            (lo[0] as f64 - 4.0, lo[0] as f64 + 0.35 * bw)
        };
        let (y0, y1) = (hi[1] as f64 - 0.4 * bh, hi[1] as f64 + 4.0);
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f64 + 0.5, y as f64 + 0.5);
                if xf >= x0 && xf < x1 && yf >= y0 && yf < y1 {
                    rect.data[y * w + x] = 1.0;
                }
            }
        }
    }
    for i in 0..w * h {
        if rect.data[i] > 0.5 {
            hm.data[i] = 0.0;
            om.data[i] = 0.0;
        }
        occ.data[i] = rect.data[i].max(hm.data[i]);
    }
    let img = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let i = y as usize * w + x as usize;
        let g = 90 + ((x * 7 + y * 13) % 23) as u8;
        if rect.data[i] > 0.5 {
            image::Rgb([160, 120, 60])
        } else if hm.data[i] > 0.5 {
            image::Rgb([225, 175, 150])
        } else if om.data[i] > 0.5 {
            image::Rgb([90, 140, 220])
        } else {
            image::Rgb([g, g, g])
        }
    });
    (hm, om, occ, img)
}

/// Figures of one fitted synthetic sample (millimetres unless named otherwise).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Evaluation {
    /// Mean object vertex error after stage 1 (best hypothesis by stage-1 loss); the paper's
    /// "Pose L2 error".
    pub object_error_stage1_mm: f64,
    /// Mean object vertex error at the end (the paper's "Pose L2 error").
    pub object_error_mm: f64,
    /// ‖(object centroid − wrist) − the same in the truth‖.
    pub mrrpe_mm: f64,
    /// Mean distance between fitted hand vertices and the fitted object vertices they touch in
    /// the truth (pairs within 3 mm), as ARCTIC's CDev.
    pub cdev_mm: f64,
    /// IoU of the fitted object's visible mask with the target, outside the occluder.
    pub mask_iou: f64,
    /// Mean hand vertex error before stage 3.
    pub hand_error_initial_mm: f64,
    /// Mean hand vertex error after stage 3.
    pub hand_error_mm: f64,
    /// Depth of the deepest fitted-hand vertex inside the fitted object, as Jiang et al. 2021.
    pub penetration_depth_mm: f64,
    /// Penetration volume (cm³, object voxelised at 5 mm), as Jiang et al. 2021.
    pub penetration_volume_cm3: f64,
    /// Wall-clock seconds of the fit, all stages.
    pub seconds: f64,
}

fn mean_dist(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len() / 3;
    (0..n)
        .map(|i| {
            (0..3)
                .map(|k| (a[i * 3 + k] as f64 - b[i * 3 + k] as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum::<f64>()
        / n as f64
}

/// Scores a fit against the truth (the GPU measures the penetration).
pub fn evaluate(
    gpu: &Gpu,
    s: &SyntheticSample,
    r: &FitResult,
    model: &ManoModel,
) -> Result<Evaluation> {
    let best1 = r.curves[0]
        .total
        .last()
        .and_then(|t| (0..t.len()).min_by(|&a, &b| t[a].total_cmp(&t[b])))
        .unwrap_or(r.best);
    let tv: Vec<f32> = s.sample.object.mesh.flat_vertices();
    let stage1 = r.posed_template(
        &r.stage1_params[best1 * OBJECT_PARAMS..(best1 + 1) * OBJECT_PARAMS],
        &tv,
    );
    let wrist = |v: &[f32]| {
        let mut w = [0.0f64; 3];
        for (i, p) in v.chunks_exact(3).enumerate() {
            for k in 0..3 {
                w[k] += model.j_regressor[i] as f64 * p[k] as f64;
            }
        }
        w
    };
    let centroid = |v: &[f32]| mean3(v, 0..v.len() / 3);
    let rel = |h: &[f32], o: &[f32]| {
        let (w, c) = (wrist(h), centroid(o));
        [c[0] - w[0], c[1] - w[1], c[2] - w[2]]
    };
    let (a, b) = (
        rel(&r.hand_final, &r.object_final),
        rel(&s.true_hand, &s.true_object),
    );
    let mrrpe = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
    // CDev: pairs (hand vertex, nearest object vertex) within 3 mm in the truth.
    let mut pairs = Vec::new();
    for i in 0..s.true_hand.len() / 3 {
        let (mut best, mut bj) = (f64::INFINITY, 0);
        for j in 0..s.true_object.len() / 3 {
            let d = (0..3)
                .map(|k| (s.true_hand[i * 3 + k] as f64 - s.true_object[j * 3 + k] as f64).powi(2))
                .sum::<f64>();
            if d < best {
                best = d;
                bj = j;
            }
        }
        if best.sqrt() <= 0.003 {
            pairs.push((i, bj));
        }
    }
    let cdev = if pairs.is_empty() {
        f64::NAN
    } else {
        pairs
            .iter()
            .map(|&(i, j)| {
                (0..3)
                    .map(|k| {
                        (r.hand_final[i * 3 + k] as f64 - r.object_final[j * 3 + k] as f64).powi(2)
                    })
                    .sum::<f64>()
                    .sqrt()
            })
            .sum::<f64>()
            / pairs.len() as f64
    };
    let cam = s.sample.camera;
    let set = SoftSettings {
        width: cam.width,
        height: cam.height,
        fx: cam.fx,
        fy: cam.fy,
        cx: cam.cx,
        cy: cam.cy,
        sigma_ndc2: 1e-4,
        blur_radius_ndc: 0.0,
        faces_per_pixel: 1,
        ndc_side: None,
    };
    let (cov, _) = hard_mask(&set, &r.object_final, &s.sample.object.mesh.faces);
    let (mut inter, mut uni) = (0usize, 0usize);
    for (i, &c) in cov.iter().enumerate() {
        let keep = s.sample.occlusion_mask.data[i] < 0.5;
        let a = c == 1 && keep;
        let b = s.sample.object_mask.data[i] > 0.5 && keep;
        inter += (a && b) as usize;
        uni += (a || b) as usize;
    }
    let hand_faces = model.closed_faces();
    let hand_mesh = MeshRef {
        vertices: &r.hand_final,
        faces: &hand_faces,
    };
    let object_mesh = MeshRef {
        vertices: &r.object_final,
        faces: &s.sample.object.mesh.faces,
    };
    let depth = crate::render::penetration::max_depth(gpu, &r.hand_final, object_mesh)?;
    let volume = crate::render::penetration::volume_cm3(gpu, hand_mesh, object_mesh)?;
    Ok(Evaluation {
        object_error_stage1_mm: 1e3 * mean_dist(&stage1, &s.true_object),
        object_error_mm: 1e3 * mean_dist(&r.object_final, &s.true_object),
        mrrpe_mm: 1e3 * mrrpe,
        cdev_mm: 1e3 * cdev,
        mask_iou: inter as f64 / uni.max(1) as f64,
        hand_error_initial_mm: 1e3 * mean_dist(&r.hand_initial, &s.true_hand),
        hand_error_mm: 1e3 * mean_dist(&r.hand_final, &s.true_hand),
        penetration_depth_mm: 1e3 * depth as f64,
        penetration_volume_cm3: volume,
        seconds: r.seconds.iter().sum(),
    })
}
