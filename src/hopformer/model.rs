//! The whole HOPformer: an RGB image and a hand–object crop → both hands' MANO meshes and
//! keypoints, the object's class probabilities, rotation, translation and articulation, and the
//! posed template of every class — one plan, one submit.
//!
//! Pipeline: packed RGB8 image → (GPU) crop, resize, ImageNet-normalise twice: the object view
//! (`object_input`², DINOv2) and the hand view (`hand.img_h × hand.img_h` square, its central
//! `img_w` columns, WiLoR) → backbones → head → 6D → rotations, weak-perspective cameras →
//! translations (focal `focal_length`, crop size `object_input`) → MANO (right, left) → every
//! template posed → 2D projections into the image.

use serde::{Deserialize, Serialize};

use super::bounds::{MAX_CLASSES, MAX_IMAGE_SIDE, MAX_PARAMETERS};
use super::dinov2::{Dinov2, Dinov2Config};
use super::head::{HeadConfig, HeadOutputs, HopformerHead, TOKEN_HEADS};
use super::protocol::{hand_view_crops, hand_view_rect, Frame, Intrinsics, PlanSpec, Protocol};
use super::wilor::{WilorVit, WilorVitConfig};
use crate::error::{Error, FieldCheck, Result};
use crate::gpu::{Gpu, Plan, PlanBuilder, Tensor, Value};
use crate::hand::{HandPose, ManoInputs, ManoLayer, ManoModel};
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::preprocess::{self, BoxCrop, BoxCropDesc, BOX_WORDS};
use crate::kernels::{camera, rotations, softmax};
use crate::nn::{Loader, WeightStore};
use crate::object::pose::{ObjectPoseInputs, ObjectPoser, ObjectRotation};
use crate::object::TemplatePool;

/// A HOPformer configuration (stored as JSON in the checkpoint's `config` metadata).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct HopformerConfig {
    /// `tiny`, `full`, or a user name.
    pub name: String,
    /// Configuration of the object backbone (DINOv2).
    pub object_backbone: Dinov2Config,
    /// Configuration of the hand backbone (WiLoR's ViT).
    pub hand_backbone: WilorVitConfig,
    /// Configuration of the HOPformer head.
    pub head: HeadConfig,
    /// Object view size in pixels (224 → 16 × 16 patch tokens for DINOv2/14).
    pub object_input: usize,
    /// Focal length of the weak-perspective cameras (5000 EPIC-Contact, 1000 ARCTIC).
    pub focal_length: f32,
    /// Class index → template category name.
    pub classes: Vec<String>,
}

impl HopformerConfig {
    /// The config in a checkpoint's `config` metadata, parsed and validated (nothing else of
    /// the file is touched), so that a bad checkpoint is refused before any GPU work.
    pub fn from_store(store: &WeightStore) -> Result<HopformerConfig> {
        let text = store.metadata("config").ok_or_else(|| {
            Error::format(
                store.source(),
                "no `config` metadata: pass the config explicitly",
            )
        })?;
        let c: HopformerConfig = serde_json::from_str(text)
            .map_err(|e| Error::format(store.source(), format!("config metadata: {e}")))?;
        c.validate()
            .map_err(|e| Error::format(store.source(), e.to_string()))?;
        Ok(c)
    }

