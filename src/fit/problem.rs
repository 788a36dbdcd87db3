//! Host-side preparation of a sample for the GPU stages: the render window and its camera,
//! the masks resampled into it, contact geometry, and the object initialisations.

use super::config::{ContactMode, FitConfig, Objective};
pub use super::rebase::Similarity;
use super::sample::Camera;
use super::sample::{HandInit, Mask, Sample};
use crate::error::{Error, Result};
use crate::hand::dense::DenseHand;
use crate::hand::{forward_cpu, HandPose, ManoModel};
use crate::kernels::contact::Csr;
use crate::kernels::rotations::cpu as rot;
use crate::render::soft::SoftSettings;

/// Object parameters per hypothesis: 6D rotation (PyTorch3D rows), translation (metres), log
/// scale — the layout of `kernels::rigid`.
pub const OBJECT_PARAMS: usize = crate::kernels::rigid::PARAMS;
/// Index of the log-scale among a hypothesis's [`OBJECT_PARAMS`].
pub const LOG_SCALE: usize = 9;

/// The render window: a box of the mask image seen at `width` × `height` pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    /// Left edge in mask pixels.
    pub x0: f32,
    /// Top edge in mask pixels.
    pub y0: f32,
    /// Width in mask pixels.
    pub w: f32,
    /// Height in mask pixels.
    pub h: f32,
    /// Width in render pixels.
    pub width: usize,
    /// Height in render pixels.
    pub height: usize,
}

impl Window {
    /// The masks' bounding box (hand ∪ object), grown by `margin` of its size on each side,
    /// kept inside the image, rendered with its longer side at `render_size` pixels.
    pub fn around(masks: &[&Mask], margin: f32, render_size: usize) -> Result<Window> {
        let (mw, mh) = (masks[0].width, masks[0].height);
        let (mut lo, mut hi) = ([usize::MAX; 2], [0usize; 2]);
        for m in masks {
            for (i, &v) in m.data.iter().enumerate() {
                if v > 0.5 {
                    let (x, y) = (i % mw, i / mw);
                    lo = [lo[0].min(x), lo[1].min(y)];
                    hi = [hi[0].max(x + 1), hi[1].max(y + 1)];
                }
            }
        }
        if lo[0] == usize::MAX {
            return Err(Error::Invalid(
                "the hand and object masks are both empty".into(),
            ));
        }
        let (bw, bh) = ((hi[0] - lo[0]) as f32, (hi[1] - lo[1]) as f32);
        let x0 = (lo[0] as f32 - margin * bw).max(0.0);
        let y0 = (lo[1] as f32 - margin * bh).max(0.0);
        let x1 = (hi[0] as f32 + margin * bw).min(mw as f32);
        let y1 = (hi[1] as f32 + margin * bh).min(mh as f32);
        let (w, h) = (x1 - x0, y1 - y0);
        let s = render_size as f32 / w.max(h);
        Ok(Window {
            x0,
            y0,
            w,
            h,
            width: ((w * s).round() as usize).max(1),
            height: ((h * s).round() as usize).max(1),
        })
    }

    /// One render pixel per mask pixel, on whole mask pixels: the box of every mask pixel
    /// above 0 and of `boxes` (mask pixels, [x0, y0, x1, y1]), grown by `margin` of its size
    /// and `pad` pixels on each side, inside the `width` × `height` image. The mask loss over
    /// this window equals the whole image's as long as the silhouettes stay inside it.
    pub fn full_resolution(
        masks: &[&Mask],
        boxes: &[[f32; 4]],
        margin: f32,
        pad: f32,
    ) -> Result<Window> {
        let (mw, mh) = (masks[0].width, masks[0].height);
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for m in masks {
            for (i, &v) in m.data.iter().enumerate() {
                if v > 0.0 {
                    let (x, y) = ((i % mw) as f32, (i / mw) as f32);
                    lo = [lo[0].min(x), lo[1].min(y)];
                    hi = [hi[0].max(x + 1.0), hi[1].max(y + 1.0)];
                }
            }
        }
        for b in boxes.iter().filter(|b| b.iter().all(|v| v.is_finite())) {
            lo = [lo[0].min(b[0]), lo[1].min(b[1])];
            hi = [hi[0].max(b[2]), hi[1].max(b[3])];
        }
        if !lo[0].is_finite() {
            return Err(Error::Invalid(
                "the hand and object masks are both empty".into(),
            ));
        }
        let (bw, bh) = (hi[0] - lo[0], hi[1] - lo[1]);
        let x0 = (lo[0] - margin * bw - pad)
            .floor()
            .clamp(0.0, mw as f32 - 1.0);
        let y0 = (lo[1] - margin * bh - pad)
            .floor()
            .clamp(0.0, mh as f32 - 1.0);
        let x1 = (hi[0] + margin * bw + pad)
            .ceil()
            .clamp(x0 + 1.0, mw as f32);
        let y1 = (hi[1] + margin * bh + pad)
            .ceil()
            .clamp(y0 + 1.0, mh as f32);
        Ok(Window {
            x0,
            y0,
            w: x1 - x0,
            h: y1 - y0,
            width: (x1 - x0) as usize,
            height: (y1 - y0) as usize,
        })
    }

