//! WiLoR as a standalone hand estimator: rolpotamias/WiLoR's `WiLoR.forward_step`
//! (`wilor/models/wilor.py`) from its Lightning `state_dict` (`wilor_final.ckpt`), in one plan
//! and one submit, with the demo's crop, flip and camera conventions on the host.
//!
//! ```text
//! crop [B, 3, 256, 256] (normalised; left hands mirrored) ─► x[:, :, :, 32:-32]
//!   ─► WilorVit (backbone.*) ─► hand tokens [B, 192, D] + first estimate (6D pose, β, cam)
//!   ─► 6D → R (WiLoR's rot6d_to_rotmat: the two numbers triples are columns) ─► MANO (right,
//!      rotation matrices, flat hand mean, no translation) ─► first vertices
//!   ─► RefineNet (refine_net.*) ─► raw estimate + deltas ─► 6D → R ─► MANO
//!   ─► pred_vertices, pred_keypoints_3d (21, OpenPose order), pred_cam,
//!      pred_cam_t = (tx, ty, 2·5000/(256·s + 1e-9)), pred_keypoints_2d (focal 5000/256, centre 0)
//! ```
//!
//! The demo conventions ([`HandCrop`], [`to_frame`]): box → centre and side `rescale · max(w,
//! h)` (`demo.py`: rescale 2.0); a left hand (`right == 0`) is cropped from the mirrored image
//! (`img[:, ::-1]`, centre x → W − 1 − x) and its outputs are mirrored back (vertices' and
//! joints' x and `pred_cam[1]` negated); the full-frame translation is `cam_crop_to_full` with
//! focal `5000/256 · max(W, H)` and the principal point at the image centre.

use serde::{Deserialize, Serialize};

use super::wilor::{cpu as vit_cpu, WilorVit, WilorVitConfig, NUM_BETAS};
use super::wilor_refine::{cpu as refine_cpu, RefineConfig, RefineNet, Refined};
use crate::error::{Error, FieldCheck, Result};
use crate::fit::sample::ManoParams;
use crate::gpu::DType;
use crate::gpu::{Gpu, Plan, PlanBuilder, Tensor, Value};
use crate::hand::model::{NUM_VERTS, OPENPOSE_ORDER};
use crate::hand::{forward_cpu, HandPose, ManoInputs, ManoLayer, ManoModel, Side};
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::preprocess::BoxCrop;
use crate::kernels::preprocess::{self, BoxCropDesc};
use crate::kernels::rotations::cpu as rc;
use crate::kernels::vertex_sample::{self, cpu as vs};
use crate::kernels::{rotations, vertex_sample::CAM_EPS};
use crate::nn::weights::{HostTensor, Loader, WeightStore};

/// Keypoints per hand: 16 MANO joints and 5 fingertips, OpenPose order.
pub const NUM_KEYPOINTS: usize = OPENPOSE_ORDER.len();
/// Joints with a rotation (global orientation + 15).
const ROT_JOINTS: usize = 16;

/// The whole model's hyper-parameters (serde; left-out keys take [`full`]'s values).
///
/// [`full`]: WilorModelConfig::full
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WilorModelConfig {
    /// The backbone (`backbone.*`); must have its MANO tokens.
    pub backbone: WilorVitConfig,
    /// The refinement net (`refine_net.*`); its feature width is the backbone's `dim`.
    pub refine: RefineConfig,
    /// Side of the square input crop (`MODEL.IMAGE_SIZE`: 256); the backbone sees its centred
    /// `backbone.img_w` columns.
    pub image_size: usize,
}

impl Default for WilorModelConfig {
    fn default() -> Self {
        Self::full()
    }
}

impl WilorModelConfig {
    /// WiLoR as published (`wilor_final.ckpt`).
    pub fn full() -> Self {
        WilorModelConfig {
            backbone: WilorVitConfig::full(),
            refine: RefineConfig::default(),
            image_size: 256,
        }
    }

    /// A small model of the same structure (64-pixel crops, a 4 × 3 grid, width 32): random
    /// weights of it check the pipeline, not a trained model.
    pub fn tiny() -> Self {
        WilorModelConfig {
            backbone: WilorVitConfig::tiny(),
            refine: RefineConfig::default(),
            image_size: 64,
        }
    }

