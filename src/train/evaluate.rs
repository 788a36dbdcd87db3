//! Held-out evaluation of a training run: the paper-style table ([`EvalTable`]) for any
//! predictor — the model ([`evaluate_model`]), per-sample predictions
//! ([`evaluate_predictions`]) such as the constant mean-pose predictor
//! ([`mean_pose_predictions`]) — and the table as Markdown ([`markdown`]).
//!
//! # Protocol
//!
//! Every held-out sample is its own one-frame sequence: its [`Labels`] become a
//! [`GroundTruth`], the prediction a [`Prediction`](crate::metrics::Prediction) (through `hopformer::video::to_prediction`,
//! with the object posed with the template of the sample's **true** class, so that vertex
//! orders agree; the predicted class is scored by the class accuracy alone), and
//! `metrics::evaluate_sequence` computes every series. The series of all samples are
//! concatenated and NaN-meaned (`metrics::Aggregator`, ARCTIC's aggregation), so each number
//! is a mean over the samples (or hands) that have it. MDev and ACC need sequences and are not
//! in the table.
//!
//! The definitions are the metrics module's (`src/metrics/pose.rs`, `contact.rs`), i.e.
//! ARCTIC's:
//!
//! - **MPJPE** (`mpjpe_mm`): root-aligned, the root being each hand's wrist (keypoint 0): the
//!   mean over the 21 keypoints of `|(p_j − p_0) − (g_j − g_0)|`, averaged over the hands
//!   present in the labels (ARCTIC's mean of the two hands), then over samples.
//! - **MRRPE** (`mrrpe_mm`): the error of the right-wrist → left-wrist vector, over samples with
//!   both hands (NaN when none has); `mrrpe_ro_mm` / `mrrpe_lo_mm`: right / left wrist → object
//!   root, over samples with that hand. The object root is the centroid of the bottom part
//!   (part id 2; every vertex of a one-part template).
//! - **SR@α** (`sr_005`, `sr_010`, fractions): both object vertex sets made relative to their
//!   own root, the fraction of vertices whose error is strictly below α × the object diameter
//!   (the template's largest vertex-to-vertex distance), averaged over samples.
//!   `sr_*_symaware`: EPIC-Contact's symmetry-aware variant for templates with a symmetry
//!   axis (the plain one otherwise).
//! - **AAE** (`aae_deg`): `|θ_pred − θ_gt|` in degrees, over samples of articulated templates
//!   only (a one-part template has no articulation to score).
//! - **CDev** (`cdev_mm`): over the hand vertices within 3 mm of the object in the labels, the
//!   predicted distance between the hand vertex and the object vertex it touches in the labels,
//!   averaged over the present hands, then samples. It is not 0 for a perfect prediction: it is
//!   then the labels' own contact distance (≤ 3 mm).
//! - **Cls** (`class_accuracy`, a fraction): the arg-max class equals the label's.
//! - `pose_l2_mm`: the mean object vertex error without alignment (the supplementary's pose
//!   L2 error). `object_translation_mm`: `|t_pred − t_gt|` of the object translation
//!   (`object.cam_t` against the label's `translation`), a training diagnostic, not a paper
//!   metric.
//!
//! Hands absent in the labels (`present: false`) are left out of every hand metric whatever is
//! predicted for them.

use glam::Vec3;
use serde::Serialize;

use crate::data::Labels;
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::hand::{forward_cpu, HandPose, ManoModel, Side};
use crate::hopformer::model::Hopformer;
use crate::hopformer::output::{FramePrediction, HandPrediction};
use crate::hopformer::protocol::{Frame, PlanSpec, Protocol};
use crate::hopformer::video::{to_prediction, SequenceRunner};
use crate::kernels::object_pose::{cpu::pose as pose_object, Hinge};
use crate::kernels::rotations::cpu as rot;
use crate::metrics::aggregate::{keys, Aggregator};
use crate::metrics::data::{GroundTruth, HandFrames, HAND_JOINTS, MANO_VERTS};
use crate::metrics::evaluate::{evaluate_sequence, EvalConfig};
use crate::metrics::frames::Frames;
use crate::object::template::PART_TOP;
use crate::object::{Category, Template, TemplatePool};
use crate::train::trainer::HAND_BOX_SCALE;

