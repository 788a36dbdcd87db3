//! One training sample's labels in the loss's layout ([`LabelRow`]), and the device tensors of
//! one micro-batch ([`BatchTensors`]: cached backbone tokens, labels and masks), written from
//! the host before each submit.

use crate::data::Labels;
use crate::error::{Error, Result};
use crate::gpu::{Gpu, PlanBuilder, Tensor};
use crate::hand::model::NUM_VERTS;
use crate::hopformer::loss::{Hand, Masks, Object, Sample};
use crate::hopformer::protocol::HandBox;
use crate::kernels::rotations::cpu as rot;

/// One hand's labels: present flag, 16 joint rotations (row-major, global orientation first),
/// β, root-relative-ready keypoints (camera frame, metres), 2D keypoints / `kp2d_scale`,
/// MANO's translation.
#[derive(Clone, Debug, PartialEq)]
pub struct HandRow {
    /// 1 when the hand is labelled.
    pub present: f32,
    /// [16 · 9].
    pub pose: Vec<f32>,
    /// \[10\].
    pub betas: Vec<f32>,
    /// [21 · 3].
    pub kp3d: Vec<f32>,
    /// [21 · 2].
    pub kp2d: Vec<f32>,
    /// \[3\].
    pub cam_t: Vec<f32>,
}

/// The object's labels.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectRow {
    /// Rotation, row-major \[9\].
    pub rot: Vec<f32>,
    /// Translation \[3\], metres.
    pub cam_t: Vec<f32>,
    /// Articulation, radians.
    pub radian: f32,
    /// 1 when the template is articulated.
    pub articulated: f32,
    /// Class index.
    pub class: usize,
}

/// Every label of one sample.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelRow {
    /// Right, left.
    pub hands: [HandRow; 2],
    /// The object.
    pub object: ObjectRow,
}

fn hand_row(h: &crate::data::synthetic::HandLabel, kp2d_scale: f32) -> Result<HandRow> {
    if !h.present {
        return Ok(HandRow {
            present: 0.0,
            pose: vec![0.0; 144],
            betas: vec![0.0; 10],
            kp3d: vec![0.0; 63],
            kp2d: vec![0.0; 42],
            cam_t: vec![0.0; 3],
        });
    }
    if !h.flat_hand_mean {
        return Err(Error::Invalid(format!(
            "{} hand: training needs hand poses with flat_hand_mean = true",
            h.side
        )));
    }
    let mut pose = Vec::with_capacity(144);
    for j in 0..16 {
        let aa = if j == 0 {
            &h.global_orient[..]
        } else {
            &h.hand_pose[(j - 1) * 3..j * 3]
        };
        let m = rot::axis_angle_to_matrix([aa[0] as f64, aa[1] as f64, aa[2] as f64]);
        pose.extend(m.iter().map(|&v| v as f32));
    }
    Ok(HandRow {
        present: 1.0,
        pose,
        betas: h.betas.clone(),
        kp3d: h.keypoints_3d.iter().flatten().copied().collect(),
        kp2d: h
            .keypoints_2d
            .iter()
            .flatten()
            .map(|v| v / kp2d_scale)
            .collect(),
        cam_t: h.transl.clone(),
    })
}

impl LabelRow {
    /// From a sample's [`Labels`] (checked first); 2D keypoints are divided by `kp2d_scale`.
    pub fn from_labels(l: &Labels, kp2d_scale: f32) -> Result<LabelRow> {
        l.check("training sample")?;
        let o = &l.object;
        Ok(LabelRow {
            hands: [
                hand_row(&l.right, kp2d_scale)?,
                hand_row(&l.left, kp2d_scale)?,
            ],
            object: ObjectRow {
                rot: o.rotation.iter().flatten().copied().collect(),
                cam_t: o.translation.to_vec(),
                radian: o.articulation,
                articulated: if o.articulated { 1.0 } else { 0.0 },
                class: o.class,
            },
        })
    }
}

