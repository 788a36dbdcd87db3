//! HOPformer's training loss (issue 14, item 2): every term of JointTransformer's loss
//! (`src/callbacks/loss/loss_transformer_sf.py`, `src/utils/loss_modules.py`) plus the paper's
//! geodesic rotation and class terms, recorded into a plan with `kernels::train_loss`, with
//! the gradient of the weighted total with respect to every prediction tensor. Values come
//! back in one small tensor ([`TrainLoss::terms`]: [`TERMS`] in order, then the total); no
//! readback inside.
//!
//! Definitions (B samples; "valid" = mask > 0.5; vector_loss = mean over the valid samples'
//! elements, 0 when none; joints_loss = mean over all B · K · D elements of w_bk · r²):
//!
//! | term | definition |
//! | --- | --- |
//! | `mano/cam_t/{r,l}`, `object/cam_t` | vector_loss of the translation [B, 3], hand / object mask |
//! | `mano/kp2d/{r,l}` | joints_loss of normalised 2D keypoints [B, 21, 2], weights `joints_valid` |
//! | `mano/kp3d/{r,l}` | joints_loss of root-relative (joint 0) 3D keypoints [B, 21, 3] |
//! | `mano/pose/{r,l}` | vector_loss of the 16 joint rotations **as matrices** [B, 16, 9] (JointTransformer's: its labels are axis-angle turned into matrices) |
//! | `mano/beta/{r,l}` | vector_loss of β [B, 10] |
//! | `cd/ro`, `cd/lo` | contact deviation (`kernels::train_loss::Contact`, 3 mm) |
//! | `mano/transl/l` | vector_loss of (t_l − t_r), both hands valid |
//! | `object/kp2d` | vector_loss of [B, K, 2], object and keypoint masks |
//! | `object/kp3d` | vector_loss of [B, K, 3] relative to keypoint K/2 (the first bottom one) |
//! | `object/radian` | vector_loss of the articulation [B, 1], object and articulation masks |
//! | `object/rot` | vector_loss of the rotation matrix [B, 9] (JointTransformer's is on axis-angle) |
//! | `object/transl` | vector_loss of (t_o − t_r), right hand and object valid |
//! | `object/rot_geodesic` | mean geodesic angle (the paper's L^o_ω) |
//! | `object/class` | mean cross-entropy of the class logits (the paper's L^o_c) |

use crate::error::{Error, FieldCheck, Result};
use crate::gpu::{PlanBuilder, Value};
use crate::kernels::train_loss::{self as tl, Contact, Grad, Mse, Norm, Reference, Slot};

/// The terms, in the order of [`LossWeights`] and of [`TrainLoss::terms`].
pub const TERMS: [&str; TERM_COUNT] = [
    "mano/cam_t/r",
    "mano/cam_t/l",
    "object/cam_t",
    "mano/kp2d/r",
    "mano/kp3d/r",
    "mano/pose/r",
    "mano/beta/r",
    "mano/kp2d/l",
    "mano/kp3d/l",
    "mano/pose/l",
    "cd/ro",
    "cd/lo",
    "mano/transl/l",
    "mano/beta/l",
    "object/kp2d",
    "object/kp3d",
    "object/radian",
    "object/rot",
    "object/transl",
    "object/rot_geodesic",
    "object/class",
];
/// Number of terms.
pub const TERM_COUNT: usize = 21;

/// One weight per [`TERMS`] entry.
#[derive(Clone, Debug, PartialEq)]
pub struct LossWeights(pub [f32; TERM_COUNT]);

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights::joint_transformer()
    }
}

impl LossWeights {
    /// JointTransformer's weights (the default); its loss has no geodesic or class term (0).
    pub fn joint_transformer() -> LossWeights {
        LossWeights([
            1.0, 1.0, 1.0, 5.0, 5.0, 10.0, 0.001, 5.0, 5.0, 10.0, 1.0, 1.0, 1.0, 0.001, 1.0, 5.0,
            1.0, 1.0, 1.0, 0.0, 0.0,
        ])
    }

    /// The paper's weights (§ losses): λ^h_2D = 5, λ^r_3D = λ^o_3D = 5, λ^h_θ = λ^l_3D = 10,
    /// λ^h_β = λ^o_c = 0.001, the rest 1; the object rotation by the geodesic loss only (MSE
    /// on it 0), and the relative translations, which the paper does not list, 0.
    pub fn paper() -> LossWeights {
        LossWeights([
            1.0, 1.0, 1.0, 5.0, 5.0, 10.0, 0.001, 5.0, 10.0, 10.0, 1.0, 1.0, 0.0, 0.001, 1.0, 5.0,
            1.0, 0.0, 0.0, 1.0, 0.001,
        ])
    }

