//! Stage 3 on the GPU: the hand's MANO pose, global orientation and translation against the
//! hand mask, the contacts (object fixed), penetration of hand vertices into the object, and
//! a regulariser on the 45 pose angles; Adam, `steps_per_submit` steps per submit.
//!
//! Loss row ([`SLOTS`] numbers): 0 L_con · 1 1 − IoU(hand) · 2 centroid · 3 w·penetration ·
//! 4 w·MSE(Θ, Θ₀) · 5 w·‖Θ − Θ₀‖₂. Under [`Objective::Hopgpu`]: mean contact distance, the
//! hand mask less what hides the hand, mean penetration depth, ‖Θ − Θ₀‖₂ (slot 4 is 0). Under
//! [`Objective::EcFit`] (published EC-fit's `phase3_hand.py`): contact MSE, the whole hand
//! mask with EC-fit's IoU, the SDF collision (Σρ)² against the object's grid (box × 1.01;
//! its weight × 10 for pans, plates, saucepans and bowls), MSE(Θ, Θ₀) (slot 5 is 0).

use super::config::{FitConfig, Objective, StageSchedule};
use super::object_stage::build_grid;
use super::problem::Problem;
use super::sample::ManoParams;
use crate::error::Result;
use crate::gpu::{Gpu, Plan, PlanBuilder, Tensor, Value};
use crate::hand::{HandPose, ManoInputs, ManoLayer};
use crate::kernels::contact::{self, CsrTensors};
use crate::kernels::layout::{self, CopyDesc};
use crate::kernels::{
    collision, elementwise, mask_loss, optim, prior, sdf, sdf_grid, soft, soft_grad,
};
use crate::object::Category;

/// Numbers in a loss row.
pub const SLOTS: usize = 6;

/// The device tensors of stage 3 (one hand).
pub struct HandStage {
    /// Global orientation [1, 3], axis-angle (radians), being optimised.
    pub orient: Tensor,
    /// Hand pose [1, 45], axis-angle (radians), being optimised.
    pub pose: Tensor,
    /// Translation [1, 3] (camera frame, metres), being optimised.
    pub transl: Tensor,
    betas: Tensor,
    flat_hand_mean: bool,
    moments: [Tensor; 3],
    lr: [Tensor; 3],
    step: Tensor,
    /// The current step's loss row [1, SLOTS] and a submit's [steps_per_submit, 1, SLOTS].
    row: Tensor,
    curve: Tensor,
    object_contacts: Tensor,
    object_grid: Tensor,
    surface: ObjectSurface,
    mask_form: mask_loss::MaskLossForm,
    contact_form: contact::ContactForm,
    faces: Tensor,
    csr_start: Tensor,
    corners: Tensor,
    target: Tensor,
    no_hand: Tensor,
    occluder: Tensor,
    reference: Tensor,
    quad: Tensor,
    norm: Tensor,
    map: CsrTensors,
    map_t: CsrTensors,
    soft: soft::SoftParams,
}

/// The grid the hand's vertices are pushed out of the object with.
enum ObjectSurface {
    /// hopgpu: signed distances at `sdf_pitch`, mean penetration depth.
    Penetration(sdf_grid::GridSpec),
    /// EC-fit: its 32³ collision grid over the object's box × 1.01, and the term's weight.
    Collision(collision::CollisionGrid, f32),
}

/// EC-fit's margin of the object's collision box in stage 3 (`forward_upd_human(…, 0.01)`).
pub const ECFIT_OBJECT_BOX_SCALE: f32 = 0.01;

/// The categories whose stage-3 collision weight EC-fit multiplies by 10.
pub const ECFIT_HEAVY_COLLISION: [&str; 4] = ["pan", "plate", "saucepan", "bowl"];