    /// Checks every field, naming the bad ones.
    pub fn validate(&self) -> Result<()> {
        let mut c = FieldCheck::new("WiLoR model config");
        c.absorb("backbone.", self.backbone.check());
        let b = &self.backbone;
        self.refine.check(&mut c, b.dim);
        c.require(b.mano_tokens, || {
            "backbone.mano_tokens must be true: WiLoR refines the backbone's MANO estimate".into()
        })
        .require(self.refine.npose == b.npose(), || {
            format!(
                "refine.npose {} must equal the backbone's (num_hand_joints + 1) · 6 = {}",
                self.refine.npose,
                b.npose()
            )
        })
        .require(b.num_hand_joints == ROT_JOINTS - 1, || {
            format!(
                "backbone.num_hand_joints {} must be MANO's 15",
                b.num_hand_joints
            )
        })
        .require(
            self.image_size == b.img_h
                && self.image_size >= b.img_w
                && (self.image_size - b.img_w) % 2 == 0,
            || {
                format!(
                    "image_size {} must equal backbone.img_h {} and exceed backbone.img_w {} by an \
                     even number of columns",
                    self.image_size, b.img_h, b.img_w
                )
            },
        );
        if c.ok() {
            let (gh, gw) = b.grid();
            c.require(gh >= 2 && gw >= 2, || {
                format!("the {gh} × {gw} token grid is too small to sample (needs 2 × 2)")
            });
        }
        c.finish()
    }

    /// Reads the config from a store's `config` metadata (JSON), else the full model's.
    pub fn from_store(store: &WeightStore) -> Result<WilorModelConfig> {
        let c = match store.metadata("config") {
            Some(j) => serde_json::from_str(j)
                .map_err(|e| Error::format(store.source(), format!("config metadata: {e}")))?,
            None => Self::full(),
        };
        c.validate()?;
        Ok(c)
    }
}

/// WiLoR on the device.
#[derive(Clone, Debug)]
pub struct WilorModel {
    /// The configuration it was loaded with.
    pub config: WilorModelConfig,
    /// The backbone.
    pub backbone: WilorVit,
    /// The refinement net.
    pub refine: RefineNet,
    /// The right-hand MANO layer (WiLoR runs every hand as a right one).
    pub mano: ManoLayer,
}

/// What a [`WilorPlan`] keeps (WiLoR's output names).
#[derive(Clone, Copy, Debug)]
pub struct WilorValues {
    /// `pred_cam` [B, 3] (crop camera, before the demo's mirror).
    pub pred_cam: Value,
    /// `pred_cam_t` [B, 3].
    pub pred_cam_t: Value,
    /// `pred_mano_params` rotations [B, 16, 3, 3]: global orientation, then the 15 joints.
    pub rotations: Value,
    /// `pred_mano_params['betas']` [B, 10].
    pub betas: Value,
    /// `pred_vertices` [B, 778, 3].
    pub vertices: Value,
    /// `pred_keypoints_3d` [B, 21, 3].
    pub keypoints_3d: Value,
    /// `pred_keypoints_2d` [B, 21, 2].
    pub keypoints_2d: Value,
    /// The backbone's raw first estimate: 6D pose [B, 96], betas [B, 10], cam [B, 3].
    pub first: [Value; 3],
    /// The refined raw 6D pose [B, 96].
    pub pose_6d: Value,
}

/// A compiled forward for `batch` crops.
pub struct WilorPlan {
    /// The plan (one submit).
    pub plan: Plan,
    /// What it keeps.
    pub values: WilorValues,
    /// Crops per run.
    pub batch: usize,
    input: Tensor,
    _zero_transl: Tensor,
    /// For [`WilorModel::plan_frame`]: the frame, the crop box table and its description.
    frame: Option<(Tensor, Tensor, BoxCropDesc)>,
}

/// Host copies of WiLoR's outputs for a batch (row-major, per crop).
#[derive(Clone, Debug, PartialEq)]
pub struct WilorOutputs {
    /// Crops.
    pub batch: usize,
    /// `pred_cam` [B, 3] `(s, tx, ty)`.
    pub pred_cam: Vec<f32>,
    /// `pred_cam_t` [B, 3].
    pub pred_cam_t: Vec<f32>,
    /// Rotation matrices [B, 16, 3, 3] (row-major, acting on column vectors).
    pub rotations: Vec<f32>,
    /// [B, 10].
    pub betas: Vec<f32>,
    /// [B, 778, 3] (no translation).
    pub vertices: Vec<f32>,
    /// [B, 21, 3].
    pub keypoints_3d: Vec<f32>,
    /// [B, 21, 2], crop-normalised (focal 5000/256, centre 0).
    pub keypoints_2d: Vec<f32>,
    /// The backbone's raw first estimate `(6D pose [B, 96], betas [B, 10], cam [B, 3])`.
    pub first: [Vec<f32>; 3],
    /// The refined raw 6D pose [B, 96].
    pub pose_6d: Vec<f32>,
}