    /// Checks every number of every part, then that the parts fit together, before anything
    /// is allocated; names every bad field (`object_backbone.patch_size = 0 is outside …`).
    pub fn validate(&self) -> Result<()> {
        let mut c = FieldCheck::new(format!("HOPformer config `{}`", self.name));
        c.absorb("object_backbone.", self.object_backbone.check())
            .absorb("hand_backbone.", self.hand_backbone.check())
            .absorb("head.", self.head.check())
            .count("object_input", self.object_input, 1, MAX_IMAGE_SIDE)
            .real("focal_length", self.focal_length as f64, 1e-3, 1e7)
            .count("classes", self.classes.len(), 1, MAX_CLASSES);
        if !c.ok() {
            return c.finish();
        }
        let o = &self.object_backbone;
        let grid = self.object_input / o.patch_size;
        c.require(self.head.object_dim == o.hidden_size, || {
            format!(
                "head.object_dim {} ≠ object_backbone.hidden_size {}",
                self.head.object_dim, o.hidden_size
            )
        })
        .require(self.head.object_tokens == grid * grid, || {
            format!(
                "head.object_tokens {} ≠ ({} / {})² = {}",
                self.head.object_tokens,
                self.object_input,
                o.patch_size,
                grid * grid
            )
        })
        .require(self.head.hand_dim == self.hand_backbone.dim, || {
            format!(
                "head.hand_dim {} ≠ hand_backbone.dim {}",
                self.head.hand_dim, self.hand_backbone.dim
            )
        })
        .require(self.head.num_classes == self.classes.len(), || {
            format!(
                "head.num_classes {} ≠ {} class names",
                self.head.num_classes,
                self.classes.len()
            )
        })
        .require(self.hand_backbone.img_w <= self.hand_backbone.img_h, || {
            "hand_backbone.img_w must not exceed img_h (the view is the central columns of a \
             square crop)"
                .into()
        });
        if c.ok() {
            // Every field is bounded now, so the sum cannot overflow a u64.
            let params: u64 = super::weights::tensor_specs(self)
                .iter()
                .map(|(_, s)| s.iter().map(|&d| d as u64).product::<u64>())
                .sum();
            c.require(params <= MAX_PARAMETERS as u64, || {
                format!("{params} parameters exceed the limit of {MAX_PARAMETERS}")
            });
        }
        c.finish()
    }
}

/// The model on the device, with the hand models and the template pool it poses.
pub struct Hopformer {
    /// The configuration the model was loaded with.
    pub config: HopformerConfig,
    object: Dinov2,
    hand: WilorVit,
    head: HopformerHead,
    mano: [ManoLayer; 2],
    templates: Vec<ObjectPoser>,
    /// Vertex count of each class's template, in `config.classes` order.
    pub template_vertices: Vec<usize>,
}

/// Values of a compiled inference plan.
#[derive(Clone, Debug)]
pub struct InferenceValues {
    /// The object backbone's patch tokens, the head's input [B, object_tokens, object_dim]
    /// (what training caches with the backbones frozen).
    pub object_tokens: Value,
    /// The hand backbone's tokens, the head's other input [B, crops · S, hand_dim] (right
    /// crop's, then left's, under HOPformer's protocol).
    pub hand_tokens: Value,
    /// The raw head outputs.
    pub head: HeadOutputs,
    /// Class probabilities [B, num_classes] (softmax of the class logits).
    pub class_probs: Value,
    /// Right, left: MANO vertices [B, 778, 3] (camera frame, metres).
    pub hand_vertices: [Value; 2],
    /// Right, left: 21 keypoints [B, 21, 3] (camera frame, metres, OpenPose order).
    pub hand_keypoints: [Value; 2],
    /// Right, left: translation [B, 3] (HOPformer's `cam_t`) from the weak-perspective camera (camera frame, metres).
    pub hand_translation: [Value; 2],
    /// Object translation [B, 3] (`cam_t`) from its weak-perspective camera (camera frame, metres).
    pub object_translation: Value,
    /// Per class: posed template vertices [B, V, 3].
    pub object_vertices: Vec<Value>,
    /// Right, left: the pose as 16 rotation matrices [B, 16, 3, 3] (global orientation first,
    /// row-major; the head's 6D through PyTorch3D's `rotation_6d_to_matrix`).
    pub hand_rotations: [Value; 2],
    /// Object rotation [B, 3, 3] (row-major, object → camera).
    pub object_rotation: Value,
    /// Image-pixel projections (the frame's intrinsics) of the right/left hand keypoints
    /// [B, 21, 2].
    pub hand_keypoints_2d: [Value; 2],
}

