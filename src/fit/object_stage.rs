//! Stages 1 and 2 on the GPU for all initialisations at once: object rotation (6D),
//! translation and (stage 2) scale, by Adam, `steps_per_submit` steps per submit.
//!
//! Loss row per hypothesis ([`SLOTS`] numbers, unweighted except penetration, see below):
//! 0 L_con · 1 1 − IoU · 2 centroid distance · 3 w·penetration · 4 w_scale·(scale term) ·
//! 5 unused. Under [`Objective::Hopgpu`]: mean contact distance (m), soft IoU, centroid
//! distance in render pixels, mean penetration depth (m), (log s)², one template shared by the
//! hypotheses, parameters carried from stage 1 into stage 2. Under [`Objective::EcFit`]
//! (published EC-fit's): contact MSE (m²), IoU with the union clamped, centroid distance over
//! the frame height, SDF collision (Σρ)² ([`collision`]), (s − 1)² on a linear scale, and a
//! template per hypothesis that [`ObjectStage::rebase`] resets at the start of each stage
//! (see [`super::rebase`]).

use super::config::{FitConfig, Objective, StageSchedule};
use super::problem::{Problem, LOG_SCALE, OBJECT_PARAMS};
use super::rebase::{Similarity, ECFIT_START_6D};
use crate::error::Result;
use crate::gpu::{Gpu, Plan, PlanBuilder, Tensor, Value};
use crate::kernels::layout::{self, CopyDesc};
use crate::kernels::rigid::{self as rigid_kernel, RigidOptions};
use crate::kernels::{
    collision, contact, elementwise, mask_loss, optim, prior, rigid, sdf, sdf_grid, soft, soft_grad,
};

/// Numbers per hypothesis in a loss row.
pub const SLOTS: usize = 6;

/// The device tensors of the object stages.
pub struct ObjectStage {
    /// Hypotheses B (initialisations).
    pub batch: usize,
    /// [B, 10] current parameters.
    pub params: Tensor,
    moments: Tensor,
    step: Tensor,
    lr: Tensor,
    /// The current step's loss rows [B, SLOTS], and every step's of a submit
    /// [steps_per_submit, B, SLOTS] (copied on the GPU after each step; one readback).
    row: Tensor,
    curve: Tensor,
    inputs: Inputs,
}

/// Constant inputs.
struct Inputs {
    template: Tensor,
    contacts_object: Tensor,
    contacts_hand: Tensor,
    faces: Tensor,
    csr_start: Tensor,
    corners: Tensor,
    target: Tensor,
    hand_mask: Tensor,
    occlusion: Tensor,
    hand_grid: Tensor,
    surface: HandSurface,
    prior_reference: Tensor,
    prior_quad: Tensor,
    prior_norm: Tensor,
    soft: soft::SoftParams,
    nv: usize,
    nc: usize,
    objective: Objective,
    rigid: RigidOptions,
    mask_form: mask_loss::MaskLossForm,
    contact_form: contact::ContactForm,
    /// The template [V × 3] and contact points [C × 3] in the object's own frame (EC-fit's
    /// per-hypothesis templates are posed copies of them).
    template_host: Vec<f32>,
    contacts_host: Vec<f32>,
}

/// The grid the object's vertices are pushed out of the hand with.
enum HandSurface {
    /// hopgpu: signed distances at `sdf_pitch`, mean penetration depth.
    Penetration(sdf_grid::GridSpec),
    /// EC-fit: its 32³ collision grid over the hand's box × 1.2.
    Collision(collision::CollisionGrid),
}

/// EC-fit's margin of the hand's collision box in stage 2 (`forward_upd_object`'s default).
pub const ECFIT_HAND_BOX_SCALE: f32 = 0.2;

/// Values of the constant inputs inside one plan.
struct InputValues {
    template: Value,
    contacts_object: Value,
    contacts_hand: Value,
    faces: Value,
    csr_start: Value,
    corners: Value,
    target: Value,
    hand_mask: Value,
    occlusion: Value,
    hand_grid: Value,
    prior: prior::Prior,
}

