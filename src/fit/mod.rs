//! EC-fit: from an image's masks, a hand initialisation and bijective hand–object contacts to
//! posed hand and object meshes, by optimisation on the GPU (the paper's §3.3 and its
//! supplementary material).
//!
//! * **Stage 1 — contact alignment**: object rotation (6D) and translation of every
//!   initialisation minimise L_con = mean_c ‖h_c − o_c‖.
//! * **Stage 2 — image-guided refinement**: adds the occlusion-aware object mask loss
//!   1 − IoU(Â ∖ M_occ, M ∖ M_occ) (the silhouette minus the hand mask, clamped at 0), the
//!   distance between mask centroids, the penetration of object vertices into the hand
//!   (mean max(ψ_H, 0) through a signed-distance grid of the hand) and a scale term
//!   (log s)², with the log-scale as a parameter. The best initialisation is the one with the
//!   lowest stage-2 loss.
//! * **Stage 3 — hand refinement**: MANO pose, global orientation and translation against the
//!   hand mask, ‖Θ − Θ₀‖₂, the penetration of hand vertices into the object and L_con.
//!
//! These are the terms of [`config::Objective::Hopgpu`] (preset `hopgpu-tuned`); the default
//! preset `ecfit-epic` uses published EC-fit's definitions instead ([`config::Objective::EcFit`]:
//! contact MSE, its IoU and centroid distance over the frame height, the SDF collision (Σρ)²,
//! (s − 1)² on a linear scale, MSE(θ, θ₀), each stage's rotation restarted about the hand's
//! centroid — see [`config`], [`rebase`] and `ARCHITECTURE.md`).
//!
//! Everything runs on the GPU: each submit records `steps_per_submit` steps (forward, backward,
//! Adam) for all initialisations; the losses are read back once per submit, for the curves and
//! the progress report. Masks are compared in a render window around the masks (see
//! [`problem::Window`]); `twin` is the f64 CPU twin of the whole loss and its gradient.

pub mod config;
pub mod dataset;
pub mod ecfit;
pub mod figures;
pub mod hand_stage;
pub mod object_stage;
pub mod output;
pub mod pico;
pub mod plausible;
pub mod problem;
pub mod rebase;
pub mod sample;
pub mod synthetic;
pub mod twin;
pub mod wilor_output;

use std::time::Instant;

use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::hand::{ManoLayer, ManoModel};
use crate::kernels::rigid;
use problem::{LOG_SCALE, OBJECT_PARAMS};

pub use config::FitConfig;
pub use problem::Problem;
pub use sample::{HandInit, HandMesh, ManoParams, Sample};

use object_stage::{ObjectStage, ObjectTerms};

/// A progress report, after each submit.
#[derive(Clone, Debug)]
pub struct Progress {
    /// 1, 2 or 3.
    pub stage: usize,
    /// Steps done so far in this stage.
    pub step: usize,
    /// Steps of this stage.
    pub steps: usize,
    /// The best (lowest) weighted loss over the initialisations at this step.
    pub loss: f64,
}

/// Per-step losses of one stage: `rows[step][hypothesis]` = the stage's loss row.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Curve {
    /// Name of each number of a loss row, in row order.
    pub slots: Vec<&'static str>,
    /// The loss rows, `rows[step][hypothesis][slot]` (unweighted, see the stages' docs).
    pub rows: Vec<Vec<Vec<f32>>>,
    /// Weighted totals, `total[step][hypothesis]`.
    pub total: Vec<Vec<f64>>,
}

/// What EC-fit returns.
#[derive(Clone, Debug)]
pub struct FitResult {
    /// Object parameters [B × 10] before stage 1 (the initialisations), about `origin`.
    pub initial_params: Vec<f32>,
    /// Object parameters [B × 10] after stage 1, about `origin` (see
    /// [`FitResult::posed_template`]).
    pub stage1_params: Vec<f32>,
    /// Object parameters [B × 10] after stage 2, about `origin`.
    pub stage2_params: Vec<f32>,
    /// Index of the chosen initialisation (lowest stage-2 loss).
    pub best: usize,
    /// Name of each initialisation, in hypothesis order ([`Problem::init_names`]).
    pub init_names: Vec<String>,
    /// Rotation of the fitted object, row-major, in its template's frame: camera = scale ·
    /// rotation · template + translation.
    pub rotation: [f32; 9],
    /// Translation of the fitted object's template origin (camera frame, metres).
    pub translation: [f32; 3],
    /// Uniform scale of the fitted object over its template.
    pub scale: f32,
    /// Camera-frame object vertices [V × 3] of the best initialisation, before stage 1.
    pub object_initial: Vec<f32>,
    /// Camera-frame object vertices [V × 3] after stage 1.
    pub object_stage1: Vec<f32>,
    /// Camera-frame object vertices [V × 3] after stage 2 (the final object).
    pub object_final: Vec<f32>,
    /// Hand vertices [778 × 3] (camera frame, metres) before stage 3.
    pub hand_initial: Vec<f32>,
    /// Hand vertices [778 × 3] (camera frame, metres) after stage 3.
    pub hand_final: Vec<f32>,
    /// The refined MANO parameters (None when the hand came as a mesh).
    pub hand_params: Option<ManoParams>,
    /// Why stage 3 did not run, if it did not.
    pub stage3_skipped: Option<String>,
    /// What went wrong without spoiling the result, e.g. an initialisation whose parameters
    /// became NaN (it loses the choice of the best); for the caller to show.
    pub warnings: Vec<String>,
    /// The loss curves of stages 1, 2 and 3.
    pub curves: [Curve; 3],
    /// Wall-clock seconds per stage (including plan building).
    pub seconds: [f64; 3],
    /// The template point the parameters rotate about ([`Problem::origin`]).
    pub origin: [f32; 3],
}