    /// The weight of term `name`.
    pub fn get(&self, name: &str) -> Option<f32> {
        TERMS.iter().position(|t| *t == name).map(|i| self.0[i])
    }

    /// Sets the weight of term `name`; an unknown name is an error.
    pub fn set(&mut self, name: &str, w: f32) -> Result<()> {
        let i = TERMS
            .iter()
            .position(|t| *t == name)
            .ok_or_else(|| Error::Invalid(format!("no loss term `{name}`")))?;
        self.0[i] = w;
        Ok(())
    }

    /// Every weight finite and ≥ 0; the error names every bad term.
    pub fn validate(&self) -> Result<()> {
        let mut c = FieldCheck::new("loss weights");
        for (name, &w) in TERMS.iter().zip(&self.0) {
            c.real(name, w as f64, 0.0, f64::MAX);
        }
        c.finish()
    }
}

/// One hand's predictions (or labels).
#[derive(Clone, Copy, Debug)]
pub struct Hand {
    /// Joint rotations as row-major matrices [B, 16, 9] (or [B, 16, 3, 3]).
    pub pose: Value,
    /// β [B, 10].
    pub betas: Value,
    /// 3D keypoints in the camera frame [B, 21, 3].
    pub kp3d: Value,
    /// Normalised 2D keypoints [B, 21, 2].
    pub kp2d: Value,
    /// Camera translation [B, 3].
    pub cam_t: Value,
    /// Vertices [B, V, 3] (camera frame; only predictions' are read).
    pub verts: Value,
}

/// The object's predictions (or labels).
#[derive(Clone, Copy, Debug)]
pub struct Object {
    /// Rotation matrix [B, 9].
    pub rot: Value,
    /// Camera translation [B, 3].
    pub cam_t: Value,
    /// Articulation in radians [B, 1].
    pub radian: Value,
    /// 3D keypoints [B, K, 3] (K even: top then bottom).
    pub kp3d: Value,
    /// Normalised 2D keypoints [B, K, 2].
    pub kp2d: Value,
    /// Class logits [B, C] (predictions) or class indices [B] (labels).
    pub class: Value,
    /// Vertices [B, O, 3] (only predictions' are read).
    pub verts: Value,
}

/// Predictions or labels of both hands and the object.
#[derive(Clone, Copy, Debug)]
pub struct Sample {
    /// Right hand.
    pub right: Hand,
    /// Left hand.
    pub left: Hand,
    /// Object.
    pub object: Object,
}

/// The masks and contact labels, [B] unless said.
#[derive(Clone, Copy, Debug)]
pub struct Masks {
    /// Right hand present (`right_valid`).
    pub right: Value,
    /// Left hand present.
    pub left: Value,
    /// Per-joint weights of the right hand [B, 21] (`joints_valid_r`).
    pub right_joints: Value,
    /// Of the left hand.
    pub left_joints: Value,
    /// Object labelled (`is_valid`).
    pub object: Value,
    /// Object keypoints labelled.
    pub object_keypoints: Value,
    /// Object articulated (an articulation label exists).
    pub articulated: Value,
    /// Label distance of each right-hand vertex to the object [B, V] and the nearest object
    /// vertex [B, V] (`dist.ro`, `idx.ro`).
    pub contact_right: (Value, Value),
    /// Of the left hand.
    pub contact_left: (Value, Value),
}

/// What [`record`] leaves in the plan (all kept).
#[derive(Clone, Copy, Debug)]
pub struct TrainLoss {
    /// Per-sample unweighted contributions [B, TERM_COUNT] (column sums are the terms).
    pub rows: Value,
    /// [TERM_COUNT + 1]: each term, then Σ w_t term_t.
    pub terms: Value,
    /// ∂ total / ∂ each prediction tensor, in the predictions' layout.
    pub grads: Sample,
}

struct Rec<'a, 'g> {
    plan: &'a mut PlanBuilder<'g>,
    batch: usize,
    rows: Value,
    weights: &'a LossWeights,
    touched: Vec<Value>,
}