    /// Whether a box of mask pixels [x0, y0, x1, y1] lies inside the window, or reaches past
    /// it only where the image ends (where the whole-image loss cannot see it either).
    pub fn holds(&self, b: [f32; 4], image_w: usize, image_h: usize) -> bool {
        let left = b[0] >= self.x0 || self.x0 <= 0.0;
        let top = b[1] >= self.y0 || self.y0 <= 0.0;
        let right = b[2] <= self.x0 + self.w || self.x0 + self.w >= image_w as f32;
        let bottom = b[3] <= self.y0 + self.h || self.y0 + self.h >= image_h as f32;
        left && top && right && bottom
    }

    /// Render pixels per mask pixel.
    pub fn scale(&self) -> f32 {
        self.width as f32 / self.w
    }

    /// A mask resampled into the window: each render pixel averages 4 × 4 samples.
    pub fn resample(&self, m: &Mask) -> Vec<f32> {
        let s = 1.0 / self.scale();
        let mut out = vec![0.0; self.width * self.height];
        for (i, o) in out.iter_mut().enumerate() {
            let (px, py) = ((i % self.width) as f32, (i / self.width) as f32);
            let mut acc = 0.0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let x = self.x0 + (px + (sx as f32 + 0.5) / 4.0) * s;
                    let y = self.y0 + (py + (sy as f32 + 0.5) / 4.0) * s;
                    let (xi, yi) = (x.floor() as isize, y.floor() as isize);
                    if xi >= 0 && yi >= 0 && (xi as usize) < m.width && (yi as usize) < m.height {
                        acc += m.data[yi as usize * m.width + xi as usize];
                    }
                }
            }
            *o = acc / 16.0;
        }
        out
    }
}

/// Everything the GPU stages need, in plain host arrays.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The render window.
    pub window: Window,
    /// The soft silhouette's camera (the window's, in render pixels) and settings.
    pub soft: SoftSettings,
    /// Object target mask, resampled into the window [h × w] (render pixels).
    pub object_target: Vec<f32>,
    /// Hand mask, resampled into the window [h × w].
    pub hand_target: Vec<f32>,
    /// Occlusion mask, resampled into the window [h × w].
    pub occlusion: Vec<f32>,
    /// The hand's occluder for stage 3 [h × w]: object ∪ (occlusion ∖ hand).
    pub hand_occluder: Vec<f32>,
    /// The object frame's origin for the optimisation: the template contact points' centroid.
    /// Rotating about it instead of the template's own origin decouples rotation from
    /// translation in the contact term (stage 1 converged several times slower without it).
    /// Template coordinates below are relative to it.
    pub origin: [f32; 3],
    /// Object template vertices [V × 3] (metres, relative to `origin`).
    pub object_vertices: Vec<f32>,
    /// Object template faces (vertex ids into `object_vertices`).
    pub object_faces: Vec<[u32; 3]>,
    /// Template-frame object contact points [C × 3] (relative to `origin`).
    pub object_contacts: Vec<f32>,
    /// The initial posed hand [778 × 3] (camera frame, metres).
    pub hand_vertices: Vec<f32>,
    /// The initial hand's contact points [C × 3] (camera frame, metres).
    pub hand_contacts: Vec<f32>,
    /// Dense contact vertices as a sparse map from the 778 MANO vertices ([C × 778]).
    pub contact_map: Csr,
    /// Closed hand faces (the signed-distance grids of the hand).
    pub hand_faces: Vec<[u32; 3]>,
    /// The faces stage 3 draws the hand's silhouette with: the closed ones under
    /// [`Objective::Hopgpu`]; published EC-fit's (the mesh's own, else MANO's open ones) under
    /// [`Objective::EcFit`].
    pub silhouette_hand_faces: Vec<[u32; 3]>,
    /// Size (w, h) in pixels of the image the masks and the camera refer to.
    pub frame_size: [usize; 2],
    /// The initial hand's centroid (trimesh's, area-weighted; camera frame, metres): EC-fit's
    /// centre of rotation.
    pub hand_centroid: [f64; 3],
    /// Each initialisation's pose of the object template (object frame → camera).
    pub init_poses: Vec<Similarity>,
    /// Initial object parameters [B × 10].
    pub init_params: Vec<f32>,
    /// What each initialisation is ("x −90°", "prior 0", "random 3" …).
    pub init_names: Vec<String>,
}