impl WilorModel {
    /// Loads `{prefix}backbone.*` and `{prefix}refine_net.*` (WiLoR's checkpoint: prefix `""`;
    /// tensors elsewhere — `discriminator.*`, `mano.*` — are ignored) with the right-hand MANO
    /// model. Every missing, unexpected (under the two parts), mis-shaped or non-finite tensor
    /// is reported at once.
    pub fn load(
        gpu: &Gpu,
        store: &WeightStore,
        prefix: &str,
        config: &WilorModelConfig,
        mano_right: &ManoModel,
    ) -> Result<WilorModel> {
        config.validate()?;
        if mano_right.side != Side::Right {
            return Err(Error::Invalid(format!(
                "WiLoR runs every hand through the right MANO model; {} is a {:?} hand",
                mano_right.source, mano_right.side
            )));
        }
        let mut lb = Loader::new(gpu, store, prefix);
        let backbone = WilorVit::load(&mut lb, "backbone.", &config.backbone);
        let mut lr = Loader::new(gpu, store, prefix);
        let refine = RefineNet::load(
            &mut lr,
            "refine_net.",
            &config.refine,
            config.backbone.dim,
            config.backbone.grid(),
        );
        let mut problems = Vec::new();
        for r in [lb.finish("backbone."), lr.finish("refine_net.")] {
            match r {
                Ok(()) => {}
                Err(Error::Weights { problems: p, .. }) => problems.extend(p),
                Err(e) => return Err(e),
            }
        }
        if !problems.is_empty() {
            return Err(Error::Weights {
                source: store.source().to_string(),
                problems,
            });
        }
        Ok(WilorModel {
            config: config.clone(),
            backbone: backbone?,
            refine: refine?,
            mano: ManoLayer::new(gpu, mano_right)?,
        })
    }

    /// Compiles the forward for `batch` normalised crops [batch, 3, S, S] (S = `image_size`).
    pub fn plan(&self, gpu: &Gpu, batch: usize) -> Result<WilorPlan> {
        self.build(gpu, batch, None)
    }

    /// A plan that cuts its `batch` crops from one `width × height` frame itself (the batched
    /// crop kernel, boxes a runtime table): crop and model in one submit. Run it with
    /// [`estimate`].
    pub fn plan_frame(
        &self,
        gpu: &Gpu,
        width: usize,
        height: usize,
        batch: usize,
    ) -> Result<WilorPlan> {
        self.build(gpu, batch, Some((width, height)))
    }

    fn build(&self, gpu: &Gpu, batch: usize, frame: Option<(usize, usize)>) -> Result<WilorPlan> {
        if batch == 0 {
            return Err(Error::Invalid(
                "WiLoR plan: batch must be at least 1".into(),
            ));
        }
        let s = self.config.image_size;
        let input = gpu.zeros("wilor.crops", &[batch, 3, s, s])?;
        let zero = gpu.zeros("wilor.mano_transl (zero)", &[batch, 3])?;
        let mut p = PlanBuilder::new(gpu);
        let x = p.external(&input);
        let z = p.external(&zero);
        let frame = match frame {
            None => None,
            Some((w, h)) => {
                let d = BoxCropDesc::imagenet(w, h, 1, batch, s, s);
                d.validate()?;
                let pixels = w
                    .checked_mul(h)
                    .ok_or_else(|| Error::Invalid("WiLoR frame size overflows".into()))?;
                let img = gpu.zeros("wilor.frame (packed RGB8)", &[pixels])?;
                let boxes = gpu.zeros("wilor.crop boxes", &[batch, preprocess::BOX_WORDS])?;
                let (iv, bv) = (p.external(&img), p.external(&boxes));
                preprocess::crop_boxes_antialias(&mut p, &d, iv, bv, x)?;
                Some((img, boxes, d))
            }
        };
        let cut = self.backbone.crop(&mut p, x)?;
        let o = self.backbone.forward_all(&mut p, cut)?;
        let m = o.mano.ok_or_else(|| {
            Error::Invalid("WiLoR's backbone has no MANO tokens (mano_tokens: false)".into())
        })?;
        let first = Refined {
            hand_pose: m.hand_pose,
            betas: m.betas,
            cam: m.cam,
        };
        let rot0 = wilor_rotations(&mut p, batch, m.hand_pose, "wilor.first")?;
        let mano0 = self.mano_forward(&mut p, batch, rot0, m.betas, z)?;
        let r = self.refine.forward(&mut p, o.hand_tokens, mano0, &first)?;
        let rot = wilor_rotations(&mut p, batch, r.hand_pose, "wilor.pred")?;
        let out = {
            let (go, hp) = split_rotations(&mut p, batch, rot)?;
            let inputs = ManoInputs {
                betas: r.betas,
                global_orient: go,
                hand_pose: hp,
                transl: z,
            };
            self.mano
                .forward(&mut p, HandPose::Matrices, true, batch, &inputs)?
        };
        let (f, res) = (self.config.refine.focal_length, s as f32);
        let cam_t = p.temp("wilor.pred_cam_t", &[batch, 3])?;
        vertex_sample::cam_translation(&mut p, r.cam, f, res, cam_t)?;
        let kp2 = p.temp("wilor.pred_keypoints_2d", &[batch, NUM_KEYPOINTS, 2])?;
        vertex_sample::project_weak(&mut p, batch, out.keypoints, r.cam, f, res, kp2)?;
        let values = WilorValues {
            pred_cam: r.cam,
            pred_cam_t: cam_t,
            rotations: rot,
            betas: r.betas,
            vertices: out.vertices,
            keypoints_3d: out.keypoints,
            keypoints_2d: kp2,
            first: [m.hand_pose, m.betas, m.cam],
            pose_6d: r.hand_pose,
        };
        for v in [
            cam_t,
            rot,
            r.betas,
            out.vertices,
            out.keypoints,
            kp2,
            r.cam,
            m.hand_pose,
            m.betas,
            m.cam,
            r.hand_pose,
        ] {
            p.keep(v);
        }
        Ok(WilorPlan {
            plan: p.build()?,
            values,
            batch,
            input,
            _zero_transl: zero,
            frame,
        })
    }

