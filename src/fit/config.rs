//! EC-fit settings, in two presets:
//!
//! * [`FitConfig::ecfit_epic`] (`ecfit-epic`, the default): published EC-fit's EPIC
//!   configuration (`epic_config` in its `src/config_packs.py`) with its loss definitions
//!   ([`Objective::EcFit`]): 250 / 500 / 500 Adam steps; stage 1 lr 0.04 (rotation) / 0.02
//!   (translation), contact MSE; stage 2 lr 0.01 / 0.005 / 0.005 (linear scale), 8 × contact
//!   MSE + 0.03 × (1 − IoU + 0.03 × centroid distance / H) + 1.0 × (s − 1)² + 0.01 × SDF
//!   collision; stage 3 lr 0.01 for pose and translation, global orientation fixed, 80 ×
//!   contact MSE + 1.0 × collision (× 10 for pan, plate, saucepan, bowl) + 0.5 × MSE(θ, θ₀) +
//!   0.03 × hand (1 − IoU); σ = γ = 1e-4, 100 faces per pixel, rendered at the masks' full
//!   resolution; contacts on MANO vertices (`sparse`).
//! * [`FitConfig::hopgpu_tuned`] (`hopgpu-tuned`): hopgpu's own terms ([`Objective::Hopgpu`],
//!   see `fit`'s module docs) and values chosen on the synthetic benchmark, rendered in a
//!   128-pixel window, contacts on edge midpoints (`dense`).
//!
//! Every value can be changed: JSON with the same field names over a preset, see
//! [`FitConfig::from_json`].

use serde::{Deserialize, Serialize};

use crate::error::{Error, FieldCheck, Result};

/// Which definitions of the loss terms the stages use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Objective {
    /// Published EC-fit's (see the module docs): contact MSE, IoU with the union clamped at 1
    /// and the centroid distance over the frame height, (s − 1)² on a linear scale, the SDF
    /// collision (Σρ)², MSE(θ, θ₀); every stage starts its rotation afresh from EC-fit's 6D
    /// start about the hand's centroid.
    EcFit,
    /// hopgpu's own (see `fit`'s module docs): mean contact distance, soft IoU, centroid in
    /// render pixels, (log s)², mean penetration depth, ‖θ − θ₀‖₂; parameters carried over
    /// from stage to stage.
    Hopgpu,
}

/// Which MANO vertex a contact on the 3106-vertex dense hand pulls.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContactMode {
    /// One MANO vertex per dense vertex, as published EC-fit fits them: the user's
    /// `sparse_dense_mapping.json` when given (`Sample::dense_to_sparse`), else the
    /// nearest-vertex rule of [`crate::hand::dense::DenseHand::dense_to_sparse`].
    Sparse,
    /// The dense vertex itself: an edge midpoint, half of each endpoint.
    Dense,
}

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
    /// Of the object's scale (stage 2 only; log-scale under [`Objective::Hopgpu`]).
    pub lr_scale: f32,
    /// Of the hand's global orientation (stage 3 only; 0 keeps it fixed, as EC-fit does).
    #[serde(default)]
    pub lr_orientation: f32,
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
    /// L_con in stage 1 (EC-fit: 1, the plain MSE).
    #[serde(default = "one")]
    pub stage1_contact: f32,
}

fn one() -> f32 {
    1.0
}

/// Most optimiser steps a stage may be given (the published schedule uses 500).
pub const MAX_STAGE_STEPS: usize = 100_000;

/// Everything EC-fit can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FitConfig {
    /// Definitions of the loss terms.
    pub objective: Objective,
    /// Which MANO vertex a dense-hand contact pulls.
    pub contact_mode: ContactMode,
    /// Render at the masks' own resolution (one render pixel per mask pixel) in a window that
    /// holds every pixel the mask loss can see, so that the loss equals the full frame's; off,
    /// the window's longer side is `render_size` pixels.
    pub full_resolution: bool,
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
    /// [`FitConfig::ecfit_epic`].
    fn default() -> Self {
        FitConfig::ecfit_epic()
    }
}