/// The posed 778-vertex hand of an initialisation.
pub fn initial_hand(model: &ManoModel, hand: &HandInit) -> Vec<f32> {
    match hand {
        HandInit::Mesh(m) => m.vertices.clone(),
        HandInit::Mano(m) => {
            let t = [m.transl[0], m.transl[1], m.transl[2]];
            forward_cpu(
                model,
                HandPose::AxisAngle,
                m.flat_hand_mean,
                &m.betas,
                &m.global_orient,
                &m.hand_pose,
                t,
            )
            .vertices
            .iter()
            .map(|&x| x as f32)
            .collect()
        }
    }
}

/// The box [x0, y0, x1, y1] (pixels of `cam`'s image) of the points [N × 3] in front of the
/// camera; an empty box (infinite bounds) when none is.
pub fn project_box(cam: &super::sample::Camera, points: &[f32]) -> [f32; 4] {
    let mut b = [
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    ];
    for p in points.chunks_exact(3) {
        if p[2] <= 0.0 {
            continue;
        }
        let (u, v) = (cam.fx * p[0] / p[2] + cam.cx, cam.fy * p[1] / p[2] + cam.cy);
        b = [b[0].min(u), b[1].min(v), b[2].max(u), b[3].max(v)];
    }
    b
}

/// The sparse map from the 778 MANO vertices to the contacts' hand points [C × 778]: in
/// `Dense` mode the dense vertex itself (an edge midpoint is half of each endpoint), in
/// `Sparse` mode the one MANO vertex the sample's table (or the nearest-vertex rule) names.
pub fn contact_map(dense: &DenseHand, sample: &Sample, mode: ContactMode) -> Result<Csr> {
    let nv = crate::hand::model::NUM_VERTS as u32;
    let table = sample
        .dense_to_sparse
        .as_deref()
        .unwrap_or(&dense.dense_to_sparse);
    if table.len() != crate::hand::dense::NUM_DENSE_VERTS {
        return Err(Error::Invalid(format!(
            "the dense-to-sparse table has {} entries, expected {}",
            table.len(),
            crate::hand::dense::NUM_DENSE_VERTS
        )));
    }
    let rows: Vec<Vec<(u32, f32)>> = sample
        .contacts
        .iter()
        .map(|c| match mode {
            _ if c.hand_vertex < nv => vec![(c.hand_vertex, 1.0)],
            ContactMode::Sparse => vec![(table[c.hand_vertex as usize], 1.0)],
            ContactMode::Dense => {
                let e = dense.edges[(c.hand_vertex - nv) as usize];
                vec![(e[0], 0.5), (e[1], 0.5)]
            }
        })
        .collect();
    Csr::from_rows(&rows, nv as usize)
}

/// A seeded uniform random rotation (from a unit quaternion), row-major.
fn random_rotation(state: &mut u64) -> [f64; 9] {
    let mut next = || {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 11) as f64 / (1u64 << 53) as f64
    };
    let (u1, u2, u3) = (next(), next(), next());
    let tau = std::f64::consts::TAU;
    let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
    let q = [
        a * (tau * u2).sin(),
        a * (tau * u2).cos(),
        b * (tau * u3).sin(),
        b * (tau * u3).cos(),
    ];
    let (w, x, y, z) = (q[3], q[0], q[1], q[2]);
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

/// The initial rotations: about x by −π/2, π/2, 0, π; then the pose priors; then random.
pub fn initial_rotations(count: usize, priors: &[[f32; 9]], seed: u64) -> Vec<(String, [f64; 9])> {
    let half = std::f64::consts::FRAC_PI_2;
    let mut out: Vec<(String, [f64; 9])> = [
        ("x −90°", -half),
        ("x +90°", half),
        ("x 0°", 0.0),
        ("x 180°", 2.0 * half),
    ]
    .iter()
    .map(|&(n, a)| (n.to_string(), rot::axis_angle_to_matrix([a, 0.0, 0.0])))
    .collect();
    for (i, p) in priors.iter().enumerate() {
        out.push((format!("prior {i}"), p.map(|x| x as f64)));
    }
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut r = 0;
    while out.len() < count {
        out.push((format!("random {r}"), random_rotation(&mut state)));
        r += 1;
    }
    out.truncate(count);
    out
}

