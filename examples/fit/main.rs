//! `fit`: EC-fit on one sample — posed hand and object meshes from masks, a hand
//! initialisation and bijective contacts, optimised on the GPU. With no arguments it makes a
//! synthetic sample (synthetic hand, procedural mug) and fits it.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::fit::config::ContactMode;
use hopgpu::fit::dataset::{self, Dataset};
use hopgpu::fit::synthetic::{self, SyntheticOptions};
use hopgpu::fit::{self, FitConfig, HandInit, Progress, Sample};
use hopgpu::hand::{model_or_synthetic, ManoModel, Side};
use hopgpu::object::Category;
use hopgpu::Gpu;

const USAGE: &str = "\
usage: fit [--sample DIR | --ecfit DIR | --dataset DIR | --manifest FILE] [--out DIR]
           [--preset ecfit-epic|hopgpu-tuned] [--config FILE.json] [--mano FILE|DIR]
           [--synthetic-mano] [--sparse-dense-map FILE] [--contacts sparse|dense]
           [--inits N] [--steps S1,S2,S3] [--render-size PX] [--seed N]
           [--category NAME] [--noise] [--write-sample DIR] [--shard I/N] [--rerun]
       fit --merge-summaries --out DIR

Fits EC-fit samples in three stages on the GPU — contact alignment, image-guided refinement,
hand refinement — with N object initialisations at once, and writes OUT/params.json (with
the figures: occlusion-aware object IoU per stage and initialisation, hand IoU),
OUT/curves.json, OUT/{hand,object}.obj, OUT/{hand_initial,object_initial,object_stage1}.obj,
OUT/overlay_{before,after}.png and OUT/comparison.png (image | before | after).