impl Inputs {
    fn values(&self, plan: &mut PlanBuilder) -> InputValues {
        InputValues {
            template: plan.external(&self.template),
            contacts_object: plan.external(&self.contacts_object),
            contacts_hand: plan.external(&self.contacts_hand),
            faces: plan.external(&self.faces),
            csr_start: plan.external(&self.csr_start),
            corners: plan.external(&self.corners),
            target: plan.external(&self.target),
            hand_mask: plan.external(&self.hand_mask),
            occlusion: plan.external(&self.occlusion),
            hand_grid: plan.external(&self.hand_grid),
            prior: prior::Prior {
                reference: plan.external(&self.prior_reference),
                quad: plan.external(&self.prior_quad),
                norm: plan.external(&self.prior_norm),
            },
        }
    }
}

/// Builds the signed-distance grid of a closed mesh on the GPU (one submit).
pub fn build_grid(
    gpu: &Gpu,
    vertices: &[f32],
    faces: &[[u32; 3]],
    pitch: f32,
    name: &str,
) -> Result<(sdf_grid::GridSpec, Tensor)> {
    let spec = sdf_grid::GridSpec::around(vertices, 2.0 * pitch + 0.005, pitch)?;
    let nodes = spec.node_points();
    let n = nodes.len() / 3;
    let tp = gpu.upload(&format!("{name}.nodes"), &[n, 3], &nodes)?;
    let tv = gpu.upload(
        &format!("{name}.vertices"),
        &[vertices.len() / 3, 3],
        vertices,
    )?;
    let tf = gpu.upload(
        &format!("{name}.faces"),
        &[faces.len(), 3],
        &sdf::face_words(faces, vertices.len() / 3)?,
    )?;
    let grid = gpu.zeros(&format!("{name}.sdf_grid"), &[n, 4])?;
    let mut plan = PlanBuilder::new(gpu);
    let (p, v, f, g) = (
        plan.external(&tp),
        plan.external(&tv),
        plan.external(&tf),
        plan.external(&grid),
    );
    sdf::signed_distance(&mut plan, p, v, f, g)?;
    plan.build()?.run(gpu)?;
    Ok((spec, grid))
}

/// Which terms a plan includes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectTerms {
    /// Stage 1: contact only.
    Contact,
    /// Stage 2: contact, masks, penetration, scale.
    Full,
}