impl Problem {
    /// Prepares `sample` for fitting with `model` (the MANO model the hand init refers to).
    pub fn new(sample: &Sample, model: &ManoModel, cfg: &FitConfig) -> Result<Problem> {
        cfg.validate()?;
        sample.validate()?;
        let dense = DenseHand::new(model)?;
        let hand_vertices = initial_hand(model, &sample.hand);
        let contact_map = contact_map(&dense, sample, cfg.contact_mode)?;
        let hand_contacts: Vec<f32> = crate::kernels::contact::cpu::sparse_gather(
            &contact_map,
            &hand_vertices.iter().map(|&x| x as f64).collect::<Vec<_>>(),
        )
        .iter()
        .map(|&x| x as f32)
        .collect();
        let raw_contacts = sample.object_contact_points();
        let c = sample.contacts.len() as f64;
        let mean = |p: &[f32]| {
            let mut m = [0.0f64; 3];
            for q in p.chunks_exact(3) {
                for k in 0..3 {
                    m[k] += q[k] as f64 / c;
                }
            }
            m
        };
        let (hm, om) = (mean(&hand_contacts), mean(&raw_contacts));
        let ecfit = cfg.objective == Objective::EcFit;
        // EC-fit rotates about the hand's centroid, with the template in its own frame.
        let origin = if ecfit {
            [0.0; 3]
        } else {
            om.map(|x| x as f32)
        };
        let silhouette_hand_faces = match (ecfit, sample.hand_faces()) {
            (false, _) => model.closed_faces(),
            (true, Some(f)) => f.to_vec(),
            (true, None) => model.faces.clone(),
        };
        let hand_centroid = super::rebase::area_centroid(&hand_vertices, &silhouette_hand_faces);
        let flat: Vec<f32> = sample.object.mesh.flat_vertices();
        let object_centroid = super::rebase::area_centroid(&flat, &sample.object.mesh.faces);
        let centred = |p: &[f32]| -> Vec<f32> {
            p.chunks_exact(3)
                .flat_map(|q| (0..3).map(move |k| q[k] - origin[k]))
                .collect()
        };
        let object_contacts = centred(&raw_contacts);
        let rotations = initial_rotations(cfg.initialisations, &sample.pose_priors, cfg.seed);
        let mut init_params = Vec::new();
        let mut init_names = Vec::new();
        let mut init_poses = Vec::new();
        for (name, r) in rotations {
            let pose = if ecfit {
                // EC-fit: the template rotated about its own origin, less its (unrotated)
                // centroid, at the hand's centroid (`load_object_params`).
                Similarity {
                    s: 1.0,
                    r,
                    t: std::array::from_fn(|k| hand_centroid[k] - object_centroid[k]),
                }
            } else {
                // The (rotated) contact centroid, the origin, onto the hand's.
                let d6 = rot::matrix_to_rot6d(r);
                let mut p = [0.0f32; OBJECT_PARAMS];
                for k in 0..6 {
                    p[k] = d6[k] as f32;
                }
                for k in 0..3 {
                    p[6 + k] = hm[k] as f32;
                }
                Similarity::from_params(&p, origin, true)
            };
            if ecfit {
                init_params.extend(pose.to_params(origin));
            } else {
                let d6 = rot::matrix_to_rot6d(r);
                init_params.extend(d6.iter().map(|&x| x as f32));
                init_params.extend(hm.iter().map(|&x| x as f32));
                init_params.push(0.0);
            }
            init_poses.push(pose);
            init_names.push(name);
        }
        let object_vertices = centred(&flat);
        let mut problem = Problem {
            window: Window {
                x0: 0.0,
                y0: 0.0,
                w: 1.0,
                h: 1.0,
                width: 1,
                height: 1,
            },
            soft: SoftSettings {
                width: 1,
                height: 1,
                fx: 1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
                sigma_ndc2: cfg.sigma,
                blur_radius_ndc: cfg.blur_radius(),
                faces_per_pixel: cfg.faces_per_pixel,
                ndc_side: None,
            },
            object_target: Vec::new(),
            hand_target: Vec::new(),
            occlusion: Vec::new(),
            hand_occluder: Vec::new(),
            origin,
            object_vertices,
            object_faces: sample.object.mesh.faces.clone(),
            object_contacts,
            hand_vertices,
            hand_contacts,
            contact_map,
            hand_faces: model.closed_faces(),
            silhouette_hand_faces,
            frame_size: [sample.camera.width, sample.camera.height],
            hand_centroid,
            init_poses,
            init_params,
            init_names,
        };
        let boxes = problem.boxes(&sample.camera, &problem.init_poses);
        problem.set_window(sample, cfg, &boxes)?;
        Ok(problem)
    }