/// A compiled forward for one frame size, batch and protocol; write frames with
/// [`InferencePlan::set_frames`] (or [`InferencePlan::set_image`]) and run again.
pub struct InferencePlan {
    /// The compiled plan.
    pub plan: Plan,
    /// The values it keeps, to [`InferencePlan::read`] after a run.
    pub values: InferenceValues,
    images: Tensor,
    object_boxes: Tensor,
    hand_boxes: Tensor,
    hand_crop: BoxCropDesc,
    hand_view: (usize, usize),
    /// What the plan was compiled for.
    pub spec: PlanSpec,
    /// The frame's camera used for the 2D projections (given, or implied by the config's
    /// focal length at the object square).
    pub frame_intrinsics: Intrinsics,
    /// That camera rescaled to the object view (`object_input`² pixels): HOPformer's K.
    pub view_intrinsics: Intrinsics,
    /// Image width in pixels the plan was compiled for.
    pub width: usize,
    /// Image height in pixels the plan was compiled for.
    pub height: usize,
    /// The object view's square in image pixels: (x0, y0, side).
    pub crop: (f32, f32, f32),
}

impl Hopformer {
    /// Loads a checkpoint (`object_backbone.`, `hand_backbone.`, `head.` prefixes; config in
    /// the `config` metadata unless given) with the hand models and the template pool; every
    /// weight problem is reported at once.
    pub fn load(
        gpu: &Gpu,
        store: &WeightStore,
        config: Option<&HopformerConfig>,
        mano: [&ManoModel; 2],
        pool: &TemplatePool,
    ) -> Result<Hopformer> {
        let config = match config {
            Some(c) => {
                c.validate()?;
                c.clone()
            }
            None => HopformerConfig::from_store(store)?,
        };
        let mut l = Loader::new(gpu, store, "");
        let object = Dinov2::load(&mut l, "object_backbone.", &config.object_backbone)?;
        let hand = WilorVit::load(&mut l, "hand_backbone.", &config.hand_backbone)?;
        let head = HopformerHead::load(&mut l, "head.", &config.head)?;
        l.finish("")?;
        let mut templates = Vec::new();
        let mut template_vertices = Vec::new();
        for name in &config.classes {
            let cat = crate::object::Category::from_name(name);
            let t = pool.by_category(&cat).ok_or_else(|| {
                Error::Invalid(format!("class `{name}` has no template in the pool"))
            })?;
            template_vertices.push(t.mesh.vertices.len());
            templates.push(ObjectPoser::new(gpu, t)?);
        }
        Ok(Hopformer {
            config,
            object,
            hand,
            head,
            mano: [ManoLayer::new(gpu, mano[0])?, ManoLayer::new(gpu, mano[1])?],
            templates,
            template_vertices,
        })
    }

    /// The right and left hand models the outputs are posed with (training reuses them).
    pub fn mano_layers(&self) -> &[ManoLayer; 2] {
        &self.mano
    }

    /// The loaded hand backbone (training reads its load-time MANO query tokens).
    pub fn hand_backbone(&self) -> &WilorVit {
        &self.hand
    }

    /// Compiles the forward for a `width × height` image and a square crop `(x0, y0, side)`
    /// shared by both views, batch 1 ([`Protocol::SharedCrop`]).
    pub fn plan(
        &self,
        gpu: &Gpu,
        width: usize,
        height: usize,
        crop: (f32, f32, f32),
    ) -> Result<InferencePlan> {
        self.plan_with(
            gpu,
            &PlanSpec {
                width,
                height,
                batch: 1,
                protocol: Protocol::SharedCrop { crop },
            },
        )
    }