    /// MANO on rotation matrices [B, 16, 3, 3] with no translation → the vertices.
    fn mano_forward(
        &self,
        p: &mut PlanBuilder,
        batch: usize,
        rot: Value,
        betas: Value,
        zero: Value,
    ) -> Result<Value> {
        let (go, hp) = split_rotations(p, batch, rot)?;
        let inputs = ManoInputs {
            betas,
            global_orient: go,
            hand_pose: hp,
            transl: zero,
        };
        Ok(self
            .mano
            .forward(p, HandPose::Matrices, true, batch, &inputs)?
            .vertices)
    }
}

/// WiLoR's `rot6d_to_rotmat` on [B, 16·6]: Gram–Schmidt on the columns a1 = d[0..3],
/// a2 = d[3..6] — PyTorch3D's on the rows, transposed.
fn wilor_rotations(p: &mut PlanBuilder, batch: usize, d6: Value, name: &str) -> Result<Value> {
    let rows = p.temp(&format!("{name}.rot6d_rows"), &[batch * ROT_JOINTS, 3, 3])?;
    rotations::rot6d_to_matrix(p, d6, rows)?;
    let out = p.temp(&format!("{name}.rotations"), &[batch, ROT_JOINTS, 3, 3])?;
    layout::transpose(p, batch * ROT_JOINTS, 3, 3, rows, out)?;
    Ok(out)
}

/// [B, 16, 9] → (global orientation [B, 9], hand pose [B, 135]).
fn split_rotations(p: &mut PlanBuilder, batch: usize, rot: Value) -> Result<(Value, Value)> {
    let go = p.temp("wilor.global_orient", &[batch, 9])?;
    let hp = p.temp("wilor.hand_pose", &[batch, 135])?;
    for (dst, off, cols) in [(go, 0, 9), (hp, 9, 135)] {
        let d = CopyDesc {
            batch,
            rows: 1,
            cols,
            from: Block {
                off,
                batch_stride: 144,
                row_stride: 144,
            },
            to: Block {
                off: 0,
                batch_stride: cols,
                row_stride: cols,
            },
        };
        layout::copy2d(p, &d, rot, dst)?;
    }
    Ok((go, hp))
}

impl WilorPlan {
    /// For a [`WilorModel::plan_frame`] plan: uploads the frame and the box table of `crops`
    /// (S = the model's `image_size`), so that the next run cuts them itself.
    pub fn set_frame(
        &self,
        gpu: &Gpu,
        image: &image::RgbImage,
        crops: &[HandCrop],
        s: usize,
    ) -> Result<()> {
        let (w, h) = (image.width() as usize, image.height() as usize);
        let Some((img, boxes, d)) = &self.frame else {
            return Err(Error::Invalid(
                "this WiLoR plan takes crops (set_input); cut them from a frame with a plan \
                 from WilorModel::plan_frame"
                    .into(),
            ));
        };
        if (d.width, d.height) != (w, h) {
            return Err(Error::shape(
                "WiLoR frame",
                format!("{}×{} pixels (the plan's size)", d.width, d.height),
                format!("{w}×{h}"),
            ));
        }
        if crops.len() != self.batch {
            return Err(Error::Invalid(format!(
                "{} hand crops for a WiLoR plan of {}",
                crops.len(),
                self.batch
            )));
        }
        let items: Vec<BoxCrop> = crops.iter().map(|c| c.box_crop(0, s)).collect();
        gpu.write(boxes, &preprocess::pack_boxes(d, &items)?)?;
        gpu.write(img, &preprocess::pack_rgb8(image.as_raw()))
    }