    /// The boxes (pixels of `cam`'s image) of the hand and of the object under each pose.
    pub fn boxes(&self, cam: &Camera, poses: &[Similarity]) -> Vec<[f32; 4]> {
        let raw: Vec<f32> = self
            .object_vertices
            .chunks_exact(3)
            .flat_map(|q| (0..3).map(move |k| q[k] + self.origin[k]))
            .collect();
        let mut boxes = vec![project_box(cam, &self.hand_vertices)];
        boxes.extend(poses.iter().map(|p| project_box(cam, &p.apply(&raw))));
        boxes
    }

    /// Chooses the render window (holding `boxes` at full resolution) and resamples the masks
    /// into it.
    pub fn set_window(
        &mut self,
        sample: &Sample,
        cfg: &FitConfig,
        boxes: &[[f32; 4]],
    ) -> Result<()> {
        let cam = sample.camera;
        let window = if cfg.full_resolution {
            // The blur radius in frame pixels: farther than it, a face covers nothing.
            let blur_px =
                (cfg.blur_radius() as f64).sqrt() * cam.width.min(cam.height) as f64 / 2.0;
            Window::full_resolution(
                &[&sample.object_mask, &sample.hand_mask],
                boxes,
                cfg.window_margin,
                blur_px as f32 + 2.0,
            )?
        } else {
            Window::around(
                &[&sample.object_mask, &sample.hand_mask],
                cfg.window_margin,
                cfg.render_size,
            )?
        };
        let s = window.scale();
        let soft = SoftSettings {
            width: window.width,
            height: window.height,
            fx: cam.fx * s,
            fy: cam.fy * s,
            cx: (cam.cx - window.x0) * s,
            cy: (cam.cy - window.y0) * s,
            sigma_ndc2: cfg.sigma,
            blur_radius_ndc: cfg.blur_radius(),
            faces_per_pixel: cfg.faces_per_pixel,
            // At full resolution σ and the blur are the whole frame's NDC units, so that the
            // window renders what the frame would; the tuned preset keeps the window's own.
            ndc_side: cfg.full_resolution.then_some(cam.width.min(cam.height)),
        };
        soft.validate()?;
        let object_target = window.resample(&sample.object_mask);
        let hand_target = window.resample(&sample.hand_mask);
        let occlusion = window.resample(&sample.occlusion_mask);
        // The hand is hidden where the object is, and where the occlusion mask says so — but
        // not on its own pixels, which the occlusion mask includes where the hand covers the
        // object.
        let hand_occluder = (0..object_target.len())
            .map(|i| object_target[i].max(occlusion[i] * (1.0 - hand_target[i])))
            .collect();
        self.window = window;
        self.soft = soft;
        self.object_target = object_target;
        self.hand_target = hand_target;
        self.occlusion = occlusion;
        self.hand_occluder = hand_occluder;
        Ok(())
    }

    /// Published EC-fit's centroid constants in this window, in its render pixels: the length
    /// the centroid distance is divided by (the frame's height) and an empty silhouette's
    /// centroid (the frame's centre), (row, col).
    pub fn ecfit_centroid_constants(&self) -> (f32, [f32; 2]) {
        let sc = self.window.scale();
        let [fw, fh] = self.frame_size.map(|x| x as f32);
        (
            fh * sc,
            [
                (fh / 2.0 - self.window.y0) * sc,
                (fw / 2.0 - self.window.x0) * sc,
            ],
        )
    }

    /// Published EC-fit's mask-loss form in this window ([`Self::ecfit_centroid_constants`]).
    pub fn ecfit_mask_form(&self) -> crate::kernels::mask_loss::MaskLossForm {
        let (centroid_norm, empty_centroid) = self.ecfit_centroid_constants();
        crate::kernels::mask_loss::MaskLossForm::EcFit {
            centroid_norm,
            empty_centroid,
        }
    }

    /// Hypotheses fitted at once.
    pub fn batch(&self) -> usize {
        self.init_names.len()
    }
}