/// One held-out sample: its image and labels (synthetic samples made with
/// `SynthConfig { fixed_camera: true, .. }` for a model trained so).
#[derive(Clone, Copy, Debug)]
pub struct EvalSample<'a> {
    /// The RGB image (every sample of one evaluation has the same size).
    pub image: &'a image::RgbImage,
    /// Its labels.
    pub labels: &'a Labels,
}

/// The table: the paper's metrics the labels allow (see the module documentation for the
/// definitions), units in the field names, fractions in `[0, 1]` for rates, NaN where no
/// sample has the metric, plus the counts behind them.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalTable {
    /// Samples evaluated.
    pub samples: usize,
    /// Samples whose labels have the right hand.
    pub right_hands: usize,
    /// Samples whose labels have the left hand.
    pub left_hands: usize,
    /// Samples with both hands (the MRRPE right → left samples).
    pub hand_pairs: usize,
    /// Samples of articulated templates (the AAE samples).
    pub articulated: usize,
    /// Classification accuracy, fraction.
    pub class_accuracy: f64,
    /// Wrist-aligned MPJPE, both hands, mm.
    pub mpjpe_mm: f64,
    /// MRRPE right wrist → left wrist, mm (NaN when no sample has both hands).
    pub mrrpe_mm: f64,
    /// MRRPE right wrist → object root, mm.
    pub mrrpe_ro_mm: f64,
    /// MRRPE left wrist → object root, mm.
    pub mrrpe_lo_mm: f64,
    /// Object translation error `|t_pred − t_gt|`, mm.
    pub object_translation_mm: f64,
    /// Object vertex error without alignment, mm.
    pub pose_l2_mm: f64,
    /// Articulation error, degrees (articulated templates only).
    pub aae_deg: f64,
    /// Success rate at 5 % of the diameter, fraction.
    pub sr_005: f64,
    /// Success rate at 10 % of the diameter, fraction.
    pub sr_010: f64,
    /// Symmetry-aware SR@0.05, fraction.
    pub sr_005_symaware: f64,
    /// Symmetry-aware SR@0.1, fraction.
    pub sr_010_symaware: f64,
    /// Contact deviation, mm.
    pub cdev_mm: f64,
    /// Symmetry-aware contact deviation, mm.
    pub cdev_symaware_mm: f64,
}

/// What the evaluation needs of one class's template: the canonical mesh to pose (constant
/// predictors), its part ids (the object root), diameter (SR) and symmetry.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectClass {
    /// The category name.
    pub name: String,
    /// Canonical vertices [V × 3], metres.
    pub canonical: Vec<f32>,
    /// Per vertex: 1 for the articulated (top) part, else 0 \[V\].
    pub top: Vec<f32>,
    /// The hinge (a dummy one for one-part templates).
    pub hinge: Hinge,
    /// ARCTIC part id per vertex (1 top, 2 bottom) \[V\].
    pub part_ids: Vec<i64>,
    /// Largest vertex-to-vertex distance, metres.
    pub diameter_m: f32,
    /// Whether the template has a rotational-symmetry axis.
    pub symmetric: bool,
}

impl ObjectClass {
    /// From a template.
    pub fn from_template(t: &Template) -> ObjectClass {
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
        ObjectClass {
            name: t.category.name().to_string(),
            canonical: t.mesh.flat_vertices(),
            top: t
                .mesh
                .parts
                .iter()
                .map(|&p| f32::from(u8::from(p == PART_TOP)))
                .collect(),
            hinge,
            part_ids: t.mesh.parts.iter().map(|&p| i64::from(p)).collect(),
            diameter_m: t.diameter,
            symmetric: t.symmetry_axis.is_some(),
        }
    }

    /// Vertex count V.
    pub fn vertices(&self) -> usize {
        self.top.len()
    }

    /// The template posed: `R · articulate(v) + t` [V × 3] (the CPU twin of the model's).
    pub fn pose(&self, rotation: &[f32; 9], translation: [f32; 3], angle: f32) -> Vec<f32> {
        pose_object(
            &self.hinge,
            &self.canonical,
            &self.top,
            rotation,
            translation,
            angle,
        )
    }
}