    /// Compiles the forward for `spec.batch` frames of `spec.width × spec.height` under
    /// `spec.protocol`: one plan, one submit per batch; frames go in with
    /// [`InferencePlan::set_frames`] (hand boxes are runtime inputs, so one plan serves every
    /// frame of a video).
    pub fn plan_with(&self, gpu: &Gpu, spec: &PlanSpec) -> Result<InferencePlan> {
        spec.check()?;
        let c = &self.config;
        let (width, height, b) = (spec.width, spec.height, spec.batch);
        let pixels = width.checked_mul(height).and_then(|n| n.checked_mul(b));
        let pixels = pixels.ok_or_else(|| Error::Invalid("frame batch overflows".into()))?;
        let images = gpu.zeros("frames (packed RGB8)", &[pixels])?;
        let s = c.object_input;
        let square = spec.object_square();
        let (hh, hw) = (c.hand_backbone.img_h, c.hand_backbone.img_w);
        let crops = spec.hand_crops();
        let object_crop = BoxCropDesc::imagenet(width, height, b, b, s, s);
        let hand_crop = BoxCropDesc::imagenet(width, height, b, b * crops, hh, hw);
        object_crop.validate()?;
        hand_crop.validate()?;
        let object_boxes = gpu.zeros("object view boxes", &[b, BOX_WORDS])?;
        let hand_boxes = gpu.zeros("hand view boxes", &[b * crops, BOX_WORDS])?;
        let mut p = PlanBuilder::new(gpu);
        let img = p.external(&images);
        let obj_px = p.temp("object_pixels", &[b, 3, s, s])?;
        let ob = p.external(&object_boxes);
        preprocess::crop_boxes_normalize(&mut p, &object_crop, img, ob, obj_px)?;
        let hand_px = p.temp("hand_pixels", &[b * crops, 3, hh, hw])?;
        let hb = p.external(&hand_boxes);
        preprocess::crop_boxes_normalize(&mut p, &hand_crop, img, hb, hand_px)?;
        // Backbones: DINOv2's patch tokens (after its final norm) and WiLoR's hand tokens.
        let hidden = self.object.forward(&mut p, obj_px)?;
        let o = &c.object_backbone;
        let n = c.head.object_tokens;
        let t_all = 1 + o.num_register_tokens + n;
        let obj_tokens = p.temp("object_tokens", &[b, n, o.hidden_size])?;
        let d = o.hidden_size;
        layout::copy2d(
            &mut p,
            &CopyDesc {
                batch: b,
                rows: n,
                cols: d,
                from: Block {
                    off: (1 + o.num_register_tokens) * d,
                    batch_stride: t_all * d,
                    row_stride: d,
                },
                to: Block {
                    off: 0,
                    batch_stride: n * d,
                    row_stride: d,
                },
            },
            hidden,
            obj_tokens,
        )?;
        let per_crop = self.hand.forward(&mut p, hand_px)?;
        // [B · crops, S, D] in (frame, side) order is [B, crops · S, D]: each frame's right
        // tokens, then its left tokens.
        let hand_tokens = if crops == 1 {
            per_crop
        } else {
            let sh = p.shape(per_crop).to_vec();
            let joined = p.temp("hand_tokens (right | left)", &[b, crops * sh[1], sh[2]])?;
            layout::copy2d(
                &mut p,
                &CopyDesc::flat(sh.iter().product()),
                per_crop,
                joined,
            )?;
            joined
        };
        let head = self.head.forward(&mut p, obj_tokens, hand_tokens)?;
        let class_probs = p.temp("class_probs", &[b, c.head.num_classes])?;
        softmax::softmax(&mut p, head.class_logits, 1.0, class_probs)?;
        let idx = |name: &str| {
            TOKEN_HEADS
                .iter()
                .position(|h| h.0 == name)
                .expect("head name")
        };
        let res = s as f32;
        let frame_k = spec.frame_intrinsics(c.focal_length, s);
        let view_k = frame_k.rescaled(square, s);
        // ARCTIC's weak-perspective → translation uses the mean focal of the view's K.
        let focal = (view_k.fx + view_k.fy) / 2.0;
        let mut hand_vertices = Vec::new();
        let mut hand_keypoints = Vec::new();
        let mut hand_translation = Vec::new();
        let mut hand_keypoints_2d = Vec::new();
        let mut hand_rotations = Vec::new();
        for (side_i, prefix) in ["right", "left"].iter().enumerate() {
            let pose = head.tokens[idx(&format!("{prefix}_pose"))];
            let go = p.temp(&format!("{prefix}.global_orient"), &[b, 6])?;
            let hp = p.temp(&format!("{prefix}.hand_pose"), &[b, 90])?;
            let part = |off: usize, cols: usize| CopyDesc {
                batch: b,
                rows: 1,
                cols,
                from: Block {
                    off,
                    batch_stride: 96,
                    row_stride: 96,
                },
                to: Block {
                    off: 0,
                    batch_stride: cols,
                    row_stride: cols,
                },
            };
            layout::copy2d(&mut p, &part(0, 6), pose, go)?;
            layout::copy2d(&mut p, &part(6, 90), pose, hp)?;
            let transl = p.temp(&format!("{prefix}.translation"), &[b, 3])?;
            camera::cam_to_translation(
                &mut p,
                head.tokens[idx(&format!("{prefix}_cam"))],
                focal,
                res,
                transl,
            )?;
            let inputs = ManoInputs {
                betas: head.tokens[idx(&format!("{prefix}_betas"))],
                global_orient: go,
                hand_pose: hp,
                transl,
            };
            let out = self.mano[side_i].forward(&mut p, HandPose::Rot6d, true, b, &inputs)?;
            let rot = p.temp(&format!("{prefix}.rotations"), &[b, 16, 3, 3])?;
            rotations::rot6d_to_matrix(&mut p, pose, rot)?;
            hand_rotations.push(rot);
            let kp2d = p.temp(&format!("{prefix}.keypoints_2d"), &[b, 21, 2])?;
            camera::project(&mut p, out.keypoints, frame_k.array(), kp2d)?;
            hand_vertices.push(out.vertices);
            hand_keypoints.push(out.keypoints);
            hand_translation.push(transl);
            hand_keypoints_2d.push(kp2d);
        }
        let object_rotation = p.temp("object.rotation", &[b, 3, 3])?;
        rotations::rot6d_to_matrix(&mut p, head.tokens[idx("object_rot")], object_rotation)?;
        let object_translation = p.temp("object.translation", &[b, 3])?;
        camera::cam_to_translation(
            &mut p,
            head.tokens[idx("object_cam")],
            focal,
            res,
            object_translation,
        )?;
        let mut object_vertices = Vec::new();
        for poser in &self.templates {
            let x = ObjectPoseInputs {
                rotation: head.tokens[idx("object_rot")],
                translation: object_translation,
                articulation: head.tokens[idx("object_articulation")],
            };
            object_vertices.push(
                poser
                    .forward(&mut p, ObjectRotation::Rot6d, b, &x)?
                    .vertices,
            );
        }
        let arr2 = |v: Vec<Value>| -> [Value; 2] { [v[0], v[1]] };
        let values = InferenceValues {
            object_tokens: obj_tokens,
            hand_tokens,
            head,
            class_probs,
            hand_vertices: arr2(hand_vertices),
            hand_keypoints: arr2(hand_keypoints),
            hand_translation: arr2(hand_translation),
            object_translation,
            object_vertices,
            hand_keypoints_2d: arr2(hand_keypoints_2d),
            hand_rotations: arr2(hand_rotations),
            object_rotation,
        };
        for v in values.all() {
            p.keep(v);
        }
        let plan = InferencePlan {
            plan: p.build()?,
            values,
            images,
            object_boxes,
            hand_boxes,
            hand_crop,
            spec: *spec,
            hand_view: (hh, hw),
            frame_intrinsics: frame_k,
            view_intrinsics: view_k,
            width,
            height,
            crop: square,
        };
        // The object view's box is the same for every frame: written once.
        let object: Vec<BoxCrop> = (0..b)
            .map(|i| BoxCrop {
                image: i,
                rect: Some([square.0, square.1, square.2, square.2]),
                mirror: false,
                blur_sigma: 0.0,
            })
            .collect();
        gpu.write(
            &plan.object_boxes,
            &preprocess::pack_boxes(&object_crop, &object)?,
        )?;
        if let Protocol::SharedCrop { crop } = spec.protocol {
            let rect = hand_view_rect(crop, hh, hw);
            let hands: Vec<BoxCrop> = (0..b)
                .map(|i| BoxCrop {
                    image: i,
                    rect: Some(rect),
                    mirror: false,
                    blur_sigma: 0.0,
                })
                .collect();
            gpu.write(
                &plan.hand_boxes,
                &preprocess::pack_boxes(&hand_crop, &hands)?,
            )?;
        }
        Ok(plan)
    }
}

