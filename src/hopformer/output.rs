//! One frame's predictions on the host, read from a run of an [`InferencePlan`], in hopgpu's
//! terms and in HOPformer's (`examples/infer/OUTPUT.md` documents both).

use super::head::TOKEN_HEADS;
use super::model::{InferencePlan, InferenceValues};
use crate::error::{Error, Result};
use crate::gpu::{Gpu, Value};

/// One hand of one frame (camera frame, metres).
#[derive(Clone, Debug, PartialEq)]
pub struct HandPrediction {
    /// MANO vertices [778 × 3].
    pub vertices: Vec<f32>,
    /// 21 keypoints [21 × 3], OpenPose order.
    pub keypoints: Vec<f32>,
    /// The keypoints in frame pixels [21 × 2].
    pub keypoints_2d: Vec<f32>,
    /// The head's pose, 16 joints × 6D [96] (global orientation first).
    pub pose_6d: Vec<f32>,
    /// The pose as 16 rotation matrices [16 × 9], row-major.
    pub rotations: Vec<f32>,
    /// MANO shape [10].
    pub betas: Vec<f32>,
    /// Weak-perspective camera (s, tx, ty).
    pub weak_camera: [f32; 3],
    /// Translation (`cam_t`), metres.
    pub translation: [f32; 3],
}

/// Everything a plan keeps for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FramePrediction {
    /// Class logits [num_classes].
    pub class_logits: Vec<f32>,
    /// Class probabilities [num_classes].
    pub class_probs: Vec<f32>,
    /// Right, left.
    pub hands: [HandPrediction; 2],
    /// The head's object rotation, 6D.
    pub object_rotation_6d: [f32; 6],
    /// The object rotation, row-major 3 × 3 (object → camera).
    pub object_rotation: [f32; 9],
    /// Weak-perspective camera (s, tx, ty).
    pub object_weak_camera: [f32; 3],
    /// Translation (`cam_t`), metres.
    pub object_translation: [f32; 3],
    /// Articulation, radians.
    pub articulation: f32,
    /// Per class: the posed template's vertices [V × 3], camera frame, metres.
    pub object_vertices: Vec<Vec<f32>>,
}

impl FramePrediction {
    /// The most probable class.
    pub fn class(&self) -> usize {
        self.class_probs
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i)
    }
}

fn head(v: &InferenceValues, name: &str) -> Value {
    let i = TOKEN_HEADS
        .iter()
        .position(|h| h.0 == name)
        .expect("a TOKEN_HEADS name");
    v.head.tokens[i]
}

fn arr<const N: usize>(x: &[f32], what: &str) -> Result<[f32; N]> {
    x.try_into()
        .map_err(|_| Error::shape(what, format!("{N} values"), format!("{}", x.len())))
}

impl InferencePlan {
    /// After a run: every frame's predictions (downloads each kept value once), in batch
    /// order; the first `frames` only (a padded last batch keeps its real frames).
    pub fn read_frames(&self, gpu: &Gpu, frames: usize) -> Result<Vec<FramePrediction>> {
        let b = self.spec.batch;
        if frames > b {
            return Err(Error::Invalid(format!(
                "{frames} frames asked of a batch of {b}"
            )));
        }
        let v = &self.values;
        let split = |x: Value| -> Result<Vec<Vec<f32>>> {
            let all = self.read(gpu, x)?;
            let n = all.len() / b;
            Ok(all
                .chunks_exact(n)
                .take(frames)
                .map(<[f32]>::to_vec)
                .collect())
        };
        let logits = split(v.head.class_logits)?;
        let probs = split(v.class_probs)?;
        let mut hands: Vec<Vec<HandPrediction>> = Vec::new();
        for (i, side) in ["right", "left"].iter().enumerate() {
            let verts = split(v.hand_vertices[i])?;
            let kp = split(v.hand_keypoints[i])?;
            let kp2 = split(v.hand_keypoints_2d[i])?;
            let pose = split(head(v, &format!("{side}_pose")))?;
            let rot = split(v.hand_rotations[i])?;
            let betas = split(head(v, &format!("{side}_betas")))?;
            let cam = split(head(v, &format!("{side}_cam")))?;
            let tr = split(v.hand_translation[i])?;
            let mut per = Vec::with_capacity(frames);
            for t in 0..frames {
                per.push(HandPrediction {
                    vertices: verts[t].clone(),
                    keypoints: kp[t].clone(),
                    keypoints_2d: kp2[t].clone(),
                    pose_6d: pose[t].clone(),
                    rotations: rot[t].clone(),
                    betas: betas[t].clone(),
                    weak_camera: arr(&cam[t], "hand camera")?,
                    translation: arr(&tr[t], "hand translation")?,
                });
            }
            hands.push(per);
        }
        let rot6 = split(head(v, "object_rot"))?;
        let rot = split(v.object_rotation)?;
        let cam = split(head(v, "object_cam"))?;
        let tr = split(v.object_translation)?;
        let art = split(head(v, "object_articulation"))?;
        let objects: Vec<Vec<Vec<f32>>> = v
            .object_vertices
            .iter()
            .map(|&x| split(x))
            .collect::<Result<_>>()?;
        let [right, left] = [hands.remove(0), hands.remove(0)];
        let mut out = Vec::with_capacity(frames);
        for (t, (r, l)) in right.into_iter().zip(left).enumerate() {
            out.push(FramePrediction {
                class_logits: logits[t].clone(),
                class_probs: probs[t].clone(),
                hands: [r, l],
                object_rotation_6d: arr(&rot6[t], "object rotation 6D")?,
                object_rotation: arr(&rot[t], "object rotation")?,
                object_weak_camera: arr(&cam[t], "object camera")?,
                object_translation: arr(&tr[t], "object translation")?,
                articulation: art[t].first().copied().unwrap_or(f32::NAN),
                object_vertices: objects.iter().map(|c| c[t].clone()).collect(),
            });
        }
        Ok(out)
    }
}

fn rows3(m: &[f32]) -> Vec<[f32; 3]> {
    m.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect()
}

/// One frame in HOPformer's terms (the keys of its output dictionaries, ARCTIC's naming):
/// per hand `mano.v3d.cam` (vertices, camera frame), `mano.cam_t`, `mano.pose` (16
/// rotation matrices), `mano.beta`; `object.rot` (3 × 3), `object.cam_t`, `object.radian`,
/// `object.class_logits` (in the config's class order, ARCTIC's 11 first in HOPformer's).
pub fn hopformer_terms(f: &FramePrediction) -> serde_json::Value {
    let hand = |h: &HandPrediction| {
        serde_json::json!({
            "mano.v3d.cam": rows3(&h.vertices),
            "mano.j3d.cam": rows3(&h.keypoints),
            "mano.cam_t": h.translation,
            "mano.cam_t.wp": h.weak_camera,
            "mano.pose": h.rotations.chunks_exact(9).map(rows3).collect::<Vec<_>>(),
            "mano.beta": h.betas,
        })
    };
    serde_json::json!({
        "right": hand(&f.hands[0]),
        "left": hand(&f.hands[1]),
        "object": {
            "object.rot": rows3(&f.object_rotation),
            "object.cam_t": f.object_translation,
            "object.cam_t.wp": f.object_weak_camera,
            "object.radian": f.articulation,
            "object.class_logits": f.class_logits,
        },
    })
}