/// Every class of `pool`, in its order (the labels' class index for `TemplatePool::procedural`).
pub fn pool_classes(pool: &TemplatePool) -> Vec<ObjectClass> {
    pool.templates
        .iter()
        .map(ObjectClass::from_template)
        .collect()
}

/// The classes `names` (a model's `config.classes`) looked up in `pool` by category, as
/// `Hopformer::load` does.
pub fn named_classes(pool: &TemplatePool, names: &[String]) -> Result<Vec<ObjectClass>> {
    names
        .iter()
        .map(|n| {
            pool.by_category(&Category::from_name(n))
                .map(ObjectClass::from_template)
                .ok_or_else(|| Error::Invalid(format!("class `{n}` has no template in the pool")))
        })
        .collect()
}

/// Runs `model` on every sample, `batch` frames per submit (a short last batch is padded),
/// under [`Protocol::Hopformer`] with each sample's labelled hand boxes (scale
/// [`HAND_BOX_SCALE`], the frame's centre square as the object view) — the protocol of
/// training.
pub fn predict_model(
    gpu: &Gpu,
    model: &Hopformer,
    samples: &[EvalSample],
    batch: usize,
) -> Result<Vec<FramePrediction>> {
    let first = samples
        .first()
        .ok_or_else(|| Error::Invalid("evaluation: no samples".into()))?;
    let (w, h) = first.image.dimensions();
    if let Some((i, s)) = samples
        .iter()
        .enumerate()
        .find(|(_, s)| s.image.dimensions() != (w, h))
    {
        return Err(Error::Invalid(format!(
            "evaluation: sample {i} is {:?} pixels, sample 0 {w}×{h}; one plan needs one size",
            s.image.dimensions()
        )));
    }
    let spec = PlanSpec {
        width: w as usize,
        height: h as usize,
        batch: batch.clamp(1, samples.len()),
        protocol: Protocol::Hopformer {
            intrinsics: None,
            hand_box_scale: HAND_BOX_SCALE,
        },
    };
    let runner = SequenceRunner::new(gpu, model, &spec)?;
    let mut out = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(spec.batch) {
        let frames: Vec<Frame> = chunk
            .iter()
            .map(|s| Frame {
                image: s.image,
                hands: s.labels.hand_boxes(),
            })
            .collect();
        out.extend(runner.run(gpu, &frames)?);
    }
    Ok(out)
}

/// Runs `model` on every sample ([`predict_model`]) and scores it against the labels, the
/// classes' templates taken from `TemplatePool::procedural()` by the model's class names
/// (the synthetic data's pool; see [`evaluate_model_with`] for another).
pub fn evaluate_model(
    gpu: &Gpu,
    model: &Hopformer,
    samples: &[EvalSample],
    batch: usize,
) -> Result<EvalTable> {
    let classes = named_classes(&TemplatePool::procedural()?, &model.config.classes)?;
    evaluate_model_with(gpu, model, samples, batch, &classes)
}

/// [`evaluate_model`] with the model's classes given (in `config.classes` order; their vertex
/// counts must be the model's templates').
pub fn evaluate_model_with(
    gpu: &Gpu,
    model: &Hopformer,
    samples: &[EvalSample],
    batch: usize,
    classes: &[ObjectClass],
) -> Result<EvalTable> {
    let counts: Vec<usize> = classes.iter().map(ObjectClass::vertices).collect();
    if counts != model.template_vertices {
        return Err(Error::Invalid(format!(
            "evaluation: the classes' templates have {counts:?} vertices, the model's {:?} \
             (another template pool?)",
            model.template_vertices
        )));
    }
    let preds = predict_model(gpu, model, samples, batch)?;
    evaluate_predictions(&preds, samples, classes)
}

fn frames_of(what: &str, points: &[[f32; 3]], n: usize) -> Result<Frames> {
    Frames::new(what, 1, n, points.iter().map(|p| Vec3::from(*p)).collect())
}