impl ObjectStage {
    /// Uploads the problem; `initial` [B × 10] parameters.
    pub fn new(gpu: &Gpu, p: &Problem, cfg: &FitConfig) -> Result<ObjectStage> {
        let b = p.batch();
        let nv = p.object_vertices.len() / 3;
        let nc = p.object_contacts.len() / 3;
        let (start, corners) = soft::vertex_corners(&p.object_faces, nv);
        let ecfit = cfg.objective == Objective::EcFit;
        let (surface, hand_grid) = if ecfit {
            let spec = collision::CollisionGrid::new(&p.hand_vertices, ECFIT_HAND_BOX_SCALE)?;
            let grid = collision::build(gpu, &spec, &p.hand_vertices, &p.hand_faces, "hand")?;
            (HandSurface::Collision(spec), grid)
        } else {
            let (spec, grid) =
                build_grid(gpu, &p.hand_vertices, &p.hand_faces, cfg.sdf_pitch, "hand")?;
            (HandSurface::Penetration(spec), grid)
        };
        let (w, h) = (p.window.width, p.window.height);
        let mut quad = vec![0.0; OBJECT_PARAMS];
        quad[LOG_SCALE] = cfg.weights.scale;
        let mut reference = vec![0.0; OBJECT_PARAMS];
        let (rigid, mask_form, contact_form) = if ecfit {
            // (s − 1)² on the linear scale; the centroid distance over the frame's height, an
            // empty silhouette's centroid at the frame's centre (EC-fit's conventions).
            reference[LOG_SCALE] = 1.0;
            (
                RigidOptions {
                    scale: rigid_kernel::Scale::Linear,
                    template: rigid_kernel::Template::PerHypothesis,
                },
                p.ecfit_mask_form(),
                contact::ContactForm::MeanSquared,
            )
        } else {
            (
                RigidOptions::default(),
                mask_loss::MaskLossForm::Hopgpu,
                contact::ContactForm::MeanDistance,
            )
        };
        let lift = |v: &[f32]| -> Vec<f32> {
            v.chunks_exact(3)
                .flat_map(|q| (0..3).map(move |k| q[k] + p.origin[k]))
                .collect()
        };
        let (template_host, contacts_host) = (lift(&p.object_vertices), lift(&p.object_contacts));
        let (template, contacts_object) = if ecfit {
            (
                gpu.zeros("object.templates", &[b, nv, 3])?,
                gpu.zeros("object.contact_point_templates", &[b, nc, 3])?,
            )
        } else {
            (
                gpu.upload("object.template", &[nv, 3], &p.object_vertices)?,
                gpu.upload("object.contact_points", &[nc, 3], &p.object_contacts)?,
            )
        };
        let inputs = Inputs {
            template,
            contacts_object,
            contacts_hand: gpu.upload("hand.contact_points", &[nc, 3], &p.hand_contacts)?,
            faces: gpu.upload(
                "object.faces",
                &[p.object_faces.len(), 3],
                &sdf::face_words(&p.object_faces, nv)?,
            )?,
            csr_start: gpu.upload("object.corner_starts", &[start.len()], &start)?,
            corners: gpu.upload("object.corners", &[corners.len()], &corners)?,
            target: gpu.upload("mask.object", &[h, w], &p.object_target)?,
            hand_mask: gpu.upload("mask.hand", &[h, w], &p.hand_target)?,
            occlusion: gpu.upload("mask.occlusion", &[h, w], &p.occlusion)?,
            hand_grid,
            surface,
            prior_reference: gpu.upload("prior.reference", &[OBJECT_PARAMS], &reference)?,
            prior_quad: gpu.upload("prior.quad", &[OBJECT_PARAMS], &quad)?,
            prior_norm: gpu.zeros("prior.norm", &[OBJECT_PARAMS])?,
            soft: p.soft.kernel_params(),
            nv,
            nc,
            objective: cfg.objective,
            rigid,
            mask_form,
            contact_form,
            template_host,
            contacts_host,
        };
        let stage = ObjectStage {
            batch: b,
            params: gpu.upload("object.params", &[b, OBJECT_PARAMS], &p.init_params)?,
            moments: gpu.zeros("object.adam_moments", &[b, OBJECT_PARAMS, 2])?,
            step: gpu.zeros("object.adam_step", &[1])?,
            lr: gpu.zeros("object.lr", &[OBJECT_PARAMS])?,
            row: gpu.zeros("object.losses", &[b, SLOTS])?,
            curve: gpu.zeros("object.loss_curve", &[cfg.steps_per_submit, b, SLOTS])?,
            inputs,
        };
        if ecfit {
            stage.rebase(gpu, &p.init_poses, p.hand_centroid)?;
        }
        Ok(stage)
    }

    /// EC-fit's start of a stage: each hypothesis's template becomes its template posed by
    /// `poses` less the hand's centroid `centre`, and its parameters EC-fit's fresh start
    /// (6D [`ECFIT_START_6D`], translation `centre`, scale 1).
    pub fn rebase(&self, gpu: &Gpu, poses: &[Similarity], centre: [f64; 3]) -> Result<()> {
        let (t, c) = self.templates(poses, centre);
        let mut params = Vec::new();
        for _ in 0..self.batch {
            params.extend(ECFIT_START_6D);
            params.extend(centre.map(|x| x as f32));
            params.push(1.0);
        }
        gpu.write(&self.inputs.template, &t)?;
        gpu.write(&self.inputs.contacts_object, &c)?;
        gpu.write(&self.params, &params)
    }

    /// The rebased templates of [`ObjectStage::rebase`]: per hypothesis, the vertices
    /// [B × V × 3] and contact points [B × C × 3] posed by `poses`, less `centre`.
    pub fn templates(&self, poses: &[Similarity], centre: [f64; 3]) -> (Vec<f32>, Vec<f32>) {
        let back = Similarity::translation(centre.map(|x| -x));
        let (mut t, mut c) = (Vec::new(), Vec::new());
        for pose in poses.iter().take(self.batch) {
            let to_local = pose.then(&back);
            t.extend(to_local.apply(&self.inputs.template_host));
            c.extend(to_local.apply(&self.inputs.contacts_host));
        }
        (t, c)
    }