    /// Uploads `crops` [batch, 3, S, S] (normalised RGB, ImageNet statistics).
    pub fn set_input(&self, gpu: &Gpu, crops: &[f32]) -> Result<()> {
        let n: usize = self.input.shape().iter().product();
        if crops.len() != n {
            return Err(Error::shape(
                "WiLoR crops",
                format!("{:?} = {n} values", self.input.shape()),
                format!("{} values", crops.len()),
            ));
        }
        gpu.write(&self.input, crops)
    }

    /// Runs the plan (one submit) on the crops last set.
    pub fn run(&self, gpu: &Gpu) -> Result<()> {
        self.plan.run(gpu)
    }

    /// Reads every kept value back; a NaN or infinity anywhere is an error naming the output.
    pub fn outputs(&self, gpu: &Gpu) -> Result<WilorOutputs> {
        let v = &self.values;
        let read = |val: Value, what: &str| -> Result<Vec<f32>> {
            let t = self
                .plan
                .output(val)
                .ok_or_else(|| Error::Invalid(format!("WiLoR plan did not keep {what}")))?;
            let x = gpu.download(t)?;
            if let Some(i) = x.iter().position(|a| !a.is_finite()) {
                return Err(Error::Invalid(format!(
                    "WiLoR's {what}[{i}] is not finite (check the weights and the crops)"
                )));
            }
            Ok(x)
        };
        Ok(WilorOutputs {
            batch: self.batch,
            pred_cam: read(v.pred_cam, "pred_cam")?,
            pred_cam_t: read(v.pred_cam_t, "pred_cam_t")?,
            rotations: read(v.rotations, "rotations")?,
            betas: read(v.betas, "betas")?,
            vertices: read(v.vertices, "pred_vertices")?,
            keypoints_3d: read(v.keypoints_3d, "pred_keypoints_3d")?,
            keypoints_2d: read(v.keypoints_2d, "pred_keypoints_2d")?,
            first: [
                read(v.first[0], "first hand_pose")?,
                read(v.first[1], "first betas")?,
                read(v.first[2], "first cam")?,
            ],
            pose_6d: read(v.pose_6d, "refined 6D pose")?,
        })
    }
}

/// WiLoR's 6D → our row-major matrix.
fn rot6d_wilor(d: &[f32]) -> [f64; 9] {
    crate::hand::rotations::wilor_6d_to_matrix(std::array::from_fn(|i| d[i] as f64))
}

/// The CPU twin of [`WilorModel::plan`] + run: `crops` [b, 3, S, S] → the outputs, composed
/// of the kernels' twins and `hand::forward_cpu`.
pub fn cpu_forward(
    store: &WeightStore,
    prefix: &str,
    config: &WilorModelConfig,
    mano_right: &ManoModel,
    crops: &[f32],
    b: usize,
) -> Result<WilorOutputs> {
    config.validate()?;
    let c = &config.backbone;
    let s = config.image_size;
    if b == 0 || crops.len() != b * 3 * s * s {
        return Err(Error::shape(
            "WiLoR CPU crops",
            format!("{b} × 3 × {s} × {s} values"),
            format!("{}", crops.len()),
        ));
    }
    let cut = vit_cpu::crop(crops, b, 3, s, s, c.img_w);
    let vp = format!("{prefix}backbone.");
    let (tokens, mano) = vit_cpu::forward_all(store, &vp, c, &cut, b)?;
    let (p0, b0, c0) =
        mano.ok_or_else(|| Error::Invalid("WiLoR's backbone has no MANO tokens".into()))?;
    let mano_all = |pose: &[f32], betas: &[f32]| -> (Vec<f32>, Vec<f32>, Vec<f32>) {
        let (mut rots, mut verts, mut kps) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..b {
            let r: Vec<f32> = (0..ROT_JOINTS)
                .flat_map(|j| rot6d_wilor(&pose[(i * ROT_JOINTS + j) * 6..]))
                .map(|x| x as f32)
                .collect();
            let h = forward_cpu(
                mano_right,
                HandPose::Matrices,
                true,
                &betas[i * NUM_BETAS..(i + 1) * NUM_BETAS],
                &r[..9],
                &r[9..],
                [0.0; 3],
            );
            rots.extend(r);
            verts.extend(h.vertices.iter().map(|&x| x as f32));
            kps.extend(h.keypoints.iter().map(|&x| x as f32));
        }
        (rots, verts, kps)
    };
    let (_, v0, _) = mano_all(&p0, &b0);
    let rp = format!("{prefix}refine_net.");
    let (pose, betas, cam) = refine_cpu::forward(
        store,
        &rp,
        &config.refine,
        c.dim,
        c.grid(),
        b,
        &tokens,
        &v0,
        (&p0, &b0, &c0),
    )?;
    let (rots, verts, kps) = mano_all(&pose, &betas);
    let (f, res) = (config.refine.focal_length as f64, s as f64);
    let cam3 = |i: usize| {
        [
            cam[3 * i] as f64,
            cam[3 * i + 1] as f64,
            cam[3 * i + 2] as f64,
        ]
    };
    let cam_t: Vec<f32> = (0..b)
        .flat_map(|i| vs::cam_translation(cam3(i), f, res))
        .map(|x| x as f32)
        .collect();
    let kp2: Vec<f32> = (0..b * NUM_KEYPOINTS)
        .flat_map(|k| {
            let q = &kps[3 * k..3 * k + 3];
            vs::project_weak(
                [q[0] as f64, q[1] as f64, q[2] as f64],
                cam3(k / NUM_KEYPOINTS),
                f,
                res,
            )
        })
        .map(|x| x as f32)
        .collect();
    Ok(WilorOutputs {
        batch: b,
        pred_cam: cam,
        pred_cam_t: cam_t,
        rotations: rots,
        betas,
        vertices: verts,
        keypoints_3d: kps,
        keypoints_2d: kp2,
        first: [p0, b0, c0],
        pose_6d: pose,
    })
}