fn hand_frames(h: &crate::data::synthetic::HandLabel) -> Result<HandFrames> {
    if !h.present {
        return Ok(HandFrames {
            verts: Frames::from_fn(1, MANO_VERTS, |_, _| Vec3::ZERO),
            joints: Frames::from_fn(1, HAND_JOINTS, |_, _| Vec3::ZERO),
        });
    }
    Ok(HandFrames {
        verts: frames_of(
            &format!("{} hand vertices", h.side),
            &h.vertices,
            MANO_VERTS,
        )?,
        joints: frames_of(
            &format!("{} hand keypoints", h.side),
            &h.keypoints_3d,
            HAND_JOINTS,
        )?,
    })
}

/// One sample's labels as a one-frame [`GroundTruth`] (radian only for articulated templates).
pub fn ground_truth(labels: &Labels, classes: &[ObjectClass]) -> Result<GroundTruth> {
    let o = &labels.object;
    let c = classes.get(o.class).ok_or_else(|| {
        Error::Invalid(format!(
            "evaluation: label class {} is not one of the {} classes",
            o.class,
            classes.len()
        ))
    })?;
    if o.vertices.len() != c.vertices() {
        return Err(Error::Invalid(format!(
            "evaluation: the labelled `{}` has {} vertices, its class template {}",
            o.name,
            o.vertices.len(),
            c.vertices()
        )));
    }
    Ok(GroundTruth {
        right: hand_frames(&labels.right)?,
        left: hand_frames(&labels.left)?,
        object: frames_of("object vertices", &o.vertices, c.vertices())?,
        radian: o.articulated.then(|| vec![o.articulation]),
        class: Some(vec![o.class as i64]),
        is_valid: vec![true],
        right_valid: vec![labels.right.present],
        left_valid: vec![labels.left.present],
        part_ids: Some(c.part_ids.clone()),
        diameter: Some(c.diameter_m),
        symmetric: c.symmetric,
    })
}

/// Scores per-sample predictions (`preds[i]` for `samples[i]`; class indices and
/// `object_vertices` in `classes` order, which is the labels' class order).
pub fn evaluate_predictions(
    preds: &[FramePrediction],
    samples: &[EvalSample],
    classes: &[ObjectClass],
) -> Result<EvalTable> {
    if preds.len() != samples.len() {
        return Err(Error::Invalid(format!(
            "evaluation: {} predictions for {} samples",
            preds.len(),
            samples.len()
        )));
    }
    if samples.is_empty() {
        return Err(Error::Invalid("evaluation: no samples".into()));
    }
    let cfg = EvalConfig::default();
    let mut agg = Aggregator::new();
    let mut translation = Vec::with_capacity(samples.len());
    let mut table = EvalTable {
        samples: samples.len(),
        right_hands: 0,
        left_hands: 0,
        hand_pairs: 0,
        articulated: 0,
        class_accuracy: f64::NAN,
        mpjpe_mm: f64::NAN,
        mrrpe_mm: f64::NAN,
        mrrpe_ro_mm: f64::NAN,
        mrrpe_lo_mm: f64::NAN,
        object_translation_mm: f64::NAN,
        pose_l2_mm: f64::NAN,
        aae_deg: f64::NAN,
        sr_005: f64::NAN,
        sr_010: f64::NAN,
        sr_005_symaware: f64::NAN,
        sr_010_symaware: f64::NAN,
        cdev_mm: f64::NAN,
        cdev_symaware_mm: f64::NAN,
    };
    for (i, (p, s)) in preds.iter().zip(samples).enumerate() {
        let l = s.labels;
        let gt = ground_truth(l, classes)?;
        let class = l.object.class;
        let have = p.object_vertices.get(class).map_or(0, Vec::len);
        if have != 3 * classes[class].vertices() {
            return Err(Error::Invalid(format!(
                "evaluation: prediction {i} has {} object vertices for class {class}, its \
                 template {}",
                have / 3,
                classes[class].vertices()
            )));
        }
        let pred = to_prediction(std::slice::from_ref(p), class)?;
        let m = evaluate_sequence(&format!("sample {i}"), &pred, &gt, &cfg)?;
        agg.add(&m);
        let dt = Vec3::from(p.object_translation) - Vec3::from(l.object.translation);
        translation.push(f64::from(dt.length()) * 1e3);
        table.right_hands += usize::from(l.right.present);
        table.left_hands += usize::from(l.left.present);
        table.hand_pairs += usize::from(l.right.present && l.left.present);
        table.articulated += usize::from(l.object.articulated);
    }
    let m = agg.finish();
    let get = |k: &str| m.get(k).copied().unwrap_or(f64::NAN);
    let sa = |k: &str| get(&format!("{k}{}", keys::SYMMETRY_AWARE_SUFFIX));
    table.class_accuracy = get(keys::CLS) / 100.0;
    table.mpjpe_mm = get(keys::MPJPE);
    table.mrrpe_mm = get(keys::MRRPE_RL);
    table.mrrpe_ro_mm = get(keys::MRRPE_RO);
    table.mrrpe_lo_mm = get(keys::MRRPE_LO);
    table.object_translation_mm = translation.iter().sum::<f64>() / translation.len() as f64;
    table.pose_l2_mm = get(keys::POSE_L2);
    table.aae_deg = get(keys::AAE);
    table.sr_005 = get(keys::SR_05) / 100.0;
    table.sr_010 = get(keys::SR_10) / 100.0;
    table.sr_005_symaware = sa(keys::SR_05) / 100.0;
    table.sr_010_symaware = sa(keys::SR_10) / 100.0;
    table.cdev_mm = get(keys::CDEV);
    table.cdev_symaware_mm = sa(keys::CDEV);
    Ok(table)
}