impl InferenceValues {
    fn all(&self) -> Vec<Value> {
        self.by_stage().into_iter().map(|(_, v)| v).collect()
    }

    /// Every kept value with the stage that produced it, in pipeline order (head before the
    /// hands and objects built from it), so the first non-finite one names where it started.
    fn by_stage(&self) -> Vec<(String, Value)> {
        let mut v: Vec<(String, Value)> = vec![
            ("object backbone tokens".into(), self.object_tokens),
            ("hand backbone tokens".into(), self.hand_tokens),
        ];
        v.extend(
            TOKEN_HEADS
                .iter()
                .zip(self.head.tokens)
                .map(|(t, x)| (format!("head `{}`", t.0), x)),
        );
        v.push(("head class logits".into(), self.head.class_logits));
        v.push(("class softmax".into(), self.class_probs));
        for (i, side) in ["right", "left"].iter().enumerate() {
            v.push((
                format!("{side} hand translation (camera)"),
                self.hand_translation[i],
            ));
            v.push((format!("{side} hand MANO vertices"), self.hand_vertices[i]));
            v.push((
                format!("{side} hand MANO keypoints"),
                self.hand_keypoints[i],
            ));
        }
        v.push((
            "object translation (camera)".into(),
            self.object_translation,
        ));
        for (i, x) in self.object_vertices.iter().enumerate() {
            v.push((format!("posed template of class {i}"), *x));
        }
        for (i, side) in ["right", "left"].iter().enumerate() {
            v.push((
                format!("{side} hand 2D keypoints"),
                self.hand_keypoints_2d[i],
            ));
            v.push((format!("{side} hand rotations"), self.hand_rotations[i]));
        }
        v.push(("object rotation".into(), self.object_rotation));
        v
    }
}