/// WiLoR demo's crop of one hand: centre and side in the frame's pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandCrop {
    /// Box centre (x, y), pixels of the unmirrored frame.
    pub center: [f64; 2],
    /// Side of the square crop: `rescale · max(w, h)`.
    pub size: f64,
    /// Right hand (`right == 1`); a left hand is cropped from the mirrored frame.
    pub right: bool,
}

/// `demo.py`'s `--rescale_factor` default.
pub const DEMO_RESCALE: f64 = 2.0;

impl HandCrop {
    /// From a detection box `[x0, y0, x1, y1]` (pixels), as `ViTDetDataset` does with no
    /// `BBOX_SHAPE`: centre of the box, side `rescale · max(x1 − x0, y1 − y0)`.
    pub fn from_box(bbox: [f64; 4], right: bool, rescale: f64) -> Result<HandCrop> {
        let [x0, y0, x1, y1] = bbox;
        if !bbox.iter().all(|v| v.is_finite()) || x1 <= x0 || y1 <= y0 {
            return Err(Error::Invalid(format!(
                "hand box {bbox:?}: needs finite x0 < x1 and y0 < y1 (pixels)"
            )));
        }
        if !(rescale.is_finite() && rescale > 0.0) {
            return Err(Error::Invalid(format!(
                "box rescale factor {rescale} must be positive"
            )));
        }
        Ok(HandCrop {
            center: [(x0 + x1) / 2.0, (y0 + y1) / 2.0],
            size: rescale * (x1 - x0).max(y1 - y0),
            right,
        })
    }

    /// The crop as one item of `kernels::preprocess::crop_boxes_antialias` (the unmirrored
    /// frame `image` of the batch, `out × out`), equal to WiLoR's `cv2.warpAffine` map
    /// `src = c + (dst − out/2) · size/out` (pixel centres at integers): a right hand's box
    /// directly; a left hand's with `mirror` — the kernel mirrors the output columns about `(out − 1)/2`, while
    /// WiLoR mirrors the frame and keeps its crop centre at column `out/2`, so the box moves by
    /// one output pixel (`size/out` source pixels) to the right to give WiLoR's crop exactly.
    /// `blur_sigma` is WiLoR's anti-aliasing σ ([`HandCrop::antialias_sigma`], 0 when it does
    /// not blur), applied by `crop_boxes_antialias`.
    pub fn box_crop(&self, image: usize, out: usize) -> BoxCrop {
        let s = self.size / out as f64;
        let cx = if self.right {
            self.center[0]
        } else {
            self.center[0] + s
        };
        let corner = |c: f64| (c - self.size / 2.0 - s / 2.0 + 0.5) as f32;
        BoxCrop {
            image,
            rect: Some([
                corner(cx),
                corner(self.center[1]),
                self.size as f32,
                self.size as f32,
            ]),
            mirror: !self.right,
            blur_sigma: self.antialias_sigma(out).unwrap_or(0.0) as f32,
        }
    }

    /// WiLoR's anti-aliasing: the σ of the Gaussian blur of the whole frame before the warp,
    /// `(f − 1)/2` with `f = size / out / 2`, when `f > 1.1`; else `None`.
    pub fn antialias_sigma(&self, out: usize) -> Option<f64> {
        let f = self.size / out as f64 / 2.0;
        (f > 1.1).then_some((f - 1.0) / 2.0)
    }
}