/// The labels as a prediction (an oracle): both hands (zeros for an absent one), the object
/// posed as labelled for the true class (other classes' vertices left empty), the true class
/// with probability 1.
pub fn label_prediction(labels: &Labels, classes: &[ObjectClass]) -> Result<FramePrediction> {
    let o = &labels.object;
    if o.class >= classes.len() {
        return Err(Error::Invalid(format!(
            "label class {} is not one of the {} classes",
            o.class,
            classes.len()
        )));
    }
    let hand = |h: &crate::data::synthetic::HandLabel| {
        let flat3 = |v: &[[f32; 3]], n: usize| -> Vec<f32> {
            if h.present {
                v.iter().flatten().copied().collect()
            } else {
                vec![0.0; 3 * n]
            }
        };
        let mut rotations = Vec::with_capacity(144);
        for j in 0..16 {
            let aa = if !h.present {
                [0.0; 3]
            } else if j == 0 {
                std::array::from_fn(|k| f64::from(h.global_orient[k]))
            } else {
                std::array::from_fn(|k| f64::from(h.hand_pose[(j - 1) * 3 + k]))
            };
            rotations.extend(rot::axis_angle_to_matrix(aa).map(|x| x as f32));
        }
        HandPrediction {
            vertices: flat3(&h.vertices, MANO_VERTS),
            keypoints: flat3(&h.keypoints_3d, HAND_JOINTS),
            keypoints_2d: if h.present {
                h.keypoints_2d.iter().flatten().copied().collect()
            } else {
                vec![0.0; 2 * HAND_JOINTS]
            },
            pose_6d: rot6d_of(&rotations),
            rotations,
            betas: if h.present {
                h.betas.clone()
            } else {
                vec![0.0; 10]
            },
            weak_camera: [0.0; 3],
            translation: if h.present {
                std::array::from_fn(|k| h.transl[k])
            } else {
                [0.0; 3]
            },
        }
    };
    let mut object_vertices = vec![Vec::new(); classes.len()];
    object_vertices[o.class] = o.vertices.iter().flatten().copied().collect();
    let r: [f32; 9] = std::array::from_fn(|i| o.rotation[i / 3][i % 3]);
    let mut probs = vec![0.0; classes.len()];
    probs[o.class] = 1.0;
    Ok(FramePrediction {
        class_logits: probs.clone(),
        class_probs: probs,
        hands: [hand(&labels.right), hand(&labels.left)],
        object_rotation_6d: o.rot6d,
        object_rotation: r,
        object_weak_camera: [0.0; 3],
        object_translation: o.translation,
        articulation: o.articulation,
        object_vertices,
    })
}