impl InferencePlan {
    /// Uploads one RGB8 image of the plan's size (a batch-1 plan without hand boxes: the
    /// shared crop, or HOPformer's protocol with both hands missing).
    pub fn set_image(&self, gpu: &Gpu, rgb: &image::RgbImage) -> Result<()> {
        self.set_frames(
            gpu,
            &[Frame {
                image: rgb,
                hands: [None, None],
            }],
        )
    }

    /// Uploads a batch of frames (exactly the plan's batch) and, under HOPformer's protocol,
    /// their hand crops: the square of each box (× the plan's hand scale), the left one
    /// mirrored, a missing hand all zeros. Under the shared crop the boxes are ignored.
    pub fn set_frames(&self, gpu: &Gpu, frames: &[Frame]) -> Result<()> {
        if frames.len() != self.spec.batch {
            return Err(Error::shape(
                "frames",
                format!("{} (the plan's batch)", self.spec.batch),
                format!("{}", frames.len()),
            ));
        }
        let mut packed = Vec::with_capacity(self.width * self.height * frames.len());
        for (t, f) in frames.iter().enumerate() {
            let (w, h) = f.image.dimensions();
            if (w as usize, h as usize) != (self.width, self.height) {
                return Err(Error::shape(
                    format!("frame {t}"),
                    format!("{}×{} pixels (the plan's size)", self.width, self.height),
                    format!("{w}×{h}"),
                ));
            }
            packed.extend(preprocess::pack_rgb8(f.image.as_raw()));
        }
        if let Protocol::Hopformer { hand_box_scale, .. } = self.spec.protocol {
            let (hh, hw) = self.hand_view;
            let hands: Vec<_> = frames.iter().map(|f| f.hands).collect();
            let crops = hand_view_crops(&hands, hand_box_scale, hh, hw)?;
            let table = preprocess::pack_boxes(&self.hand_crop, &crops)?;
            gpu.write(&self.hand_boxes, &table)?;
        }
        gpu.write(&self.images, &packed)
    }

