//! EC-fit on the open sample, in a thread of its own, with progress for the page to poll.
//!
//! The run is what `fit --ecfit DIR --out DIR/fit` does with the same settings: the folder
//! read by `fit::ecfit::load`; on the synthetic stand-in hand (no `--mano`) the WiLoR MANO
//! parameters are dropped and stage 3 is skipped, as `fit` does without `--synthetic-mano`;
//! the results written by `fit::output::write` into `DIR/fit/`.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use hopgpu::fit::{self, FitConfig, HandInit};
use hopgpu::hand::model_or_synthetic;

/// What the page may set (every field optional; defaults are the preset's).
#[derive(Debug, Default)]
pub struct FitRequest {
    /// `ecfit-epic` (default) or `hopgpu-tuned`.
    pub preset: Option<String>,
    /// Initialisations (hypotheses).
    pub inits: Option<usize>,
    /// Steps of stages 1, 2, 3.
    pub steps: Option<[usize; 3]>,
    /// Square render size, pixels.
    pub render_size: Option<usize>,
}

/// The job's state, as `GET /api/fit` reports it.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct FitStatus {
    /// `idle`, `running`, `done` or `failed`.
    pub state: String,
    /// Current stage (1–3).
    pub stage: usize,
    /// Steps done in the stage.
    pub step: usize,
    /// Steps of the stage.
    pub steps: usize,
    /// Steps of all stages.
    pub total_steps: usize,
    /// Steps done over all stages.
    pub done_steps: usize,
    /// Best loss at the last report.
    pub loss: f64,
    /// Seconds since the start.
    pub seconds: f64,
    /// Why it failed.
    pub error: Option<String>,
    /// Where the results are.
    pub out: Option<String>,
    /// Notes: dropped contacts, a skipped stage 3, …
    pub warnings: Vec<String>,
    /// The fitted object, camera frame: rotation (row-major), translation (m), scale.
    pub pose: Option<serde_json::Value>,
}

impl FitStatus {
    /// Nothing run yet.
    pub fn idle() -> FitStatus {
        FitStatus {
            state: "idle".into(),
            ..FitStatus::default()
        }
    }
}

/// The configuration of a request; errors name the field.
pub fn config(req: &FitRequest) -> Result<FitConfig, String> {
    let preset = req.preset.as_deref().unwrap_or("ecfit-epic");
    let mut cfg = FitConfig::preset(preset).map_err(|e| format!("preset: {e}"))?;
    if let Some(n) = req.inits {
        cfg.initialisations = n;
    }
    if let Some([a, b, c]) = req.steps {
        cfg.stage1.steps = a;
        cfg.stage2.steps = b;
        cfg.stage3.steps = c;
    }
    if let Some(r) = req.render_size {
        cfg.render_size = r;
        cfg.full_resolution = false;
    }
    cfg.validate().map_err(|e| e.to_string())?;
    Ok(cfg)
}

fn run(
    dir: &Path,
    mano: Option<&Path>,
    cfg: &FitConfig,
    status: &Arc<Mutex<FitStatus>>,
) -> Result<(PathBuf, fit::FitResult, Vec<String>), String> {
    let f = fit::ecfit::load(dir, None).map_err(|e| e.to_string())?;
    let (mut sample, mut notes) = (f.sample, f.warnings);
    let model = model_or_synthetic(mano, sample.side).map_err(|e| e.to_string())?;
    if model.synthetic {
        if let HandInit::Mesh(m) = &mut sample.hand {
            if m.mano.take().is_some() {
                notes.push(
                    "stage 3 skipped: it refines WiLoR's MANO parameters, which need the real \
                     MANO model (--mano)"
                        .into(),
                );
            }
        }
    }
    let gpu = hopgpu::Gpu::new().map_err(|e| e.to_string())?;
    let start = Instant::now();
    let totals = [cfg.stage1.steps, cfg.stage2.steps, cfg.stage3.steps];
    let r = fit::fit(&gpu, &sample, &model, cfg, &mut |p| {
        if let Ok(mut s) = status.lock() {
            s.stage = p.stage;
            s.step = p.step;
            s.steps = p.steps;
            s.loss = p.loss;
            s.done_steps = totals[..p.stage.saturating_sub(1).min(3)]
                .iter()
                .sum::<usize>()
                + p.step;
            s.seconds = start.elapsed().as_secs_f64();
        }
    })
    .map_err(|e| e.to_string())?;
    let hand_faces = sample
        .hand_faces()
        .map_or_else(|| model.closed_faces(), <[_]>::to_vec);
    let figures = fit::figures::compute(&sample, &r, &hand_faces);
    let out = dir.join("fit");
    fit::output::write(&out, &sample, &r, &hand_faces, &figures).map_err(|e| e.to_string())?;
    notes.extend(r.warnings.iter().cloned());
    if let Some(why) = &r.stage3_skipped {
        notes.push(format!("stage 3 skipped: {why}"));
    }
    Ok((out, r, notes))
}

/// Starts a run on `dir` unless one is running; the thread updates `status`.
pub fn start(
    dir: PathBuf,
    mano: Option<PathBuf>,
    cfg: FitConfig,
    status: Arc<Mutex<FitStatus>>,
) -> Result<(), String> {
    {
        let mut s = status.lock().map_err(|_| "the fit status is poisoned")?;
        if s.state == "running" {
            return Err("EC-fit is already running on this sample".into());
        }
        *s = FitStatus {
            state: "running".into(),
            total_steps: cfg.stage1.steps + cfg.stage2.steps + cfg.stage3.steps,
            ..FitStatus::default()
        };
    }
    std::thread::spawn(move || {
        let started = Instant::now();
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run(&dir, mano.as_deref(), &cfg, &status)
        }));
        if let Ok(mut s) = status.lock() {
            s.seconds = started.elapsed().as_secs_f64();
            match outcome {
                Ok(Ok((out, r, notes))) => {
                    s.state = "done".into();
                    s.done_steps = s.total_steps;
                    s.out = Some(out.display().to_string());
                    s.warnings = notes;
                    s.pose = Some(serde_json::json!({
                        "rotation": r.rotation,
                        "translation": r.translation,
                        "scale": r.scale,
                        "best": r.init_names.get(r.best),
                    }));
                }
                Ok(Err(e)) => {
                    s.state = "failed".into();
                    s.error = Some(e);
                }
                Err(_) => {
                    s.state = "failed".into();
                    s.error = Some("EC-fit stopped on an internal error".into());
                }
            }
        }
    });
    Ok(())
}