impl FitConfig {
    /// Published EC-fit's EPIC configuration and loss definitions (module docs).
    pub fn ecfit_epic() -> FitConfig {
        FitConfig {
            objective: Objective::EcFit,
            contact_mode: ContactMode::Sparse,
            full_resolution: true,
            stage1: StageSchedule {
                steps: 250,
                lr_rotation: 0.04,
                lr_translation: 0.02,
                lr_scale: 0.0,
                lr_orientation: 0.0,
            },
            stage2: StageSchedule {
                steps: 500,
                lr_rotation: 0.01,
                lr_translation: 0.005,
                lr_scale: 0.005,
                lr_orientation: 0.0,
            },
            stage3: StageSchedule {
                steps: 500,
                lr_rotation: 0.01,
                lr_translation: 0.01,
                lr_scale: 0.0,
                lr_orientation: 0.0,
            },
            weights: LossWeights {
                stage1_contact: 1.0,
                contact: 8.0,
                object_mask: 0.03,
                // EC-fit: 0.03 × (1 − IoU + 0.03 × distance / H).
                object_centroid: 0.03 * 0.03,
                object_penetration: 0.01,
                scale: 1.0,
                hand_mask: 0.03,
                hand_centroid: 0.0,
                hand_penetration: 1.0,
                hand_regulariser: 0.5,
                hand_contact: 80.0,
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

    /// A preset by name: `ecfit-epic` (the default) or `hopgpu-tuned`.
    pub fn preset(name: &str) -> Result<FitConfig> {
        match name {
            "ecfit-epic" => Ok(FitConfig::ecfit_epic()),
            "hopgpu-tuned" => Ok(FitConfig::hopgpu_tuned()),
            other => Err(Error::Invalid(format!(
                "unknown EC-fit preset `{other}`: the presets are ecfit-epic (published EC-fit, \
                 the default) and hopgpu-tuned"
            ))),
        }
    }
}

impl FitConfig {
    /// hopgpu's own terms and values, tuned on the synthetic benchmark (module docs).
    pub fn hopgpu_tuned() -> FitConfig {
        FitConfig {
            objective: Objective::Hopgpu,
            contact_mode: ContactMode::Dense,
            full_resolution: false,
            stage1: StageSchedule {
                steps: 250,
                lr_rotation: 0.05,
                lr_translation: 0.01,
                lr_scale: 0.0,
                lr_orientation: 0.0,
            },
            stage2: StageSchedule {
                steps: 500,
                lr_rotation: 0.01,
                lr_translation: 0.002,
                lr_scale: 0.005,
                lr_orientation: 0.0,
            },
            stage3: StageSchedule {
                steps: 500,
                lr_rotation: 0.01,
                lr_translation: 0.001,
                lr_scale: 0.0,
                lr_orientation: 0.01,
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
                stage1_contact: 10.0,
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
    /// Reads a JSON object with any subset of the fields; the rest keep the values of the
    /// preset named by its `"preset"` field (default `ecfit-epic`). A `weights` or stage
    /// object, when given, must be whole.
    pub fn from_json(path: &std::path::Path) -> Result<FitConfig> {
        let text = crate::io::read_text(path, crate::io::MAX_JSON_FILE_BYTES)?;
        let bad = |m: String| Error::format(path.display().to_string(), format!("fit config: {m}"));
        let mut v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let obj = v
            .as_object_mut()
            .ok_or_else(|| bad("not a JSON object".into()))?;
        let base = match obj.remove("preset") {
            None => FitConfig::ecfit_epic(),
            Some(serde_json::Value::String(n)) => {
                FitConfig::preset(&n).map_err(|e| bad(e.to_string()))?
            }
            Some(other) => return Err(bad(format!("`preset` must be a name, not {other}"))),
        };
        let mut merged = serde_json::to_value(&base).map_err(|e| bad(e.to_string()))?;
        if let (Some(m), serde_json::Value::Object(o)) = (merged.as_object_mut(), v) {
            for (k, x) in o {
                m.insert(k, x);
            }
        }
        let c: FitConfig = serde_json::from_value(merged).map_err(|e| bad(e.to_string()))?;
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
                ("lr_orientation", s.lr_orientation),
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
            ("stage1_contact", w.stage1_contact),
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