    /// Each hypothesis's pose of the object template (object frame → camera) now: under
    /// [`Objective::EcFit`] the stage's parameters after `poses`, the poses of its start (and
    /// `centre` the hand's centroid it rebased on); else the parameters themselves, about
    /// `origin`.
    pub fn poses(
        &self,
        gpu: &Gpu,
        poses: &[Similarity],
        centre: [f64; 3],
        origin: [f32; 3],
    ) -> Result<Vec<Similarity>> {
        let params = gpu.download(&self.params)?;
        let back = Similarity::translation(centre.map(|x| -x));
        Ok(params
            .chunks_exact(OBJECT_PARAMS)
            .enumerate()
            .map(|(b, p)| match self.inputs.objective {
                Objective::EcFit => poses[b]
                    .then(&back)
                    .then(&Similarity::from_params(p, [0.0; 3], false)),
                Objective::Hopgpu => Similarity::from_params(p, origin, true),
            })
            .collect())
    }

    /// Records the loss terms and ∂L/∂params for every hypothesis; returns the gradient.
    fn record_terms(
        &self,
        plan: &mut PlanBuilder,
        cfg: &FitConfig,
        terms: ObjectTerms,
        x: &InputValues,
        params: Value,
        losses: Value,
    ) -> Result<Value> {
        let (b, nc, nv) = (self.batch, self.inputs.nc, self.inputs.nv);
        let wt = &cfg.weights;
        let oc = plan.temp("object.contact_points_posed", &[b, nc, 3])?;
        rigid::rigid_forward(plan, b, params, x.contacts_object, oc, self.inputs.rigid)?;
        let g_oc = plan.temp("∂L/∂object_contacts", &[b, nc, 3])?;
        let g_hc = plan.temp("∂L/∂hand_contacts (unused)", &[b, nc, 3])?;
        let w_contact = match terms {
            ObjectTerms::Contact => wt.stage1_contact,
            ObjectTerms::Full => wt.contact,
        };
        contact::contact_loss(
            plan,
            b,
            w_contact,
            self.inputs.contact_form,
            x.contacts_hand,
            oc,
            g_oc,
            g_hc,
            losses,
            (SLOTS, 0),
        )?;
        let grad = plan.temp("∂L/∂object_params", &[b, OBJECT_PARAMS])?;
        rigid::rigid_backward(
            plan,
            b,
            params,
            x.contacts_object,
            g_oc,
            grad,
            false,
            self.inputs.rigid,
        )?;
        if terms == ObjectTerms::Contact {
            return Ok(grad);
        }
        let s = &self.inputs.soft;
        let verts = plan.temp("object.vertices_posed", &[b, nv, 3])?;
        rigid::rigid_forward(plan, b, params, x.template, verts, self.inputs.rigid)?;
        let alpha = plan.temp("object.silhouette", &[b, s.height, s.width])?;
        let fwd = soft::soft_silhouette_batch(plan, s, b, verts, x.faces, alpha)?;
        let g_alpha = plan.temp("∂L/∂silhouette", &[b, s.height, s.width])?;
        mask_loss::mask_loss_batch(
            plan,
            mask_loss::MaskShape {
                batch: b,
                width: s.width,
                height: s.height,
            },
            mask_loss::MaskWeights {
                iou: wt.object_mask,
                centroid: wt.object_centroid,
            },
            self.inputs.mask_form,
            alpha,
            mask_loss::Masks {
                target: x.target,
                hand: x.hand_mask,
                occluder: x.occlusion,
            },
            g_alpha,
            losses,
            (SLOTS, 1),
        )?;
        let g_sil = plan.temp("∂L/∂vertices (silhouette)", &[b, nv, 3])?;
        soft_grad::soft_backward_batch(plan, &fwd, x.csr_start, x.corners, g_alpha, g_sil)?;
        let g_pen = plan.temp("∂L/∂vertices (penetration)", &[b, nv, 3])?;
        match &self.inputs.surface {
            HandSurface::Penetration(spec) => sdf_grid::penetration(
                plan,
                spec,
                b,
                x.hand_grid,
                verts,
                wt.object_penetration,
                g_pen,
                losses,
                SLOTS,
                3,
            )?,
            HandSurface::Collision(spec) => collision::collision(
                plan,
                spec,
                b,
                x.hand_grid,
                verts,
                wt.object_penetration,
                g_pen,
                losses,
                SLOTS,
                3,
            )?,
        }
        let g_v = plan.temp("∂L/∂vertices", &[b, nv, 3])?;
        elementwise::add(plan, g_sil, g_pen, g_v)?;
        rigid::rigid_backward(
            plan,
            b,
            params,
            x.template,
            g_v,
            grad,
            true,
            self.inputs.rigid,
        )?;
        prior::param_prior(plan, b, params, &x.prior, grad, losses, (SLOTS, 4))?;
        Ok(grad)
    }

