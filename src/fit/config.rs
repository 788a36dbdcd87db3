//! EC-fit settings. Steps follow published EC-fit's EPIC schedule (250 / 500 / 500 Adam steps).
//! Its EPIC configuration file (learning rates, loss weights) is not reachable from this
//! repository; the values below are ours, chosen on the synthetic benchmark, and every one can
//! be changed (JSON with the same field names, see [`FitConfig::from_json`]).

use serde::{Deserialize, Serialize};

use crate::error::{Error, FieldCheck, Result};

/// One stage's optimiser schedule.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageSchedule {
    /// Adam steps of the stage.
    pub steps: usize,
    /// Adam learning rate of rotations (6D entries) and hand pose (radians).
    pub lr_rotation: f32,
    /// Of translations (metres).
    pub lr_translation: f32,
    /// Of the object's log-scale (stage 2 only).
    pub lr_scale: f32,
}

/// Loss weights (each term's definition is in `fit::mod`'s docs).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LossWeights {
    /// L_con, mean contact distance (metres).
    pub contact: f32,
    /// 1 − IoU of the occlusion-aware object mask.
    pub object_mask: f32,
    /// Distance between the rendered and target object-mask centroids (render pixels).
    pub object_centroid: f32,
    /// Object vertices inside the hand, mean of max(ψ, 0) (metres).
    pub object_penetration: f32,
    /// (log scale)² — keeps the degrees-of-scale size unless the masks disagree.
    pub scale: f32,
    /// 1 − IoU of the hand mask (stage 3).
    pub hand_mask: f32,
    /// Distance between the rendered and target hand-mask centroids (render pixels, stage 3).
    pub hand_centroid: f32,
    /// Hand vertices inside the object (stage 3).
    pub hand_penetration: f32,
    /// ‖Θ − Θ₀‖₂ on the 45 hand-pose angles (stage 3).
    pub hand_regulariser: f32,
    /// L_con in stage 3.
    pub hand_contact: f32,
}

/// Most optimiser steps a stage may be given (the published schedule uses 500).
pub const MAX_STAGE_STEPS: usize = 100_000;

/// Everything EC-fit can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// Schedule of stage 1 (contact alignment).
    pub stage1: StageSchedule,
    /// Schedule of stage 2 (image-guided refinement).
    pub stage2: StageSchedule,
    /// Schedule of stage 3 (hand refinement).
    pub stage3: StageSchedule,
    /// Weights of the loss terms.
    pub weights: LossWeights,
    /// Object initialisations fitted at once: the four fixed rotations about x
    /// (−π/2, π/2, 0, π), then the category pose priors, then random rotations.
    pub initialisations: usize,
    /// Seed of the random initial rotations.
    pub seed: u64,
    /// Longer side of the render window in pixels (the window is the masks' bounding box,
    /// grown by `window_margin` of its size on each side).
    pub render_size: usize,
    /// Growth of the masks' bounding box on each side, as a fraction of its size.
    pub window_margin: f32,
    /// PyTorch3D σ and γ in squared NDC units; the blur radius is ln(1/1e-4 − 1)·σ.
    pub sigma: f32,
    /// Nearest faces blended per pixel by the soft silhouette (PyTorch3D's `faces_per_pixel`).
    pub faces_per_pixel: usize,
    /// Optimisation steps recorded per submit (losses are read back once per submit).
    pub steps_per_submit: usize,
    /// Grid pitch (metres) of the signed-distance grids used for penetration.
    pub sdf_pitch: f32,
    /// Adam's (β₁, β₂).
    pub adam_betas: [f32; 2],
    /// Adam's ε.
    pub adam_eps: f32,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            stage1: StageSchedule {
                steps: 250,
                lr_rotation: 0.05,
                lr_translation: 0.01,
                lr_scale: 0.0,
            },
            stage2: StageSchedule {
                steps: 500,
                lr_rotation: 0.01,
                lr_translation: 0.002,
                lr_scale: 0.005,
            },
            stage3: StageSchedule {
                steps: 500,
                lr_rotation: 0.01,
                lr_translation: 0.001,
                lr_scale: 0.0,
            },
            weights: LossWeights {
                contact: 10.0,
                object_mask: 1.0,
                object_centroid: 0.002,
                object_penetration: 10.0,
                scale: 1.0,
                hand_mask: 1.0,
                hand_centroid: 0.002,
                hand_penetration: 10.0,
                hand_regulariser: 0.3,
                hand_contact: 10.0,
            },
            initialisations: 8,
            seed: 0,
            render_size: 128,
            window_margin: 0.15,
            sigma: 1e-4,
            faces_per_pixel: 100,
            steps_per_submit: 25,
            sdf_pitch: 0.005,
            adam_betas: [0.9, 0.999],
            adam_eps: 1e-8,
        }
    }
}