impl HandStage {
    /// `object_vertices` [V × 3] and `object_contacts` [C × 3] are the fitted object's, in
    /// the camera frame; `category` is the object's.
    pub fn new(
        gpu: &Gpu,
        p: &Problem,
        cfg: &FitConfig,
        init: &ManoParams,
        object_vertices: &[f32],
        object_contacts: &[f32],
        category: &Category,
    ) -> Result<HandStage> {
        let (w, h) = (p.window.width, p.window.height);
        let nc = object_contacts.len() / 3;
        let nv = crate::hand::model::NUM_VERTS;
        let faces = &p.silhouette_hand_faces;
        let (start, corners) = soft::vertex_corners(faces, nv);
        let ecfit = cfg.objective == Objective::EcFit;
        let (surface, object_grid) = if ecfit {
            let spec = collision::CollisionGrid::new(object_vertices, ECFIT_OBJECT_BOX_SCALE)?;
            let grid = collision::build(gpu, &spec, object_vertices, &p.object_faces, "object")?;
            let heavy = ECFIT_HEAVY_COLLISION.contains(&category.name());
            let w = cfg.weights.hand_penetration * if heavy { 10.0 } else { 1.0 };
            (ObjectSurface::Collision(spec, w), grid)
        } else {
            let (spec, grid) = build_grid(
                gpu,
                object_vertices,
                &p.object_faces,
                cfg.sdf_pitch,
                "object",
            )?;
            (ObjectSurface::Penetration(spec), grid)
        };
        let (mask_form, contact_form) = if ecfit {
            (p.ecfit_mask_form(), contact::ContactForm::MeanSquared)
        } else {
            (
                mask_loss::MaskLossForm::Hopgpu,
                contact::ContactForm::MeanDistance,
            )
        };
        // EC-fit compares the whole hand mask with the silhouette (nothing hides the hand);
        // its regulariser is the mean of the 45 squared differences.
        let occluder = if ecfit {
            vec![0.0; w * h]
        } else {
            p.hand_occluder.clone()
        };
        let w_reg = cfg.weights.hand_regulariser;
        let (quad, norm) = if ecfit {
            ([w_reg / 45.0; 45], [0.0; 45])
        } else {
            ([0.0; 45], [w_reg.powi(2); 45])
        };
        let zeros = |n: &str, s: &[usize]| gpu.zeros(n, s);
        Ok(HandStage {
            orient: gpu.upload("hand.global_orient", &[1, 3], &init.global_orient)?,
            pose: gpu.upload("hand.hand_pose", &[1, 45], &init.hand_pose)?,
            transl: gpu.upload("hand.transl", &[1, 3], &init.transl)?,
            betas: gpu.upload("hand.betas", &[1, 10], &init.betas)?,
            flat_hand_mean: init.flat_hand_mean,
            moments: [
                zeros("hand.adam_orient", &[1, 3, 2])?,
                zeros("hand.adam_pose", &[1, 45, 2])?,
                zeros("hand.adam_transl", &[1, 3, 2])?,
            ],
            lr: [
                zeros("hand.lr_orient", &[3])?,
                zeros("hand.lr_pose", &[45])?,
                zeros("hand.lr_transl", &[3])?,
            ],
            step: zeros("hand.adam_step", &[1])?,
            row: zeros("hand.losses", &[1, SLOTS])?,
            curve: zeros("hand.loss_curve", &[cfg.steps_per_submit, 1, SLOTS])?,
            object_contacts: gpu.upload("object.contacts_fitted", &[1, nc, 3], object_contacts)?,
            object_grid,
            surface,
            mask_form,
            contact_form,
            faces: gpu.upload(
                "hand.faces",
                &[faces.len(), 3],
                &sdf::face_words(faces, nv)?,
            )?,
            csr_start: gpu.upload("hand.corner_starts", &[start.len()], &start)?,
            corners: gpu.upload("hand.corners", &[corners.len()], &corners)?,
            target: gpu.upload("mask.hand", &[h, w], &p.hand_target)?,
            no_hand: zeros("mask.none", &[h, w])?,
            occluder: gpu.upload("mask.hand_occluder", &[h, w], &occluder)?,
            reference: gpu.upload("hand.pose_init", &[45], &init.hand_pose)?,
            quad: gpu.upload("prior.quad", &[45], &quad)?,
            norm: gpu.upload("prior.norm", &[45], &norm)?,
            map: p.contact_map.upload(gpu, "hand.contact_map")?,
            map_t: p
                .contact_map
                .transpose()
                .upload(gpu, "hand.contact_map_t")?,
            soft: p.soft.kernel_params(),
        })
    }