impl FitResult {
    /// Camera-frame positions of template points [N × 3] under one hypothesis's parameters.
    pub fn posed_template(&self, params: &[f32], template: &[f32]) -> Vec<f32> {
        let centred: Vec<f32> = template
            .chunks_exact(3)
            .flat_map(|q| (0..3).map(move |k| q[k] - self.origin[k]))
            .collect();
        posed(params, &centred)
    }
}

/// Object slot names, in loss-row order.
const OBJECT_SLOTS: [&str; 6] = [
    "contact",
    "object_mask_1-iou",
    "object_centroid",
    "penetration_weighted",
    "scale_weighted",
    "unused",
];
const HAND_SLOTS: [&str; 6] = [
    "contact",
    "hand_mask_1-iou",
    "hand_centroid",
    "penetration_weighted",
    "regulariser_mse_weighted",
    "regulariser_norm_weighted",
];

/// Camera-frame vertices of one hypothesis's parameters (CPU, f64 twin of `rigid`).
pub fn posed(params: &[f32], points: &[f32]) -> Vec<f32> {
    let p: [f64; OBJECT_PARAMS] = std::array::from_fn(|i| params[i] as f64);
    let pts: Vec<f64> = points.iter().map(|&x| x as f64).collect();
    rigid::cpu::rigid_forward(&p, &pts, rigid::Scale::Log)
        .iter()
        .map(|&x| x as f32)
        .collect()
}