fn rot6d_of(rotations: &[f32]) -> Vec<f32> {
    rotations
        .chunks_exact(9)
        .flat_map(|m| {
            let m: [f64; 9] = std::array::from_fn(|i| f64::from(m[i]));
            rot::matrix_to_rot6d(m).map(|x| x as f32)
        })
        .collect()
}

fn det3(m: &[f64; 9]) -> f64 {
    m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
        + m[2] * (m[3] * m[7] - m[4] * m[6])
}

/// The rotation nearest `m` in the Frobenius norm (the chordal-L2 mean of rotations whose sum
/// is `m`): the orthogonal polar factor by Newton's iteration `X ← (X + X⁻ᵀ) / 2`; when `m` is
/// (nearly) singular or a reflection, Gram–Schmidt of its first two rows instead.
pub fn nearest_rotation(m: [f64; 9]) -> [f64; 9] {
    let scale = m.iter().map(|x| x * x).sum::<f64>().sqrt();
    let fallback = |m: [f64; 9]| {
        let r = rot::rot6d_to_matrix(rot::matrix_to_rot6d(m));
        if r.iter().all(|x| x.is_finite()) {
            r
        } else {
            [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        }
    };
    if !(scale.is_finite() && scale > 0.0) {
        return fallback(m);
    }
    let mut x = m.map(|v| v / scale);
    if det3(&x) <= 1e-9 {
        return fallback(m);
    }
    for _ in 0..100 {
        let d = det3(&x);
        // X⁻ᵀ = cofactor(X) / det.
        let cof = [
            x[4] * x[8] - x[5] * x[7],
            x[5] * x[6] - x[3] * x[8],
            x[3] * x[7] - x[4] * x[6],
            x[2] * x[7] - x[1] * x[8],
            x[0] * x[8] - x[2] * x[6],
            x[1] * x[6] - x[0] * x[7],
            x[1] * x[5] - x[2] * x[4],
            x[2] * x[3] - x[0] * x[5],
            x[0] * x[4] - x[1] * x[3],
        ];
        let next: [f64; 9] = std::array::from_fn(|i| 0.5 * (x[i] + cof[i] / d));
        let change: f64 = next.iter().zip(&x).map(|(a, b)| (a - b).abs()).sum();
        x = next;
        if change < 1e-13 {
            break;
        }
    }
    x
}

fn mean_rotation(ms: impl Iterator<Item = [f64; 9]>) -> [f64; 9] {
    let mut sum = [0.0; 9];
    for m in ms {
        for (s, v) in sum.iter_mut().zip(m) {
            *s += v;
        }
    }
    nearest_rotation(sum)
}

fn mean_of(rows: &[Vec<f32>], n: usize) -> Vec<f64> {
    let mut s = vec![0.0; n];
    for r in rows {
        for (a, b) in s.iter_mut().zip(r) {
            *a += f64::from(*b);
        }
    }
    let k = rows.len().max(1) as f64;
    s.iter().map(|v| v / k).collect()
}

/// A constant predictor: over the `train` labels, each hand's mean joint rotations (per joint,
/// the chordal mean: the summed matrices projected back to a rotation), mean betas and
/// translation (over the labels with that hand), the object's mean translation, chordal-mean
/// rotation, mean articulation (over articulated labels; 0 when none) and the most frequent
/// class (ties: the lower index). Hands are posed on the CPU with `hands` (right, left; MANO
/// with `flat_hand_mean` poses, as the labels), the object with every class's template; a
/// side no train label has gets the flat hand at the mean object translation. One
/// prediction per sample, the same except for the 2D keypoints (projected with each sample's
/// intrinsics); weak-perspective cameras are zeros.
pub fn mean_pose_predictions(
    train: &[&Labels],
    samples: &[EvalSample],
    hands: [&ManoModel; 2],
    classes: &[ObjectClass],
) -> Result<Vec<FramePrediction>> {
    if train.is_empty() {
        return Err(Error::Invalid(
            "mean-pose predictor: no training labels".into(),
        ));
    }
    if hands[0].side != Side::Right || hands[1].side != Side::Left {
        return Err(Error::Invalid(
            "mean-pose predictor: hands must be [right, left]".into(),
        ));
    }
    if let Some(l) = train.iter().find(|l| l.object.class >= classes.len()) {
        return Err(Error::Invalid(format!(
            "mean-pose predictor: label class {} is not one of the {} classes",
            l.object.class,
            classes.len()
        )));
    }
    let obj_t = mean_of(
        &train
            .iter()
            .map(|l| l.object.translation.to_vec())
            .collect::<Vec<_>>(),
        3,
    );
    let obj_t: [f32; 3] = std::array::from_fn(|k| obj_t[k] as f32);
    let obj_r = mean_rotation(
        train
            .iter()
            .map(|l| std::array::from_fn(|i| f64::from(l.object.rotation[i / 3][i % 3]))),
    )
    .map(|x| x as f32);
    let arts: Vec<f64> = train
        .iter()
        .filter(|l| l.object.articulated)
        .map(|l| f64::from(l.object.articulation))
        .collect();
    let articulation = if arts.is_empty() {
        0.0
    } else {
        (arts.iter().sum::<f64>() / arts.len() as f64) as f32
    };
    let mut votes = vec![0usize; classes.len()];
    for l in train {
        votes[l.object.class] += 1;
    }
    let best = votes.iter().copied().max().unwrap_or(0);
    let class = votes.iter().position(|&v| v == best).unwrap_or(0);

    // Each hand: (rotations [16 × 9], betas, transl), posed once.
    let mut posed = Vec::with_capacity(2);
    for (side, model) in [Side::Right, Side::Left].into_iter().zip(hands) {
        let labels: Vec<&crate::data::synthetic::HandLabel> = train
            .iter()
            .map(|l| {
                if side == Side::Right {
                    &l.right
                } else {
                    &l.left
                }
            })
            .filter(|h| h.present)
            .collect();
        if let Some(h) = labels.iter().find(|h| !h.flat_hand_mean) {
            return Err(Error::Invalid(format!(
                "mean-pose predictor: a {} hand label has flat_hand_mean = false",
                h.side
            )));
        }
        let mut rotations = Vec::with_capacity(144);
        for j in 0..16 {
            let r = if labels.is_empty() {
                [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
            } else {
                mean_rotation(labels.iter().map(|h| {
                    let aa = if j == 0 {
                        &h.global_orient[..]
                    } else {
                        &h.hand_pose[(j - 1) * 3..j * 3]
                    };
                    rot::axis_angle_to_matrix(std::array::from_fn(|k| f64::from(aa[k])))
                }))
            };
            rotations.extend(r.map(|x| x as f32));
        }
        let (betas, transl): (Vec<f32>, [f32; 3]) = if labels.is_empty() {
            (vec![0.0; 10], obj_t)
        } else {
            let b = mean_of(
                &labels.iter().map(|h| h.betas.clone()).collect::<Vec<_>>(),
                10,
            );
            let t = mean_of(
                &labels.iter().map(|h| h.transl.clone()).collect::<Vec<_>>(),
                3,
            );
            (
                b.iter().map(|&x| x as f32).collect(),
                std::array::from_fn(|k| t[k] as f32),
            )
        };
        let out = forward_cpu(
            model,
            HandPose::Matrices,
            true,
            &betas,
            &rotations[..9],
            &rotations[9..],
            transl,
        );
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        posed.push((
            rotations.clone(),
            betas,
            transl,
            f32s(&out.vertices),
            f32s(&out.keypoints),
        ));
    }
    let object_vertices: Vec<Vec<f32>> = classes
        .iter()
        .map(|c| c.pose(&obj_r, obj_t, articulation))
        .collect();
    let r6: [f32; 6] = std::array::from_fn(|i| obj_r[i]);
    let mut probs = vec![0.0; classes.len()];
    probs[class] = 1.0;
    Ok(samples
        .iter()
        .map(|s| {
            let [fx, fy, cx, cy] = s.labels.intrinsics;
            let hand = |i: usize| {
                let (rotations, betas, transl, vertices, keypoints) = &posed[i];
                HandPrediction {
                    keypoints_2d: keypoints
                        .chunks_exact(3)
                        .flat_map(|p| [fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy])
                        .collect(),
                    vertices: vertices.clone(),
                    keypoints: keypoints.clone(),
                    pose_6d: rot6d_of(rotations),
                    rotations: rotations.clone(),
                    betas: betas.clone(),
                    weak_camera: [0.0; 3],
                    translation: *transl,
                }
            };
            FramePrediction {
                class_logits: probs.clone(),
                class_probs: probs.clone(),
                hands: [hand(0), hand(1)],
                object_rotation_6d: r6,
                object_rotation: obj_r,
                object_weak_camera: [0.0; 3],
                object_translation: obj_t,
                articulation,
                object_vertices: object_vertices.clone(),
            }
        })
        .collect())
}

fn cell(v: f64, scale: f64) -> String {
    if v.is_nan() {
        "–".into()
    } else {
        format!("{:.2}", v * scale)
    }
}

/// The tables as Markdown: a header, then one row per `(name, table)`; rates in %, NaN as "–".
pub fn markdown(rows: &[(&str, &EvalTable)]) -> String {
    let mut s = String::from(
        "| predictor | samples | Cls % | MPJPE mm | MRRPE r→l mm | MRRPE r→o mm | \
         MRRPE l→o mm | obj. t mm | pose L2 mm | AAE ° | SR@0.05 % | SR@0.1 % | CDev mm |\n\
         | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | \
         ---: |\n",
    );
    for (name, t) in rows {
        let cells = [
            cell(t.class_accuracy, 100.0),
            cell(t.mpjpe_mm, 1.0),
            cell(t.mrrpe_mm, 1.0),
            cell(t.mrrpe_ro_mm, 1.0),
            cell(t.mrrpe_lo_mm, 1.0),
            cell(t.object_translation_mm, 1.0),
            cell(t.pose_l2_mm, 1.0),
            cell(t.aae_deg, 1.0),
            cell(t.sr_005, 100.0),
            cell(t.sr_010, 100.0),
            cell(t.cdev_mm, 1.0),
        ];
        s.push_str(&format!(
            "| {} | {} | {} |\n",
            name.replace('|', "\\|"),
            t.samples,
            cells.join(" | ")
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rotation_of_a_rotation_and_of_a_scaled_mean() {
        let a = rot::axis_angle_to_matrix([0.3, -0.2, 0.5]);
        let r = nearest_rotation(a.map(|x| 3.0 * x));
        assert!(r.iter().zip(&a).all(|(x, y)| (x - y).abs() < 1e-10));
        // The chordal mean of rotations about one axis by ±θ is the identity.
        let p = rot::axis_angle_to_matrix([0.0, 0.0, 0.7]);
        let q = rot::axis_angle_to_matrix([0.0, 0.0, -0.7]);
        let m = nearest_rotation(std::array::from_fn(|i| p[i] + q[i]));
        let id = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert!(
            m.iter().zip(&id).all(|(x, y)| (x - y).abs() < 1e-10),
            "{m:?}"
        );
        let z = nearest_rotation([0.0; 9]);
        assert!(z.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn markdown_has_a_row_per_table() {
        let t = EvalTable {
            samples: 3,
            right_hands: 2,
            left_hands: 1,
            hand_pairs: 0,
            articulated: 0,
            class_accuracy: 0.5,
            mpjpe_mm: 1.0,
            mrrpe_mm: f64::NAN,
            mrrpe_ro_mm: 2.0,
            mrrpe_lo_mm: 3.0,
            object_translation_mm: 4.0,
            pose_l2_mm: 5.0,
            aae_deg: f64::NAN,
            sr_005: 0.25,
            sr_010: 1.0,
            sr_005_symaware: 0.25,
            sr_010_symaware: 1.0,
            cdev_mm: 6.0,
            cdev_symaware_mm: 6.0,
        };
        let md = markdown(&[("a", &t), ("b|c", &t)]);
        assert_eq!(md.lines().count(), 4);
        assert!(md.contains("| a | 3 | 50.00 | 1.00 | – | 2.00 |"), "{md}");
        assert!(md.contains("b\\|c"));
    }
}