    fn record_terms(
        &self,
        plan: &mut PlanBuilder,
        layer: &ManoLayer,
        cfg: &FitConfig,
        x: &Params,
        losses: Value,
    ) -> Result<[Value; 3]> {
        let wt = &cfg.weights;
        let inputs = ManoInputs {
            betas: plan.external(&self.betas),
            global_orient: x.orient,
            hand_pose: x.pose,
            transl: x.transl,
        };
        let out = layer.forward(plan, HandPose::AxisAngle, self.flat_hand_mean, 1, &inputs)?;
        let nv = crate::hand::model::NUM_VERTS;
        let s = &self.soft;
        let (faces, start, corners) = (
            plan.external(&self.faces),
            plan.external(&self.csr_start),
            plan.external(&self.corners),
        );
        let alpha = plan.temp("hand.silhouette", &[1, s.height, s.width])?;
        let fwd = soft::soft_silhouette_batch(plan, s, 1, out.vertices, faces, alpha)?;
        let g_alpha = plan.temp("∂L/∂hand_silhouette", &[1, s.height, s.width])?;
        let masks = mask_loss::Masks {
            target: plan.external(&self.target),
            hand: plan.external(&self.no_hand),
            occluder: plan.external(&self.occluder),
        };
        mask_loss::mask_loss_batch(
            plan,
            mask_loss::MaskShape {
                batch: 1,
                width: s.width,
                height: s.height,
            },
            mask_loss::MaskWeights {
                iou: wt.hand_mask,
                centroid: wt.hand_centroid,
            },
            self.mask_form,
            alpha,
            masks,
            g_alpha,
            losses,
            (SLOTS, 1),
        )?;
        let g_sil = plan.temp("∂L/∂hand_vertices (silhouette)", &[1, nv, 3])?;
        soft_grad::soft_backward_batch(plan, &fwd, start, corners, g_alpha, g_sil)?;
        let nc = self.map.rows;
        let hc = plan.temp("hand.contact_points", &[1, nc, 3])?;
        contact::sparse_gather(plan, 1, &self.map, out.vertices, hc)?;
        let oc = plan.external(&self.object_contacts);
        let g_oc = plan.temp("∂L/∂object_contacts (unused)", &[1, nc, 3])?;
        let g_hc = plan.temp("∂L/∂hand_contacts", &[1, nc, 3])?;
        contact::contact_loss(
            plan,
            1,
            wt.hand_contact,
            self.contact_form,
            hc,
            oc,
            g_oc,
            g_hc,
            losses,
            (SLOTS, 0),
        )?;
        let g_con = plan.temp("∂L/∂hand_vertices (contact)", &[1, nv, 3])?;
        contact::sparse_gather(plan, 1, &self.map_t, g_hc, g_con)?;
        let g_pen = plan.temp("∂L/∂hand_vertices (penetration)", &[1, nv, 3])?;
        let grid = plan.external(&self.object_grid);
        match &self.surface {
            ObjectSurface::Penetration(spec) => sdf_grid::penetration(
                plan,
                spec,
                1,
                grid,
                out.vertices,
                wt.hand_penetration,
                g_pen,
                losses,
                SLOTS,
                3,
            )?,
            ObjectSurface::Collision(spec, w) => collision::collision(
                plan,
                spec,
                1,
                grid,
                out.vertices,
                *w,
                g_pen,
                losses,
                SLOTS,
                3,
            )?,
        }
        let g_a = plan.temp("∂L/∂hand_vertices (partial)", &[1, nv, 3])?;
        elementwise::add(plan, g_sil, g_con, g_a)?;
        let g_v = plan.temp("∂L/∂hand_vertices", &[1, nv, 3])?;
        elementwise::add(plan, g_a, g_pen, g_v)?;
        let g = layer.backward(plan, 1, &out, g_v, None)?;
        let pr = prior::Prior {
            reference: plan.external(&self.reference),
            quad: plan.external(&self.quad),
            norm: plan.external(&self.norm),
        };
        // hopgpu: norm weights w², so slot 5 is w·‖Θ − Θ₀‖₂ and slot 4 (quad) is 0; EC-fit:
        // quad weights w/45, so slot 4 is w·MSE(Θ, Θ₀) and slot 5 is 0.
        prior::param_prior(plan, 1, x.pose, &pr, g.hand_pose, losses, (SLOTS, 4))?;
        Ok([g.global_orient, g.hand_pose, g.transl])
    }