/// A training sample: the cached backbone tokens, the frame (when the object backbone is
/// trained end to end) and the labels.
#[derive(Clone, Debug)]
pub struct TokenSample {
    /// Object tokens [T · object_dim] (unused when the object backbone is trained).
    pub object_tokens: Vec<f32>,
    /// The frame as packed RGB8 words (`kernels::preprocess::pack_rgb8`), for training the
    /// object backbone; empty otherwise.
    pub frame: Vec<f32>,
    /// Hand tokens [S · hand_dim] (unused when the hand backbone is trained).
    pub hand_tokens: Vec<f32>,
    /// The hand boxes (right, left; pixels of `frame`) the hand views are cut from when the
    /// hand backbone is trained; `None`: the hand is not in the frame.
    pub hand_boxes: [Option<HandBox>; 2],
    /// Labels.
    pub labels: LabelRow,
}

/// The device tensors of one micro-batch of B samples.
pub struct BatchTensors {
    batch: usize,
    cached_object: bool,
    cached_hands: bool,
    /// Frames, packed RGB8 [B · W · H] words (one word when the backbone is frozen).
    pub frames: Tensor,
    /// Object tokens [B, T, object_dim].
    pub object_tokens: Tensor,
    /// Hand tokens [B, S, hand_dim].
    pub hand_tokens: Tensor,
    /// The hand views' crop table [2B, `BOX_WORDS`] (right, left per sample), written by the
    /// trainer when the hand backbone is trained.
    pub hand_boxes: Tensor,
    hands: [[Tensor; 6]; 2],
    present: [Tensor; 2],
    joints: [Tensor; 2],
    object: [Tensor; 4],
    object_kp: [Tensor; 2],
    class: Tensor,
    object_mask: Tensor,
    object_kp_mask: Tensor,
    articulated: Tensor,
    contact_dist: Tensor,
    contact_index: Tensor,
}

impl BatchTensors {
    /// Allocates the tensors for `batch` samples with cached object tokens `object` =
    /// `Some((t, object_dim))` and cached hand tokens `hands` = `Some((s, hand_dim))` (`None`:
    /// that backbone is trained from the frames, of `frame_pixels` pixels each).
    pub fn new(
        gpu: &Gpu,
        batch: usize,
        object: Option<(usize, usize)>,
        hands: Option<(usize, usize)>,
        frame_pixels: usize,
    ) -> Result<BatchTensors> {
        let (t, object_dim) = object.unwrap_or((1, 1));
        let (s, hand_dim) = hands.unwrap_or((1, 1));
        let b = batch;
        let z = |name: &str, shape: &[usize]| gpu.zeros(name, shape);
        let hand = |side: &str| -> Result<[Tensor; 6]> {
            Ok([
                z(&format!("{side} pose label"), &[b, 16, 9])?,
                z(&format!("{side} betas label"), &[b, 10])?,
                z(&format!("{side} kp3d label"), &[b, 21, 3])?,
                z(&format!("{side} kp2d label"), &[b, 21, 2])?,
                z(&format!("{side} cam_t label"), &[b, 3])?,
                z(&format!("{side} vertices label (unused)"), &[b, 1, 3])?,
            ])
        };
        Ok(BatchTensors {
            batch,
            cached_object: object.is_some(),
            cached_hands: hands.is_some(),
            frames: z("frames (packed RGB8)", &[(b * frame_pixels).max(1)])?,
            object_tokens: z("object tokens", &[b, t, object_dim])?,
            hand_tokens: z("hand tokens", &[b, s, hand_dim])?,
            hand_boxes: z(
                "hand view boxes",
                &[2 * b, crate::kernels::preprocess::BOX_WORDS],
            )?,
            hands: [hand("right")?, hand("left")?],
            present: [z("right present", &[b])?, z("left present", &[b])?],
            joints: [z("right joints", &[b, 21])?, z("left joints", &[b, 21])?],
            object: [
                z("object rotation label", &[b, 9])?,
                z("object cam_t label", &[b, 3])?,
                z("object articulation label", &[b, 1])?,
                z("object vertices label (unused)", &[b, 1, 3])?,
            ],
            object_kp: [
                z("object kp3d label (unused)", &[b, 2, 3])?,
                z("object kp2d label (unused)", &[b, 2, 2])?,
            ],
            class: z("class label", &[b])?,
            object_mask: gpu.upload("object mask", &[b], &vec![1.0; b])?,
            object_kp_mask: z("object keypoint mask", &[b])?,
            articulated: z("articulated mask", &[b])?,
            // No contact labels: every label distance is far beyond the 3 mm threshold.
            contact_dist: gpu.upload(
                "contact distance",
                &[b, NUM_VERTS],
                &vec![1.0; b * NUM_VERTS],
            )?,
            contact_index: z("contact index", &[b, NUM_VERTS])?,
        })
    }