Inputs:
  --sample DIR     hopgpu's format (DIR/sample.json, see src/fit/sample.rs)
  --ecfit DIR      a published EC-fit input folder as it is (see src/fit/ecfit.rs):
                   frame, masks, {side}_hand_posed_mesh.ply, wilor_output.pkl, object.obj,
                   corresponding_contacts.json; side and category from the folder name
  --dataset DIR    every sample folder under DIR (either format), results in OUT/<name>/,
                   resumable (done samples are skipped; --rerun redoes them), a failed
                   sample is logged and skipped, OUT/summary.{json,csv} hold every figure
  --manifest FILE  the same for the folders listed in FILE (one per line, # comments)
  --shard I/N      only samples k with k mod N = I (0-based), for job arrays:
                   --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT; each shard
                   writes OUT/summary.I-of-N.{json,csv}; --merge-summaries --out OUT
                   merges them into OUT/summary.{json,csv}
  none             a synthetic sample (the synthetic stand-in hand grasping a procedural
                   --category object, default mug; --noise perturbs the hand initialisation
                   by 10-20 mm and 10 degrees), with errors against its ground truth;
                   --write-sample DIR saves it in hopgpu's format

Settings: --preset ecfit-epic (published EC-fit's EPIC configuration and loss definitions,
the default) or hopgpu-tuned; --config FILE.json overrides any field (src/fit/config.rs).
--contacts sparse (EC-fit: each dense-hand contact pulls one MANO vertex; the table from
--sparse-dense-map FILE, EC-fit's sparse_dense_mapping.json, else a nearest-vertex rule) or
dense (edge midpoints).
--mano: the MANO model (MANO_RIGHT.pkl / MANO_LEFT.pkl as downloaded, a .safetensors, or the
folder holding them). Without it the synthetic stand-in is used, whose pose space is not
MANO's: MANO parameters from a file are then refused (they land ~10 cm off) and stage 3 of a
WiLoR hand is skipped, unless --synthetic-mano asks for them anyway. Default OUT: out/fit";

/// Where the samples come from.
#[derive(Clone, Debug)]
enum Input {
    Synthetic,
    Sample(PathBuf),
    Ecfit(PathBuf),
    Dataset(PathBuf),
    Manifest(PathBuf),
    /// Merge the shard summaries under --out.
    Merge,
}

struct Args {
    input: Input,
    out: PathBuf,
    preset: String,
    config: Option<PathBuf>,
    mano: Option<PathBuf>,
    synthetic_mano: bool,
    sparse_dense_map: Option<PathBuf>,
    contacts: Option<ContactMode>,
    inits: Option<usize>,
    steps: Option<[usize; 3]>,
    render_size: Option<usize>,
    seed: u64,
    category: Option<Category>,
    noise: bool,
    write_sample: Option<PathBuf>,
    shard: Option<String>,
    rerun: bool,
}

fn parse() -> Result<Option<Args>, String> {
    let mut a = Args {
        input: Input::Synthetic,
        out: PathBuf::from("out/fit"),
        preset: "ecfit-epic".into(),
        config: None,
        mano: None,
        synthetic_mano: false,
        sparse_dense_map: None,
        contacts: None,
        inits: None,
        steps: None,
        render_size: None,
        seed: 1,
        category: None,
        noise: false,
        write_sample: None,
        shard: None,
        rerun: false,
    };
    let mut inputs = 0;
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        let num = |s: String, name: &str| {
            s.parse::<usize>()
                .map_err(|_| format!("{name} needs a whole number, not `{s}`"))
        };
        match arg.as_str() {
            "--help" | "-h" => return Ok(None),
            "--sample" | "--ecfit" | "--dataset" | "--manifest" => {
                let p = PathBuf::from(value(&arg)?);
                inputs += 1;
                a.input = match arg.as_str() {
                    "--sample" => Input::Sample(p),
                    "--ecfit" => Input::Ecfit(p),
                    "--dataset" => Input::Dataset(p),
                    _ => Input::Manifest(p),
                };
            }
            "--out" => a.out = PathBuf::from(value("--out")?),
            "--merge-summaries" => {
                inputs += 1;
                a.input = Input::Merge;
            }
            "--preset" => a.preset = value("--preset")?,
            "--config" => a.config = Some(PathBuf::from(value("--config")?)),
            "--mano" => a.mano = Some(PathBuf::from(value("--mano")?)),
            "--synthetic-mano" => a.synthetic_mano = true,
            "--sparse-dense-map" => {
                a.sparse_dense_map = Some(PathBuf::from(value("--sparse-dense-map")?))
            }
            "--contacts" => {
                a.contacts = Some(match value("--contacts")?.as_str() {
                    "sparse" => ContactMode::Sparse,
                    "dense" => ContactMode::Dense,
                    o => return Err(format!("--contacts takes sparse or dense, not `{o}`")),
                })
            }
            "--write-sample" => a.write_sample = Some(PathBuf::from(value("--write-sample")?)),
            "--inits" => a.inits = Some(num(value("--inits")?, "--inits")?),
            "--render-size" => a.render_size = Some(num(value("--render-size")?, "--render-size")?),
            "--seed" => a.seed = num(value("--seed")?, "--seed")? as u64,
            "--noise" => a.noise = true,
            "--rerun" => a.rerun = true,
            "--shard" => a.shard = Some(value("--shard")?),
            "--category" => a.category = Some(Category::from_name(&value("--category")?)),
            "--steps" => {
                let v = value("--steps")?;
                let parts: Vec<usize> = v
                    .split(',')
                    .map(|s| num(s.to_string(), "--steps"))
                    .collect::<Result<_, _>>()?;
                a.steps = Some(
                    parts
                        .try_into()
                        .map_err(|_| format!("--steps takes three numbers S1,S2,S3, not `{v}`"))?,
                );
            }
            other => return Err(format!("unknown argument `{other}` (see --help)")),
        }
    }
    if inputs > 1 {
        return Err("give one of --sample, --ecfit, --dataset and --manifest".into());
    }
    if a.shard.is_some() && !matches!(a.input, Input::Dataset(_) | Input::Manifest(_)) {
        return Err("--shard needs --dataset or --manifest".into());
    }
    Ok(Some(a))
}

/// A one-line progress bar on stderr, redrawn after each submit.
fn bar(p: &Progress, start: Instant) {
    let width = 30;
    let filled = p.step * width / p.steps.max(1);
    let mut err = std::io::stderr();
    let _ = write!(
        err,
        "\rstage {} [{}{}] {:>4}/{:<4} loss {:.5}  {:.1} s ",
        p.stage,
        "#".repeat(filled),
        " ".repeat(width - filled),
        p.step,
        p.steps,
        p.loss,
        start.elapsed().as_secs_f64()
    );
    if p.step == p.steps {
        let _ = writeln!(err);
    }
    let _ = err.flush();
}

fn config(a: &Args) -> hopgpu::Result<FitConfig> {
    let mut cfg = match &a.config {
        Some(p) => {
            if a.preset != "ecfit-epic" {
                return Err(hopgpu::Error::Invalid(
                    "--config names its preset in its own \"preset\" field; drop --preset".into(),
                ));
            }
            FitConfig::from_json(p)?
        }
        None => FitConfig::preset(&a.preset)?,
    };
    if let Some(n) = a.inits {
        cfg.initialisations = n;
    }
    if let Some([s1, s2, s3]) = a.steps {
        cfg.stage1.steps = s1;
        cfg.stage2.steps = s2;
        cfg.stage3.steps = s3;
    }
    if let Some(r) = a.render_size {
        cfg.render_size = r;
        cfg.full_resolution = false;
    }
    if let Some(m) = a.contacts {
        cfg.contact_mode = m;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// A sample from disk, with its MANO model and notes (dropped contacts, a skipped stage 3).
fn load(a: &Args, input: &Input) -> hopgpu::Result<(Sample, ManoModel, Vec<String>)> {
    let (mut sample, mut notes) = match input {
        Input::Sample(dir) => (Sample::load(dir)?, Vec::new()),
        Input::Ecfit(dir) => {
            let f = fit::ecfit::load(dir, a.category.clone())?;
            (f.sample, f.warnings)
        }
        _ => unreachable!("only single samples are loaded"),
    };
    let model = model_or_synthetic(a.mano.as_deref(), sample.side)?;
    if model.synthetic && !a.synthetic_mano {
        match &mut sample.hand {
            HandInit::Mano(_) => {
                return Err(hopgpu::Error::Invalid(format!(
                    "{}: the hand is given as MANO parameters, but no MANO model was given \
                     (--mano MANO_{}.pkl): on the synthetic stand-in they land ~10 cm off. \
                     --synthetic-mano runs them anyway",
                    sample.name,
                    if sample.side == Side::Left {
                        "LEFT"
                    } else {
                        "RIGHT"
                    }
                )))
            }
            HandInit::Mesh(m) if m.mano.is_some() => {
                m.mano = None;
                notes.push(
                    "stage 3 skipped: it refines WiLoR's MANO parameters, which need the real \
                     MANO model (--mano; --synthetic-mano runs them on the stand-in anyway)"
                        .into(),
                );
            }
            HandInit::Mesh(_) => {}
        }
    }
    // A hand given only as a mesh gets MANO parameters fitted to it, for stage 3.
    if let HandInit::Mesh(m) = &mut sample.hand {
        if m.mano.is_none() && (!model.synthetic || a.synthetic_mano) {
            let f = hopgpu::hand::fit_mesh::fit_mano_to_mesh(&model, &m.vertices)?;
            notes.push(format!(
                "MANO fitted to the hand mesh for stage 3: {:.2} mm RMS, {:.2} mm at most",
                f.rms_m * 1e3,
                f.max_m * 1e3
            ));
            if f.rms_m > 0.005 {
                notes.push(
                    "the hand mesh is more than 5 mm RMS from any MANO hand: is it MANO's \
                     topology, and the model's side?"
                        .into(),
                );
            }
            m.mano = Some(f.params);
        }
    }
    if let Some(p) = &a.sparse_dense_map {
        sample.dense_to_sparse = Some(hopgpu::hand::dense::load_dense_to_sparse(p, sample.side)?);
    }
    Ok((sample, model, notes))
}

/// Fits one sample and writes its results into `out`; returns the figures.
fn fit_one(
    gpu: &Gpu,
    sample: &Sample,
    model: &ManoModel,
    cfg: &FitConfig,
    out: &std::path::Path,
    progress: bool,
) -> hopgpu::Result<(fit::FitResult, fit::figures::Figures)> {
    let start = Instant::now();
    let r = fit::fit(gpu, sample, model, cfg, &mut |p| {
        if progress {
            bar(p, start)
        }
    })?;
    // A mesh hand is drawn with its own faces; a MANO hand with the model's closed surface.
    let hand_faces = sample
        .hand_faces()
        .map_or_else(|| model.closed_faces(), <[_]>::to_vec);
    let figures = fit::figures::compute(sample, &r, &hand_faces);
    fit::output::write(out, sample, &r, &hand_faces, &figures)?;
    Ok((r, figures))
}

fn print_figures(r: &fit::FitResult, f: &fit::figures::Figures) {
    println!("occlusion-aware object IoU per initialisation (* = chosen):");
    println!(
        "  {:<12} {:>8} {:>8} {:>8}",
        "init", "before", "stage 1", "stage 2"
    );
    for (i, name) in r.init_names.iter().enumerate() {
        println!(
            "  {:<12} {:>8.3} {:>8.3} {:>8.3}{}",
            name,
            f.object_iou_initial[i],
            f.object_iou_stage1[i],
            f.object_iou_stage2[i],
            if i == r.best { " *" } else { "" }
        );
    }
    println!(
        "hand IoU {:.3} before stage 3, {:.3} after",
        f.hand_iou_initial, f.hand_iou
    );
}

fn run(a: Args) -> hopgpu::Result<()> {
    let cfg = config(&a)?;
    // Everything a user can get wrong is checked before the GPU is touched.
    if a.out.exists() && !a.out.is_dir() {
        return Err(hopgpu::Error::Invalid(format!(
            "--out {} exists and is not a directory",
            a.out.display()
        )));
    }
    if let Input::Dataset(_) | Input::Manifest(_) = &a.input {
        return run_dataset(&a, &cfg);
    }
    if let Input::Merge = &a.input {
        let s = dataset::merge_summaries(&a.out)?;
        println!(
            "merged {} samples into {}/summary.{{json,csv}}{}",
            s.samples.len(),
            a.out.display(),
            if s.missing_shards.is_empty() {
                String::new()
            } else {
                format!(" (shards missing: {:?})", s.missing_shards)
            }
        );
        return Ok(());
    }
    let loaded = match &a.input {
        Input::Synthetic => None,
        input => Some(load(&a, input)?),
    };
    let gpu = Gpu::new()?;
    eprintln!(
        "adapter {} ({:?})",
        gpu.adapter_name(),
        gpu.adapter_info().backend
    );
    let (sample, truth, model, notes) = match loaded {
        Some((s, m, n)) => (s, None, m, n),
        None => {
            let category = a.category.clone().unwrap_or(Category::Mug);
            if let Category::Custom(n) = &category {
                return Err(hopgpu::Error::Invalid(format!(
                    "--category `{n}` has no procedural template"
                )));
            }
            let model = model_or_synthetic(a.mano.as_deref(), Side::Right)?;
            let opts = SyntheticOptions {
                category,
                seed: a.seed,
                hand_noise: a.noise,
                contact_noise_m: 0.0,
            };
            let s = synthetic::generate(&gpu, &model, &opts)?;
            eprintln!(
                "synthetic sample: {} with {} contacts{}",
                s.sample.name,
                s.sample.contacts.len(),
                if a.noise {
                    ", hand initialisation perturbed"
                } else {
                    ""
                }
            );
            if let Some(dir) = &a.write_sample {
                s.sample.save(dir)?;
                eprintln!("sample written to {}", dir.display());
            }
            let m = model_or_synthetic(a.mano.as_deref(), s.sample.side)?;
            (s.sample.clone(), Some(s), m, Vec::new())
        }
    };
    for w in sample.warnings().iter().chain(&notes) {
        eprintln!("warning: {w}");
    }
    if model.synthetic {
        eprintln!("hand model: {} (synthetic stand-in)", model.source);
    }
    eprintln!(
        "preset {:?}, {} initialisations, steps {}/{}/{}, {} steps per submit, contacts {:?}",
        cfg.objective,
        cfg.initialisations,
        cfg.stage1.steps,
        cfg.stage2.steps,
        cfg.stage3.steps,
        cfg.steps_per_submit,
        cfg.contact_mode
    );
    let (r, figures) = fit_one(&gpu, &sample, &model, &cfg, &a.out, true)?;
    println!(
        "best initialisation {} ({}), scale {:.3}, stages {:.1} / {:.1} / {:.1} s",
        r.best, r.init_names[r.best], r.scale, r.seconds[0], r.seconds[1], r.seconds[2]
    );
    print_figures(&r, &figures);
    for w in &r.warnings {
        eprintln!("warning: {w}");
    }
    if let Some(why) = &r.stage3_skipped {
        println!("stage 3 skipped: {why}");
    }
    if let Some(t) = truth {
        let e = synthetic::evaluate(&gpu, &t, &r, &model)?;
        println!(
            "object vertex error {:.2} mm after stage 1, {:.2} mm final; MRRPE {:.2} mm; CDev {:.2} mm; mask IoU {:.3}; hand error {:.2} → {:.2} mm; penetration {:.2} mm, {:.2} cm³",
            e.object_error_stage1_mm, e.object_error_mm, e.mrrpe_mm, e.cdev_mm, e.mask_iou,
            e.hand_error_initial_mm, e.hand_error_mm, e.penetration_depth_mm, e.penetration_volume_cm3
        );
    }
    println!("results in {}", a.out.display());
    Ok(())
}

/// The figures of one fit for the dataset summary.
fn summary_figures(r: &fit::FitResult, f: &fit::figures::Figures) -> dataset::Figures {
    let b = r.best;
    let last = |c: &fit::Curve| {
        c.total
            .last()
            .and_then(|t| t.get(if t.len() > 1 { b } else { 0 }))
            .copied()
            .unwrap_or(f64::NAN)
    };
    let mut out = dataset::Figures::new()
        .with("object_iou", f.object_iou)
        .with("object_iou_initial", f.object_iou_initial[b])
        .with("object_iou_stage1", f.object_iou_stage1[b])
        .with("hand_iou_initial", f.hand_iou_initial)
        .with("hand_iou", f.hand_iou)
        .with("scale", r.scale as f64)
        .with("loss_stage1", last(&r.curves[0]))
        .with("loss_stage2", last(&r.curves[1]))
        .with("seconds_stage1", r.seconds[0])
        .with("seconds_stage2", r.seconds[1])
        .with("seconds_stage3", r.seconds[2])
        .with("warnings", r.warnings.len() as f64)
        .with("stage3_ran", r.hand_params.is_some() as u8 as f64);
    if r.hand_params.is_some() {
        out = out.with("loss_stage3", last(&r.curves[2]));
    }
    out.seconds = Some(r.seconds.iter().sum());
    out.best_init = Some(r.init_names[b].clone());
    out
}

fn run_dataset(a: &Args, cfg: &FitConfig) -> hopgpu::Result<()> {
    let mut data = match &a.input {
        Input::Dataset(dir) => Dataset::discover(dir)?,
        Input::Manifest(file) => Dataset::from_manifest(file)?,
        _ => unreachable!("run_dataset takes a dataset"),
    };
    if let Some(s) = &a.shard {
        let shard = dataset::Shard::parse(s)?;
        data = data.shard(shard.index, shard.count)?;
    }
    if data.is_empty() {
        return Err(hopgpu::Error::Invalid(
            "no samples: a sample folder holds sample.json (hopgpu) or \
             corresponding_contacts.json (published EC-fit)"
                .into(),
        ));
    }
    let gpu = Gpu::new()?;
    eprintln!(
        "adapter {} ({:?}); {} samples{}, preset {:?}, {} initialisations",
        gpu.adapter_name(),
        gpu.adapter_info().backend,
        data.len(),
        data.shard
            .map_or(String::new(), |s| format!(" (shard {s})")),
        cfg.objective,
        cfg.initialisations
    );
    let opts = dataset::RunOptions { rerun: a.rerun };
    let summary = data.run(
        &a.out,
        &opts,
        |entry, out| {
            let input = match entry.kind {
                dataset::SampleKind::Hopgpu => Input::Sample(entry.dir.clone()),
                dataset::SampleKind::EcFit => Input::Ecfit(entry.dir.clone()),
            };
            let (sample, model, notes) = load(a, &input)?;
            let (r, f) = fit_one(&gpu, &sample, &model, cfg, out, false)?;
            let notes: Vec<String> = sample
                .warnings()
                .into_iter()
                .chain(notes)
                .chain(r.warnings.iter().cloned())
                .collect();
            if !notes.is_empty() {
                let p = out.join("warnings.txt");
                std::fs::write(&p, notes.join("\n") + "\n")
                    .map_err(|e| hopgpu::Error::io(&p, e))?;
            }
            Ok(summary_figures(&r, &f))
        },
        &mut |p| {
            let what = match (&p.sample.status, &p.sample.error) {
                (_, Some(e)) => format!("FAILED: {e}"),
                (s, None) => {
                    let iou = p
                        .sample
                        .figures
                        .as_ref()
                        .and_then(|f| f.get("object_iou"))
                        .map_or(String::new(), |v| format!(", object IoU {v:.3}"));
                    format!("{}{iou}", s.name())
                }
            };
            eprintln!(
                "[{}/{}] {} {what} — {} failed, {:.0} s elapsed, ETA {}",
                p.finished,
                p.total,
                p.sample.name,
                p.failed,
                p.elapsed_s,
                p.eta_s.map_or("?".into(), dataset::format_eta)
            );
        },
    )?;
    println!(
        "{} done, {} skipped (done before), {} failed; summary in {}",
        summary.count(dataset::Status::Done),
        summary.count(dataset::Status::Skipped),
        summary.count(dataset::Status::Failed),
        a.out.display()
    );
    if data.shard.is_some() {
        println!(
            "shards write their own summary files; merge them with \
             fit --merge-summaries --out OUT"
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    match parse() {
        Ok(None) => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        Ok(Some(a)) => match run(a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("fit: {e}");
                ExitCode::FAILURE
            }
        },
        Err(e) => {
            eprintln!("fit: {e}\n\n{USAGE}");
            ExitCode::from(2)
        }
    }
}