    /// A plan of `steps` (≤ `steps_per_submit`) optimisation steps: terms, backward, Adam.
    pub fn step_plan(
        &self,
        gpu: &Gpu,
        cfg: &FitConfig,
        terms: ObjectTerms,
        steps: usize,
    ) -> Result<Plan> {
        let mut plan = PlanBuilder::new(gpu);
        let x = self.inputs.values(&mut plan);
        let (params, moments, step, lr) = (
            plan.external(&self.params),
            plan.external(&self.moments),
            plan.external(&self.step),
            plan.external(&self.lr),
        );
        let (row, curve) = (plan.external(&self.row), plan.external(&self.curve));
        let n = self.batch * SLOTS;
        for k in 0..steps.min(cfg.steps_per_submit) {
            let grad = self.record_terms(&mut plan, cfg, terms, &x, params, row)?;
            let mut copy = CopyDesc::flat(n);
            copy.to.off = k * n;
            layout::copy2d(&mut plan, &copy, row, curve)?;
            let [b1, b2] = cfg.adam_betas;
            optim::adam(
                &mut plan,
                self.batch,
                b1,
                b2,
                cfg.adam_eps,
                params,
                grad,
                lr,
                moments,
                step,
            )?;
            optim::adam_tick(&mut plan, step)?;
        }
        plan.build()
    }

    /// A plan that evaluates the losses and the gradient once, without a step (for checks):
    /// returns it and the kept gradient value.
    pub fn gradient_plan(
        &self,
        gpu: &Gpu,
        cfg: &FitConfig,
        terms: ObjectTerms,
    ) -> Result<(Plan, Value)> {
        let mut plan = PlanBuilder::new(gpu);
        let x = self.inputs.values(&mut plan);
        let params = plan.external(&self.params);
        let row = plan.external(&self.row);
        let grad = self.record_terms(&mut plan, cfg, terms, &x, params, row)?;
        plan.keep(grad);
        Ok((plan.build()?, grad))
    }

    /// Starts a stage: fresh Adam state and the stage's learning rates.
    pub fn reset(&self, gpu: &Gpu, s: &StageSchedule) -> Result<()> {
        let mut lr = vec![s.lr_rotation; 6];
        lr.extend([s.lr_translation; 3]);
        lr.push(s.lr_scale);
        gpu.write(&self.lr, &lr)?;
        gpu.write(&self.moments, &vec![0.0; self.batch * OBJECT_PARAMS * 2])?;
        gpu.write(&self.step, &[0.0])
    }

    /// The loss rows of the last submit's first `steps` steps: [steps][B × SLOTS] (one
    /// readback).
    pub fn read_losses(&self, gpu: &Gpu, steps: usize) -> Result<Vec<Vec<f32>>> {
        let all = gpu.download(&self.curve)?;
        Ok(all
            .chunks(self.batch * SLOTS)
            .take(steps)
            .map(|c| c.to_vec())
            .collect())
    }

    /// The loss rows [B × SLOTS] of the last evaluation (e.g. of [`Self::gradient_plan`]).
    pub fn read_row(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        gpu.download(&self.row)
    }
}

/// The weighted total of a loss row (stage 1 counts the contact term only).
pub fn total(row: &[f32], cfg: &FitConfig, terms: ObjectTerms) -> f64 {
    let w = &cfg.weights;
    match terms {
        ObjectTerms::Contact => (w.stage1_contact * row[0]) as f64,
        ObjectTerms::Full => {
            (w.contact * row[0]
                + w.object_mask * row[1]
                + w.object_centroid * row[2]
                + row[3]
                + row[4]) as f64
        }
    }
}