impl Rec<'_, '_> {
    fn grad(&mut self, v: Value) -> Grad {
        let accumulate = self.touched.contains(&v);
        if !accumulate {
            self.touched.push(v);
        }
        Grad {
            value: v,
            accumulate,
        }
    }
    fn slot(&self, name: &str) -> (Slot, f32) {
        let i = TERMS.iter().position(|t| *t == name).unwrap_or(0);
        (
            Slot {
                rows: self.rows,
                stride: TERM_COUNT,
                slot: i,
            },
            self.weights.0[i],
        )
    }
    #[allow(clippy::too_many_arguments)]
    fn mse(
        &mut self,
        name: &str,
        (pred, grad): (Value, Value),
        label: Value,
        (k, d): (usize, usize),
        masks: (Value, Option<Value>),
        row_weights: Option<Value>,
        root: Option<usize>,
        reference: Option<(Value, Value, Value)>,
        norm: Norm,
    ) -> Result<()> {
        let g = self.grad(grad);
        let reference = reference.map(|(p, l, gr)| Reference {
            pred: p,
            label: l,
            grad: self.grad(gr),
        });
        let (out, w) = self.slot(name);
        let term = Mse {
            rows: k,
            dim: d,
            pred,
            label,
            mask: masks.0,
            mask2: masks.1,
            row_weights,
            root,
            reference,
            norm,
        };
        tl::mse(self.plan, self.batch, &term, w, g, out)
            .map_err(|e| Error::Invalid(format!("loss term `{name}`: {e}")))
    }
}

fn grads_like(plan: &mut PlanBuilder, s: &Sample) -> Result<Sample> {
    let mut t = |v: Value, what: &str| -> Result<Value> {
        let shape = plan.shape(v).to_vec();
        let g = plan.temp(&format!("d loss / d {what}"), &shape)?;
        plan.keep(g);
        Ok(g)
    };
    let mut hand = |h: &Hand, side: &str| -> Result<Hand> {
        Ok(Hand {
            pose: t(h.pose, &format!("{side} pose"))?,
            betas: t(h.betas, &format!("{side} betas"))?,
            kp3d: t(h.kp3d, &format!("{side} kp3d"))?,
            kp2d: t(h.kp2d, &format!("{side} kp2d"))?,
            cam_t: t(h.cam_t, &format!("{side} cam_t"))?,
            verts: t(h.verts, &format!("{side} vertices"))?,
        })
    };
    let right = hand(&s.right, "right")?;
    let left = hand(&s.left, "left")?;
    let o = &s.object;
    let object = Object {
        rot: t(o.rot, "object rotation")?,
        cam_t: t(o.cam_t, "object cam_t")?,
        radian: t(o.radian, "object articulation")?,
        kp3d: t(o.kp3d, "object kp3d")?,
        kp2d: t(o.kp2d, "object kp2d")?,
        class: t(o.class, "class logits")?,
        verts: t(o.verts, "object vertices")?,
    };
    Ok(Sample {
        right,
        left,
        object,
    })
}

fn dims(plan: &PlanBuilder, v: Value, batch: usize, d: usize, what: &str) -> Result<usize> {
    let n: usize = plan.shape(v).iter().product();
    if batch == 0 || n == 0 || n % (batch * d) != 0 {
        return Err(Error::shape(
            format!("{what} `{}`", plan.name(v)),
            format!("[{batch}, K, {d}]"),
            format!("{:?}", plan.shape(v)),
        ));
    }
    Ok(n / (batch * d))
}