/// One hand in the frame, after the demo's conventions.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameHand {
    /// Which hand.
    pub side: Side,
    /// `pred_cam` with tx mirrored for a left hand.
    pub pred_cam: [f32; 3],
    /// `cam_crop_to_full`: translation in the frame's camera, metres.
    pub cam_t_full: [f32; 3],
    /// `5000/256 · max(W, H)`, pixels.
    pub focal: f32,
    /// The frame's (width, height).
    pub img_size: [f32; 2],
    /// Vertices [778, 3] (x mirrored for a left hand), without the translation.
    pub vertices: Vec<f32>,
    /// Keypoints [21, 3] likewise.
    pub keypoints_3d: Vec<f32>,
    /// Keypoints projected into the frame (pixels), principal point at the frame's centre.
    pub keypoints_2d: Vec<f32>,
    /// The σ (source pixels) of the anti-aliasing blur applied before this crop, as WiLoR
    /// blurs the whole frame before a crop this large (`skimage` gaussian, see
    /// [`HandCrop::antialias_sigma`]); `None`: no blur.
    pub antialias_sigma: Option<f64>,
    /// MANO parameters for this side's MANO model, axis-angle: WiLoR's rotations (right hand),
    /// mirrored (`(x, y, z) → (x, −y, −z)` per joint) for a left hand; translation
    /// `cam_t_full`; flat hand mean.
    pub mano: ManoParams,
}

/// Applies the demo's conventions to crop `i` of `out`, cropped as `crop` from a `width ×
/// height` frame, with the model's `focal_length` and `image_size`.
pub fn to_frame(
    out: &WilorOutputs,
    i: usize,
    crop: &HandCrop,
    width: usize,
    height: usize,
    config: &WilorModelConfig,
) -> Result<FrameHand> {
    if i >= out.batch {
        return Err(Error::Invalid(format!(
            "crop {i} of a batch of {}",
            out.batch
        )));
    }
    let m = if crop.right { 1.0 } else { -1.0 };
    let c = &out.pred_cam[3 * i..3 * i + 3];
    let pred_cam = [c[0], m as f32 * c[1], c[2]];
    let (w, h) = (width as f64, height as f64);
    let focal = config.refine.focal_length as f64 / config.image_size as f64 * w.max(h);
    // cam_crop_to_full
    let bs = crop.size * pred_cam[0] as f64 + CAM_EPS;
    let t = [
        2.0 * (crop.center[0] - w / 2.0) / bs + pred_cam[1] as f64,
        2.0 * (crop.center[1] - h / 2.0) / bs + pred_cam[2] as f64,
        2.0 * focal / bs,
    ];
    let mirror = |pts: &[f32]| -> Vec<f32> {
        pts.chunks_exact(3)
            .flat_map(|p| [m as f32 * p[0], p[1], p[2]])
            .collect()
    };
    let vertices = mirror(&out.vertices[i * NUM_VERTS * 3..(i + 1) * NUM_VERTS * 3]);
    let keypoints_3d =
        mirror(&out.keypoints_3d[i * NUM_KEYPOINTS * 3..(i + 1) * NUM_KEYPOINTS * 3]);
    let keypoints_2d = keypoints_3d
        .chunks_exact(3)
        .flat_map(|p| {
            let z = p[2] as f64 + t[2];
            [
                (focal * (p[0] as f64 + t[0]) / z + w / 2.0) as f32,
                (focal * (p[1] as f64 + t[1]) / z + h / 2.0) as f32,
            ]
        })
        .collect();
    let aa: Vec<f32> = (0..ROT_JOINTS)
        .flat_map(|j| {
            let r = &out.rotations[(i * ROT_JOINTS + j) * 9..(i * ROT_JOINTS + j + 1) * 9];
            let a = rc::matrix_to_axis_angle(std::array::from_fn(|k| r[k] as f64));
            [a[0], m * a[1], m * a[2]].map(|x| x as f32)
        })
        .collect();
    let t32 = t.map(|x| x as f32);
    Ok(FrameHand {
        antialias_sigma: crop.antialias_sigma(config.image_size),
        side: if crop.right { Side::Right } else { Side::Left },
        pred_cam,
        cam_t_full: t32,
        focal: focal as f32,
        img_size: [w as f32, h as f32],
        vertices,
        keypoints_3d,
        keypoints_2d,
        mano: ManoParams {
            global_orient: aa[..3].to_vec(),
            hand_pose: aa[3..].to_vec(),
            betas: out.betas[i * NUM_BETAS..(i + 1) * NUM_BETAS].to_vec(),
            transl: t32.to_vec(),
            flat_hand_mean: true,
        },
    })
}