    /// Writes `samples` (exactly B) into the tensors.
    pub fn write(&self, gpu: &Gpu, samples: &[&TokenSample]) -> Result<()> {
        if samples.len() != self.batch {
            return Err(Error::shape(
                "training micro-batch",
                format!("{} samples", self.batch),
                format!("{}", samples.len()),
            ));
        }
        let cat = |f: &dyn Fn(&TokenSample) -> Vec<f32>| -> Vec<f32> {
            samples.iter().flat_map(|s| f(s)).collect()
        };
        if self.frames.numel() > 1 {
            let frames = cat(&|s| s.frame.clone());
            if frames.len() != self.frames.numel() {
                return Err(Error::shape(
                    "training frames (packed RGB8 words)",
                    format!("{}", self.frames.numel()),
                    format!("{}", frames.len()),
                ));
            }
            gpu.write(&self.frames, &frames)?;
        }
        if self.cached_object {
            gpu.write(&self.object_tokens, &cat(&|s| s.object_tokens.clone()))?;
        }
        if self.cached_hands {
            gpu.write(&self.hand_tokens, &cat(&|s| s.hand_tokens.clone()))?;
        }
        for side in 0..2 {
            let h = &self.hands[side];
            gpu.write(&h[0], &cat(&|s| s.labels.hands[side].pose.clone()))?;
            gpu.write(&h[1], &cat(&|s| s.labels.hands[side].betas.clone()))?;
            gpu.write(&h[2], &cat(&|s| s.labels.hands[side].kp3d.clone()))?;
            gpu.write(&h[3], &cat(&|s| s.labels.hands[side].kp2d.clone()))?;
            gpu.write(&h[4], &cat(&|s| s.labels.hands[side].cam_t.clone()))?;
            gpu.write(
                &self.present[side],
                &cat(&|s| vec![s.labels.hands[side].present]),
            )?;
            gpu.write(
                &self.joints[side],
                &cat(&|s| vec![s.labels.hands[side].present; 21]),
            )?;
        }
        gpu.write(&self.object[0], &cat(&|s| s.labels.object.rot.clone()))?;
        gpu.write(&self.object[1], &cat(&|s| s.labels.object.cam_t.clone()))?;
        gpu.write(&self.object[2], &cat(&|s| vec![s.labels.object.radian]))?;
        gpu.write(
            &self.articulated,
            &cat(&|s| vec![s.labels.object.articulated]),
        )?;
        gpu.write(&self.class, &cat(&|s| vec![s.labels.object.class as f32]))?;
        Ok(())
    }

    /// The labels and masks as plan values, in the loss's layout.
    pub fn values(&self, plan: &mut PlanBuilder) -> (Sample, Masks) {
        let mut e = |t: &Tensor| plan.external(t);
        let hand = |e: &mut dyn FnMut(&Tensor) -> crate::gpu::Value, h: &[Tensor; 6]| Hand {
            pose: e(&h[0]),
            betas: e(&h[1]),
            kp3d: e(&h[2]),
            kp2d: e(&h[3]),
            cam_t: e(&h[4]),
            verts: e(&h[5]),
        };
        let right = hand(&mut e, &self.hands[0]);
        let left = hand(&mut e, &self.hands[1]);
        let object = Object {
            rot: e(&self.object[0]),
            cam_t: e(&self.object[1]),
            radian: e(&self.object[2]),
            kp3d: e(&self.object_kp[0]),
            kp2d: e(&self.object_kp[1]),
            class: e(&self.class),
            verts: e(&self.object[3]),
        };
        let (cd, ci) = (e(&self.contact_dist), e(&self.contact_index));
        let masks = Masks {
            right: e(&self.present[0]),
            left: e(&self.present[1]),
            right_joints: e(&self.joints[0]),
            left_joints: e(&self.joints[1]),
            object: e(&self.object_mask),
            object_keypoints: e(&self.object_kp_mask),
            articulated: e(&self.articulated),
            contact_right: (cd, ci),
            contact_left: (cd, ci),
        };
        (
            Sample {
                right,
                left,
                object,
            },
            masks,
        )
    }
}