impl FitConfig {
    /// Reads a JSON object with any subset of the fields (the rest keep their defaults).
    pub fn from_json(path: &std::path::Path) -> Result<FitConfig> {
        let text = crate::io::read_text(path, crate::io::MAX_JSON_FILE_BYTES)?;
        let c: FitConfig = serde_json::from_str(&text)
            .map_err(|e| Error::format(path.display().to_string(), format!("fit config: {e}")))?;
        c.validate()
            .map_err(|e| Error::format(path.display().to_string(), e.to_string()))?;
        Ok(c)
    }

    /// Checks every setting, naming each one out of range (all at once), so that a bad
    /// option fails before any GPU work.
    pub fn validate(&self) -> Result<()> {
        let mut c = FieldCheck::new("fit config");
        c.count("initialisations", self.initialisations, 1, 256)
            .count("render_size", self.render_size, 8, 1024)
            .count("steps_per_submit", self.steps_per_submit, 1, 200)
            .count("faces_per_pixel", self.faces_per_pixel, 1, 128)
            .real("sigma", self.sigma as f64, 1e-9, 1.0)
            .real("sdf_pitch", self.sdf_pitch as f64, 5e-4, 0.1)
            .real("window_margin", self.window_margin as f64, 0.0, 2.0)
            .real("adam_eps", self.adam_eps as f64, 1e-30, 1.0);
        for (i, b) in self.adam_betas.iter().enumerate() {
            // β = 1 never forgets the first gradient and divides by 1 − β^t = 0.
            c.real(&format!("adam_betas[{i}]"), *b as f64, 0.0, 0.999_999);
        }
        for (n, s) in [
            ("stage1", &self.stage1),
            ("stage2", &self.stage2),
            ("stage3", &self.stage3),
        ] {
            c.count(&format!("{n}.steps"), s.steps, 0, MAX_STAGE_STEPS);
            for (f, v) in [
                ("lr_rotation", s.lr_rotation),
                ("lr_translation", s.lr_translation),
                ("lr_scale", s.lr_scale),
            ] {
                c.real(&format!("{n}.{f}"), v as f64, 0.0, 10.0);
            }
        }
        let w = &self.weights;
        for (n, v) in [
            ("contact", w.contact),
            ("object_mask", w.object_mask),
            ("object_centroid", w.object_centroid),
            ("object_penetration", w.object_penetration),
            ("scale", w.scale),
            ("hand_mask", w.hand_mask),
            ("hand_centroid", w.hand_centroid),
            ("hand_penetration", w.hand_penetration),
            ("hand_regulariser", w.hand_regulariser),
            ("hand_contact", w.hand_contact),
        ] {
            c.real(&format!("weights.{n}"), v as f64, 0.0, 1e6);
        }
        c.finish()
    }

    /// Blur radius in squared NDC units: ln(1/1e-4 − 1) · σ (EC-fit's setting).
    pub fn blur_radius(&self) -> f32 {
        ((1.0f64 / 1e-4 - 1.0).ln() * self.sigma as f64) as f32
    }
}