/// Runs `steps` optimisation steps in submits of `k` (`plan_for(n)` records n steps), reading
/// the loss rows back once per submit (`read(n)`: per step, one row per hypothesis) into a
/// curve, and reporting progress.
#[allow(clippy::too_many_arguments)]
fn optimise(
    gpu: &Gpu,
    stage: usize,
    steps: usize,
    k: usize,
    slots: &[&'static str],
    plan_for: &dyn Fn(usize) -> Result<crate::gpu::Plan>,
    read: &dyn Fn(usize) -> Result<Vec<Vec<Vec<f32>>>>,
    total: &dyn Fn(&[f32]) -> f64,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Curve> {
    let full = plan_for(k)?;
    let tail = match steps % k {
        0 => None,
        rest => Some(plan_for(rest)?),
    };
    let mut curve = Curve {
        slots: slots.to_vec(),
        ..Curve::default()
    };
    let mut done = 0;
    while done < steps {
        let n = (steps - done).min(k);
        match (&tail, n == k) {
            (Some(t), false) => t.run(gpu)?,
            _ => full.run(gpu)?,
        }
        for per in read(n)? {
            curve.total.push(per.iter().map(|r| total(r)).collect());
            curve.rows.push(per);
        }
        done += n;
        let loss = curve
            .total
            .last()
            .map(|t| t.iter().copied().fold(f64::INFINITY, f64::min))
            .unwrap_or(f64::NAN);
        progress(&Progress {
            stage,
            step: done,
            steps,
            loss,
        });
    }
    Ok(curve)
}

fn run_object_stage(
    gpu: &Gpu,
    stage: &ObjectStage,
    cfg: &FitConfig,
    terms: ObjectTerms,
    number: usize,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Curve> {
    let sched = if number == 1 {
        &cfg.stage1
    } else {
        &cfg.stage2
    };
    stage.reset(gpu, sched)?;
    let read = |n| -> Result<Vec<Vec<Vec<f32>>>> {
        Ok(stage
            .read_losses(gpu, n)?
            .iter()
            .map(|rows| {
                rows.chunks(object_stage::SLOTS)
                    .map(|r| r.to_vec())
                    .collect()
            })
            .collect())
    };
    optimise(
        gpu,
        number,
        sched.steps,
        cfg.steps_per_submit,
        &OBJECT_SLOTS,
        &|n| stage.step_plan(gpu, cfg, terms, n),
        &read,
        &|r| object_stage::total(r, cfg, terms),
        progress,
    )
}

/// Runs the three stages on `sample`. `model` is the MANO model the hand initialisation refers
/// to; `progress` is called after every submit.
pub fn fit(
    gpu: &Gpu,
    sample: &Sample,
    model: &ManoModel,
    cfg: &FitConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<FitResult> {
    let t0 = Instant::now();
    let mut problem = Problem::new(sample, model, cfg)?;
    let mut stage = ObjectStage::new(gpu, &problem, cfg)?;
    let (centre, origin) = (problem.hand_centroid, problem.origin);
    let c1 = run_object_stage(gpu, &stage, cfg, ObjectTerms::Contact, 1, progress)?;
    let poses1 = stage.poses(gpu, &problem.init_poses, centre, origin)?;
    let stage1_params = params_of(&poses1, origin);
    let mut warnings = Vec::new();
    if cfg.full_resolution {
        // The render window of stage 2 holds where stage 1 left every hypothesis.
        let boxes = problem.boxes(&sample.camera, &poses1);
        problem.set_window(sample, cfg, &boxes)?;
        stage = ObjectStage::new(gpu, &problem, cfg)?;
        if cfg.objective == config::Objective::Hopgpu {
            gpu.write(&stage.params, &stage1_params)?;
        }
    }
    if cfg.objective == config::Objective::EcFit {
        stage.rebase(gpu, &poses1, centre)?;
    }
    let t1 = Instant::now();
    let c2 = run_object_stage(gpu, &stage, cfg, ObjectTerms::Full, 2, progress)?;
    let poses2 = stage.poses(gpu, &poses1, centre, origin)?;
    let stage2_params = params_of(&poses2, origin);
    if cfg.full_resolution {
        let boxes = problem.boxes(&sample.camera, &poses2);
        let [w, h] = problem.frame_size;
        for (b, bx) in boxes.iter().enumerate().skip(1) {
            if bx.iter().all(|v| v.is_finite()) && !problem.window.holds(*bx, w, h) {
                warnings.push(format!(
                    "initialisation {} ({}) ended stage 2 partly outside the render window: its \
                     mask loss there saw less than the whole frame",
                    b - 1,
                    problem.init_names[b - 1]
                ));
            }
        }
    }
    let last = c2.total.last().cloned().unwrap_or_default();
    let best = (0..stage.batch)
        .min_by(|&a, &b| {
            // A NaN loss (of either sign) never wins.
            let loss = |h: usize| {
                last.get(h)
                    .copied()
                    .filter(|l| !l.is_nan())
                    .unwrap_or(f64::INFINITY)
            };
            loss(a).total_cmp(&loss(b))
        })
        .unwrap_or(0);
    let t2 = Instant::now();
    let pick = |p: &[f32]| p[best * OBJECT_PARAMS..(best + 1) * OBJECT_PARAMS].to_vec();
    let best_params = pick(&stage2_params);
    let object_final = posed(&best_params, &problem.object_vertices);
    let object_contacts = posed(&best_params, &problem.object_contacts);
    let stage3_init = match &sample.hand {
        HandInit::Mano(init) => Ok(init),
        HandInit::Mesh(HandMesh {
            mano: Some(init), ..
        }) => Ok(init),
        HandInit::Mesh(_) => Err(
            "the hand was given as a mesh without MANO parameters; stage 3 optimises MANO \
             parameters"
                .to_string(),
        ),
    };
    let (hand_final, hand_params, stage3_skipped, c3) = match stage3_init {
        Ok(init) if cfg.stage3.steps > 0 => {
            let layer = ManoLayer::new(gpu, model)?;
            let hs = hand_stage::HandStage::new(
                gpu,
                &problem,
                cfg,
                init,
                &object_final,
                &object_contacts,
                &sample.object.category,
            )?;
            let c3 = run_hand_stage(gpu, &hs, &layer, cfg, progress)?;
            let params = hs.params(gpu)?;
            let verts = problem::initial_hand(model, &HandInit::Mano(params.clone()));
            (verts, Some(params), None, c3)
        }
        Ok(_) => (
            problem.hand_vertices.clone(),
            None,
            Some("stage3.steps is 0".to_string()),
            Curve::default(),
        ),
        Err(why) => (
            problem.hand_vertices.clone(),
            None,
            Some(why),
            Curve::default(),
        ),
    };
    let t3 = Instant::now();
    warnings.extend(diverged(
        &[(1, &stage1_params), (2, &stage2_params)],
        best,
        &problem.init_names,
    )?);
    if let Some(i) = hand_final.iter().position(|x| !x.is_finite()) {
        return Err(Error::Invalid(format!(
            "EC-fit stage 3 produced a non-finite hand (vertex {}): lower stage3's learning \
             rates or check the hand initialisation",
            i / 3
        )));
    }
    let d6: [f64; 6] = std::array::from_fn(|i| best_params[i] as f64);
    let r = crate::kernels::rotations::cpu::rot6d_to_matrix(d6).map(|x| x as f32);
    let scale = best_params[LOG_SCALE].exp();
    // camera = s R (p − origin) + t′ = s R p + (t′ − s R origin).
    let c = problem.origin;
    let translation: [f32; 3] = std::array::from_fn(|i| {
        best_params[6 + i] - scale * (0..3).map(|k| r[i * 3 + k] * c[k]).sum::<f32>()
    });
    Ok(FitResult {
        initial_params: problem.init_params.clone(),
        object_initial: posed(&pick(&problem.init_params), &problem.object_vertices),
        object_stage1: posed(&pick(&stage1_params), &problem.object_vertices),
        stage1_params,
        stage2_params,
        best,
        init_names: problem.init_names.clone(),
        rotation: r,
        translation,
        scale,
        origin: problem.origin,
        object_final,
        hand_initial: problem.hand_vertices.clone(),
        hand_final,
        hand_params,
        stage3_skipped,
        curves: [c1, c2, c3],
        warnings,
        seconds: [
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64(),
            (t3 - t2).as_secs_f64(),
        ],
    })
}

/// Kernel `rigid`'s parameters [B × 10] (log-scale) of each pose about `origin`: the one
/// convention of [`FitResult`]'s parameters, whichever objective fitted them.
fn params_of(poses: &[problem::Similarity], origin: [f32; 3]) -> Vec<f32> {
    poses.iter().flat_map(|p| p.to_params(origin)).collect()
}

/// Warnings for initialisations whose parameters stopped being finite in a stage, or an error
/// when the chosen one (`best`) did: nothing non-finite is ever returned as a fit.
fn diverged(stages: &[(usize, &[f32])], best: usize, names: &[String]) -> Result<Vec<String>> {
    let mut warnings = Vec::new();
    for &(stage, params) in stages {
        for (h, p) in params.chunks_exact(OBJECT_PARAMS).enumerate() {
            if p.iter().all(|x| x.is_finite()) {
                continue;
            }
            let name = names.get(h).map_or("?", String::as_str);
            if h == best {
                return Err(Error::Invalid(format!(
                    "EC-fit stage {stage} made the parameters of the chosen initialisation {h} \
                     ({name}) non-finite: lower the stage's learning rates or check the sample"
                )));
            }
            warnings.push(format!(
                "initialisation {h} ({name}) diverged in stage {stage} (non-finite parameters)"
            ));
        }
    }
    Ok(warnings)
}

fn run_hand_stage(
    gpu: &Gpu,
    hs: &hand_stage::HandStage,
    layer: &ManoLayer,
    cfg: &FitConfig,
    progress: &mut dyn FnMut(&Progress),
) -> Result<Curve> {
    hs.reset(gpu, &cfg.stage3)?;
    let read = |n| -> Result<Vec<Vec<Vec<f32>>>> {
        Ok(hs
            .read_losses(gpu, n)?
            .into_iter()
            .map(|r| vec![r])
            .collect())
    };
    optimise(
        gpu,
        3,
        cfg.stage3.steps,
        cfg.steps_per_submit,
        &HAND_SLOTS,
        &|n| hs.step_plan(gpu, layer, cfg, n),
        &read,
        &|r| hand_stage::total(r, cfg),
        progress,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_diverged_initialisation_is_a_warning_and_a_diverged_choice_an_error() {
        let names: Vec<String> = ["x −90°", "x 90°"].iter().map(|s| s.to_string()).collect();
        let mut p = vec![0.5f32; 2 * OBJECT_PARAMS];
        assert!(diverged(&[(1, &p)], 0, &names).unwrap().is_empty());
        p[OBJECT_PARAMS + 3] = f32::NAN;
        let w = diverged(&[(2, &p)], 0, &names).unwrap();
        assert_eq!(w.len(), 1);
        assert!(
            w[0].contains("initialisation 1 (x 90°) diverged in stage 2"),
            "{w:?}"
        );
        let e = diverged(&[(1, &p), (2, &p)], 1, &names)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("stage 1") && e.contains("initialisation 1"),
            "{e}"
        );
    }
}