    /// After a run: an error naming the first stage (in pipeline order) whose output holds a
    /// NaN or an infinity, e.g. from weights that overflow f32, so that nothing non-finite is
    /// written as a prediction. Downloads every kept value.
    pub fn check_finite(&self, gpu: &Gpu) -> Result<()> {
        for (stage, v) in self.values.by_stage() {
            let x = self.read(gpu, v)?;
            let bad = x.iter().filter(|a| !a.is_finite()).count();
            if bad > 0 {
                return Err(Error::Invalid(format!(
                    "the forward produced {bad} NaN or infinite value(s) of {}, first in the \
                     {stage} (check the weights: e.g. values too large for f32 arithmetic)",
                    x.len()
                )));
            }
        }
        Ok(())
    }

    /// Downloads a kept value.
    pub fn read(&self, gpu: &Gpu, v: Value) -> Result<Vec<f32>> {
        let t = self
            .plan
            .output(v)
            .ok_or_else(|| Error::Invalid("value not kept by the inference plan".into()))?;
        gpu.download(t)
    }
}

/// Host results of the CPU twin (the same quantities the GPU plan keeps).
#[derive(Clone, Debug)]
pub struct HostOutputs {
    /// Raw head outputs in [`TOKEN_HEADS`] order.
    pub head: Vec<Vec<f32>>,
    /// Class probabilities \[num_classes\].
    pub class_probs: Vec<f32>,
    /// Right, left: MANO vertices [778 × 3] (camera frame, metres).
    pub hand_vertices: [Vec<f32>; 2],
    /// Right, left: keypoints [21 × 3] (camera frame, metres, OpenPose order).
    pub hand_keypoints: [Vec<f32>; 2],
    /// Per class: [V × 3].
    pub object_vertices: Vec<Vec<f32>>,
}

/// The CPU twin of the whole forward ([`Hopformer::plan`] then a run), composed of every
/// kernel's twin: `rgb` is the packed RGB8 image of `width × height`.
#[allow(clippy::too_many_arguments)]
pub fn cpu_forward(
    store: &WeightStore,
    c: &HopformerConfig,
    mano: [&ManoModel; 2],
    pool: &TemplatePool,
    rgb: &[u8],
    width: usize,
    height: usize,
    crop: (f32, f32, f32),
) -> Result<HostOutputs> {
    let spec = PlanSpec {
        width,
        height,
        batch: 1,
        protocol: Protocol::SharedCrop { crop },
    };
    cpu_forward_frame(store, c, mano, pool, &spec, rgb, [None, None])
}