/// Records every term of the loss for `batch` samples, their weighted total and the
/// gradients of the total with respect to every prediction (see the module's table).
/// Shapes are checked against the predictions' (errors name the tensor and the term).
pub fn record(
    plan: &mut PlanBuilder,
    batch: usize,
    pred: &Sample,
    label: &Sample,
    masks: &Masks,
    weights: &LossWeights,
) -> Result<TrainLoss> {
    weights.validate()?;
    let ko = dims(plan, pred.object.kp3d, batch, 3, "object kp3d prediction")?;
    if ko % 2 != 0 {
        return Err(Error::Invalid(format!(
            "object kp3d prediction `{}`: {ko} keypoints, not top and bottom halves",
            plan.name(pred.object.kp3d)
        )));
    }
    dims(plan, pred.object.verts, batch, 3, "object vertices")?;
    let rows = plan.temp("loss rows", &[batch, TERM_COUNT])?;
    let terms = plan.temp("loss terms", &[TERM_COUNT + 1])?;
    plan.keep(rows);
    plan.keep(terms);
    let grads = grads_like(plan, pred)?;
    let wt = plan
        .gpu()
        .upload("loss weights", &[TERM_COUNT], &weights.0)?;
    let wv = plan.external(&wt);
    let mut r = Rec {
        plan,
        batch,
        rows,
        weights,
        touched: Vec::new(),
    };
    let vs = Norm::ValidSamples;
    let sides = [
        (
            "r",
            &pred.right,
            &label.right,
            &grads.right,
            masks.right,
            masks.right_joints,
            masks.contact_right,
        ),
        (
            "l",
            &pred.left,
            &label.left,
            &grads.left,
            masks.left,
            masks.left_joints,
            masks.contact_left,
        ),
    ];
    for (s, p, l, g, m, joints, contact) in sides {
        r.mse(
            &format!("mano/cam_t/{s}"),
            (p.cam_t, g.cam_t),
            l.cam_t,
            (1, 3),
            (m, None),
            None,
            None,
            None,
            vs,
        )?;
        r.mse(
            &format!("mano/kp2d/{s}"),
            (p.kp2d, g.kp2d),
            l.kp2d,
            (21, 2),
            (m, None),
            Some(joints),
            None,
            None,
            Norm::Batch,
        )?;
        r.mse(
            &format!("mano/kp3d/{s}"),
            (p.kp3d, g.kp3d),
            l.kp3d,
            (21, 3),
            (m, None),
            Some(joints),
            Some(0),
            None,
            Norm::Batch,
        )?;
        r.mse(
            &format!("mano/pose/{s}"),
            (p.pose, g.pose),
            l.pose,
            (16, 9),
            (m, None),
            None,
            None,
            None,
            vs,
        )?;
        r.mse(
            &format!("mano/beta/{s}"),
            (p.betas, g.betas),
            l.betas,
            (1, 10),
            (m, None),
            None,
            None,
            None,
            vs,
        )?;
        dims(r.plan, p.verts, batch, 3, "hand vertices")?;
        let c = Contact {
            hand: p.verts,
            object: pred.object.verts,
            dist: contact.0,
            index: contact.1,
            mask: masks.object,
            hand_mask: m,
            threshold: 3e-3,
        };
        let name = format!("cd/{s}o");
        let (gh, go) = (r.grad(g.verts), r.grad(grads.object.verts));
        let (out, w) = r.slot(&name);
        tl::contact_deviation(r.plan, batch, &c, w, gh, go, out)
            .map_err(|e| Error::Invalid(format!("loss term `{name}`: {e}")))?;
    }
    let (po, lo, go) = (&pred.object, &label.object, &grads.object);
    let (pr, lr, gr) = (&pred.right, &label.right, &grads.right);
    r.mse(
        "object/cam_t",
        (po.cam_t, go.cam_t),
        lo.cam_t,
        (1, 3),
        (masks.object, None),
        None,
        None,
        None,
        vs,
    )?;
    r.mse(
        "mano/transl/l",
        (pred.left.cam_t, grads.left.cam_t),
        label.left.cam_t,
        (1, 3),
        (masks.left, Some(masks.right)),
        None,
        None,
        Some((pr.cam_t, lr.cam_t, gr.cam_t)),
        vs,
    )?;
    r.mse(
        "object/kp2d",
        (po.kp2d, go.kp2d),
        lo.kp2d,
        (ko, 2),
        (masks.object, Some(masks.object_keypoints)),
        None,
        None,
        None,
        vs,
    )?;
    r.mse(
        "object/kp3d",
        (po.kp3d, go.kp3d),
        lo.kp3d,
        (ko, 3),
        (masks.object, Some(masks.object_keypoints)),
        None,
        Some(ko / 2),
        None,
        vs,
    )?;
    r.mse(
        "object/radian",
        (po.radian, go.radian),
        lo.radian,
        (1, 1),
        (masks.object, Some(masks.articulated)),
        None,
        None,
        None,
        vs,
    )?;
    r.mse(
        "object/rot",
        (po.rot, go.rot),
        lo.rot,
        (1, 9),
        (masks.object, None),
        None,
        None,
        None,
        vs,
    )?;
    r.mse(
        "object/transl",
        (po.cam_t, go.cam_t),
        lo.cam_t,
        (1, 3),
        (masks.object, Some(masks.right)),
        None,
        None,
        Some((pr.cam_t, lr.cam_t, gr.cam_t)),
        vs,
    )?;
    let (out, w) = r.slot("object/rot_geodesic");
    let g = r.grad(go.rot);
    tl::geodesic(r.plan, batch, po.rot, lo.rot, masks.object, w, g, out)
        .map_err(|e| Error::Invalid(format!("loss term `object/rot_geodesic`: {e}")))?;
    let (out, w) = r.slot("object/class");
    let g = r.grad(go.class);
    tl::cross_entropy(r.plan, batch, po.class, lo.class, masks.object, w, g, out)
        .map_err(|e| Error::Invalid(format!("loss term `object/class`: {e}")))?;
    tl::loss_total(r.plan, batch, rows, TERM_COUNT, wv, terms)?;
    Ok(TrainLoss { rows, terms, grads })
}