    /// A plan of `steps` optimisation steps.
    pub fn step_plan(
        &self,
        gpu: &Gpu,
        layer: &ManoLayer,
        cfg: &FitConfig,
        steps: usize,
    ) -> Result<Plan> {
        let mut plan = PlanBuilder::new(gpu);
        let x = Params::new(&mut plan, self);
        let step = plan.external(&self.step);
        let moments: Vec<Value> = self.moments.iter().map(|m| plan.external(m)).collect();
        let lr: Vec<Value> = self.lr.iter().map(|m| plan.external(m)).collect();
        let [b1, b2] = cfg.adam_betas;
        let (row, curve) = (plan.external(&self.row), plan.external(&self.curve));
        for k in 0..steps.min(cfg.steps_per_submit) {
            let grads = self.record_terms(&mut plan, layer, cfg, &x, row)?;
            let mut copy = CopyDesc::flat(SLOTS);
            copy.to.off = k * SLOTS;
            layout::copy2d(&mut plan, &copy, row, curve)?;
            for (k, (p, g)) in [x.orient, x.pose, x.transl]
                .into_iter()
                .zip(grads)
                .enumerate()
            {
                optim::adam(
                    &mut plan,
                    1,
                    b1,
                    b2,
                    cfg.adam_eps,
                    p,
                    g,
                    lr[k],
                    moments[k],
                    step,
                )?;
            }
            optim::adam_tick(&mut plan, step)?;
        }
        plan.build()
    }

    /// Losses and gradients once, without a step: the plan and (orient, pose, transl) grads.
    pub fn gradient_plan(
        &self,
        gpu: &Gpu,
        layer: &ManoLayer,
        cfg: &FitConfig,
    ) -> Result<(Plan, [Value; 3])> {
        let mut plan = PlanBuilder::new(gpu);
        let x = Params::new(&mut plan, self);
        let row = plan.external(&self.row);
        let g = self.record_terms(&mut plan, layer, cfg, &x, row)?;
        for v in g {
            plan.keep(v);
        }
        Ok((plan.build()?, g))
    }

    /// Fresh Adam state and the stage's learning rates.
    pub fn reset(&self, gpu: &Gpu, s: &StageSchedule) -> Result<()> {
        gpu.write(&self.lr[0], &[s.lr_orientation; 3])?;
        gpu.write(&self.lr[1], &[s.lr_rotation; 45])?;
        gpu.write(&self.lr[2], &[s.lr_translation; 3])?;
        for (m, n) in self.moments.iter().zip([6, 90, 6]) {
            gpu.write(m, &vec![0.0; n])?;
        }
        gpu.write(&self.step, &[0.0])
    }

    /// Loss rows of the last submit's first `steps` steps (one readback).
    pub fn read_losses(&self, gpu: &Gpu, steps: usize) -> Result<Vec<Vec<f32>>> {
        let all = gpu.download(&self.curve)?;
        Ok(all.chunks(SLOTS).take(steps).map(|c| c.to_vec()).collect())
    }

    /// The loss row of the last evaluation (e.g. of [`Self::gradient_plan`]).
    pub fn read_row(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        gpu.download(&self.row)
    }

    /// The current parameters.
    pub fn params(&self, gpu: &Gpu) -> Result<ManoParams> {
        Ok(ManoParams {
            global_orient: gpu.download(&self.orient)?,
            hand_pose: gpu.download(&self.pose)?,
            betas: gpu.download(&self.betas)?,
            transl: gpu.download(&self.transl)?,
            flat_hand_mean: self.flat_hand_mean,
        })
    }
}

struct Params {
    orient: Value,
    pose: Value,
    transl: Value,
}

impl Params {
    fn new(plan: &mut PlanBuilder, s: &HandStage) -> Params {
        Params {
            orient: plan.external(&s.orient),
            pose: plan.external(&s.pose),
            transl: plan.external(&s.transl),
        }
    }
}

/// The weighted total of a stage-3 loss row.
pub fn total(row: &[f32], cfg: &FitConfig) -> f64 {
    let w = &cfg.weights;
    (w.hand_contact * row[0]
        + w.hand_mask * row[1]
        + w.hand_centroid * row[2]
        + row[3]
        + row[4]
        + row[5]) as f64
}