/// The CPU twin of one frame of [`Hopformer::plan_with`]: `rgb` the frame's interleaved RGB8
/// bytes, `hands` its hand boxes (read under HOPformer's protocol only).
pub fn cpu_forward_frame(
    store: &WeightStore,
    c: &HopformerConfig,
    mano: [&ManoModel; 2],
    pool: &TemplatePool,
    spec: &PlanSpec,
    rgb: &[u8],
    hands: [Option<super::protocol::HandBox>; 2],
) -> Result<HostOutputs> {
    use crate::kernels::{
        camera::cpu as cam, object_pose::cpu as op, object_pose::Hinge, preprocess::cpu as pre,
        softmax::cpu as sm,
    };
    spec.check()?;
    let (width, height) = (spec.width, spec.height);
    let s = c.object_input;
    let square = spec.object_square();
    let crop_of = |rect| BoxCropDesc::imagenet(width, height, 1, 1, s, s).single(rect);
    let obj_px =
        pre::crop_resize_normalize(&crop_of([square.0, square.1, square.2, square.2]), rgb);
    let (hh, hw) = (c.hand_backbone.img_h, c.hand_backbone.img_w);
    let hand_desc = BoxCropDesc::imagenet(width, height, 1, spec.hand_crops(), hh, hw);
    let crops: Vec<BoxCrop> = match spec.protocol {
        Protocol::SharedCrop { crop } => vec![BoxCrop {
            image: 0,
            rect: Some(hand_view_rect(crop, hh, hw)),
            mirror: false,
            blur_sigma: 0.0,
        }],
        Protocol::Hopformer { hand_box_scale, .. } => {
            hand_view_crops(&[hands], hand_box_scale, hh, hw)?
        }
    };
    let hand_px = pre::crop_boxes_normalize(&hand_desc, rgb, &crops);
    let o = &c.object_backbone;
    let hidden = super::dinov2::cpu_forward(store, "object_backbone.", o, &obj_px, 1, s, s)?;
    let n = c.head.object_tokens;
    let first = (1 + o.num_register_tokens) * o.hidden_size;
    let obj_tokens = hidden[first..first + n * o.hidden_size].to_vec();
    let hand_tokens = super::wilor::cpu_forward(
        store,
        "hand_backbone.",
        &c.hand_backbone,
        &hand_px,
        crops.len(),
    )?;
    let s_hand = hand_tokens.len() / c.hand_backbone.dim;
    let (head, logits) = super::head::cpu::forward(
        store,
        "head.",
        &c.head,
        &obj_tokens,
        &hand_tokens,
        1,
        s_hand,
    )?;
    let class_probs = sm::softmax(&logits, c.head.num_classes, 1.0);
    let idx = |name: &str| {
        TOKEN_HEADS
            .iter()
            .position(|h| h.0 == name)
            .expect("head name")
    };
    let view_k = spec.frame_intrinsics(c.focal_length, s).rescaled(square, s);
    let focal = (view_k.fx + view_k.fy) / 2.0;
    let mut hand_vertices = Vec::new();
    let mut hand_keypoints = Vec::new();
    for (i, prefix) in ["right", "left"].iter().enumerate() {
        let pose = &head[idx(&format!("{prefix}_pose"))];
        let camv = &head[idx(&format!("{prefix}_cam"))];
        let t = cam::cam_to_translation([camv[0], camv[1], camv[2]], focal, s as f32);
        let h = crate::hand::forward_cpu(
            mano[i],
            HandPose::Rot6d,
            true,
            &head[idx(&format!("{prefix}_betas"))],
            &pose[..6],
            &pose[6..96],
            t,
        );
        hand_vertices.push(h.vertices.iter().map(|&x| x as f32).collect());
        hand_keypoints.push(h.keypoints.iter().map(|&x| x as f32).collect());
    }
    let ocam = &head[idx("object_cam")];
    let ot = cam::cam_to_translation([ocam[0], ocam[1], ocam[2]], focal, s as f32);
    let d6 = &head[idx("object_rot")];
    let rot =
        crate::kernels::rotations::cpu::rot6d_to_matrix(std::array::from_fn(|i| d6[i] as f64))
            .map(|x| x as f32);
    let angle = head[idx("object_articulation")][0];
    let mut object_vertices = Vec::new();
    for name in &c.classes {
        let t = pool
            .by_category(&crate::object::Category::from_name(name))
            .ok_or_else(|| Error::Invalid(format!("class `{name}` has no template")))?;
        let hinge = t.articulation.map_or(
            Hinge {
                pivot: [0.0; 3],
                axis: [0.0, 0.0, -1.0],
            },
            |a| Hinge {
                pivot: a.pivot,
                axis: a.axis,
            },
        );
        let flat: Vec<f32> = t.mesh.vertices.iter().flatten().copied().collect();
        let top: Vec<f32> = t
            .mesh
            .parts
            .iter()
            .map(|&p| (p == crate::object::template::PART_TOP) as u8 as f32)
            .collect();
        object_vertices.push(op::pose(&hinge, &flat, &top, &rot, ot, angle));
    }
    let arr2 = |mut v: Vec<Vec<f32>>| -> [Vec<f32>; 2] {
        let l = v.pop().unwrap_or_default();
        let r = v.pop().unwrap_or_default();
        [r, l]
    };
    Ok(HostOutputs {
        head,
        class_probs,
        hand_vertices: arr2(hand_vertices),
        hand_keypoints: arr2(hand_keypoints),
        object_vertices,
    })
}