/// Random weights of `config`'s shapes (a pipeline check, not a model): ViT and heads
/// N(0, 0.02²), LayerNorms and BatchNorms the identity, `init_hand_pose` near the identity
/// rotation per joint, `init_cam` `(10, 0, 0)` (a trained WiLoR's scale is of that order).
/// The store's metadata says `random_init: true` and holds the config.
pub fn random_store(config: &WilorModelConfig, seed: u64) -> Result<WeightStore> {
    config.validate()?;
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut normal = move || {
        let mut u = || {
            state ^= state >> 12;
            state ^= state << 25;
            state ^= state >> 27;
            ((state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (a, b) = (u(), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let mut specs: Vec<(String, Vec<usize>)> = config
        .backbone
        .tensor_specs()
        .into_iter()
        .map(|(n, s)| (format!("backbone.{n}"), s))
        .collect();
    specs.extend(
        config
            .refine
            .tensor_specs(config.backbone.dim)
            .into_iter()
            .map(|(n, s)| (format!("refine_net.{n}"), s)),
    );
    let tensors = specs.into_iter().map(|(name, shape)| {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = if name.ends_with("init_hand_pose") {
            (0..n)
                .map(|i| [1.0, 0.0, 0.0, 0.0, 1.0, 0.0][i % 6] + 0.1 * normal())
                .map(|x| x as f32)
                .collect()
        } else if name.ends_with("init_cam") {
            vec![10.0, 0.0, 0.0]
        } else if name.ends_with("init_betas") || name.ends_with("running_mean") {
            vec![0.0; n]
        } else if name.ends_with("running_var")
            || name.contains("norm") && name.ends_with(".weight")
            || name.contains("deconv.deconv.") && name.ends_with(".weight") && shape.len() == 1
        {
            vec![1.0; n]
        } else if shape.len() == 1 && name.ends_with(".bias") {
            vec![0.0; n]
        } else {
            (0..n).map(|_| (0.02 * normal()) as f32).collect()
        };
        (
            name,
            HostTensor {
                shape,
                dtype: DType::F32,
                bytes: bytemuck::cast_slice(&v).to_vec(),
            },
        )
    });
    let mut meta = std::collections::HashMap::new();
    meta.insert("random_init".to_string(), "true".to_string());
    meta.insert(
        "config".to_string(),
        serde_json::to_string(config).map_err(|e| Error::Invalid(e.to_string()))?,
    );
    Ok(WeightStore::from_tensors(
        &format!("random WiLoR weights (seed {seed})"),
        tensors,
        meta,
    ))
}

/// WiLoR on hands of one frame with a [`WilorModel::plan_frame`] plan of `crops.len()`:
/// the crops (the batched `crop_boxes_antialias`: left hands mirrored, large crops blurred first as WiLoR does) and the model in one
/// submit, then the demo's conventions per hand.
pub fn estimate(
    gpu: &Gpu,
    model: &WilorModel,
    plan: &WilorPlan,
    image: &image::RgbImage,
    crops: &[HandCrop],
) -> Result<(WilorOutputs, Vec<FrameHand>)> {
    if crops.len() != plan.batch {
        return Err(Error::Invalid(format!(
            "{} hand crops for a WiLoR plan of {}",
            crops.len(),
            plan.batch
        )));
    }
    let (w, h) = (image.width() as usize, image.height() as usize);
    plan.set_frame(gpu, image, crops, model.config.image_size)?;
    // Crop and model: one submit.
    plan.run(gpu)?;
    let out = plan.outputs(gpu)?;
    let frames = crops
        .iter()
        .enumerate()
        .map(|(i, c)| to_frame(&out, i, c, w, h, &model.config))
        .collect::<Result<Vec<_>>>()?;
    Ok((out, frames))
}

impl FrameHand {
    /// The frame's camera as WiLoR's demo renders with it: focal `self.focal`, principal point
    /// at the image centre.
    pub fn camera(&self) -> crate::fit::sample::Camera {
        crate::fit::sample::Camera {
            fx: self.focal,
            fy: self.focal,
            cx: self.img_size[0] / 2.0,
            cy: self.img_size[1] / 2.0,
            width: self.img_size[0] as usize,
            height: self.img_size[1] as usize,
        }
    }

    /// The posed mesh in the frame's camera: `vertices + cam_t_full` [778 × 3], metres.
    pub fn posed_vertices(&self) -> Vec<f32> {
        self.vertices
            .chunks_exact(3)
            .flat_map(|p| [0, 1, 2].map(|k| p[k] + self.cam_t_full[k]))
            .collect()
    }

    /// What `examples/fit` reads as the hand initialisation: a posed mesh (for stages 1–2)
    /// with the MANO parameters it was made from (stage 3), in the frame's camera.
    pub fn hand_init(&self, faces: &[[u32; 3]]) -> crate::fit::sample::HandInit {
        crate::fit::sample::HandInit::Mesh(crate::fit::sample::HandMesh {
            vertices: self.posed_vertices(),
            faces: faces.to_vec(),
            mano: Some(self.mano.clone()),
        })
    }
}
