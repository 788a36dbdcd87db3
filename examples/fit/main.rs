//! `fit`: EC-fit on one sample — posed hand and object meshes from masks, a hand
//! initialisation and bijective contacts, optimised on the GPU. With no arguments it makes a
//! synthetic sample (synthetic hand, procedural mug) and fits it.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::fit::synthetic::{self, SyntheticOptions};
use hopgpu::fit::{self, FitConfig, Progress, Sample};
use hopgpu::hand::{model_or_synthetic, Side};
use hopgpu::object::Category;
use hopgpu::Gpu;

const USAGE: &str = "\
usage: fit [--sample DIR] [--out DIR] [--config FILE.json] [--mano FILE.safetensors]
           [--inits N] [--steps S1,S2,S3] [--render-size PX] [--seed N]
           [--category NAME] [--noise] [--write-sample DIR]

Fits one EC-fit sample (DIR/sample.json, format in src/fit/sample.rs) in three stages on the
GPU — contact alignment, image-guided refinement, hand refinement — with N object
initialisations at once, and writes OUT/params.json, OUT/curves.json, OUT/{hand,object}.obj,
OUT/{hand_initial,object_stage1}.obj and OUT/overlay_{before,after}.png.

Without --sample, a synthetic sample is made (the synthetic stand-in hand grasping a
procedural --category object, default mug; --noise perturbs the hand initialisation by
10-20 mm and 10 degrees) and the errors against its ground truth are printed.
--write-sample DIR also saves that sample in the on-disk format.
--mano: the MANO model the hand initialisation refers to (default: the synthetic stand-in;
the real MANO is licensed, see weights-format/MANO.md). Default OUT: out/fit";

struct Args {
    sample: Option<PathBuf>,
    out: PathBuf,
    config: Option<PathBuf>,
    mano: Option<PathBuf>,
    inits: Option<usize>,
    steps: Option<[usize; 3]>,
    render_size: Option<usize>,
    seed: u64,
    category: Category,
    noise: bool,
    write_sample: Option<PathBuf>,
}

fn parse() -> Result<Option<Args>, String> {
    let mut a = Args {
        sample: None,
        out: PathBuf::from("out/fit"),
        config: None,
        mano: None,
        inits: None,
        steps: None,
        render_size: None,
        seed: 1,
        category: Category::Mug,
        noise: false,
        write_sample: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        let num = |s: String, name: &str| {
            s.parse::<usize>()
                .map_err(|_| format!("{name} needs a whole number, not `{s}`"))
        };
        match arg.as_str() {
            "--help" | "-h" => return Ok(None),
            "--sample" => a.sample = Some(PathBuf::from(value("--sample")?)),
            "--out" => a.out = PathBuf::from(value("--out")?),
            "--config" => a.config = Some(PathBuf::from(value("--config")?)),
            "--mano" => a.mano = Some(PathBuf::from(value("--mano")?)),
            "--write-sample" => a.write_sample = Some(PathBuf::from(value("--write-sample")?)),
            "--inits" => a.inits = Some(num(value("--inits")?, "--inits")?),
            "--render-size" => a.render_size = Some(num(value("--render-size")?, "--render-size")?),
            "--seed" => a.seed = num(value("--seed")?, "--seed")? as u64,
            "--noise" => a.noise = true,
            "--category" => {
                let c = Category::from_name(&value("--category")?);
                if let Category::Custom(n) = &c {
                    return Err(format!("--category `{n}` has no procedural template"));
                }
                a.category = c;
            }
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

fn run(a: Args) -> hopgpu::Result<()> {
    let mut cfg = match &a.config {
        Some(p) => FitConfig::from_json(p)?,
        None => FitConfig::default(),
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
    }
    cfg.validate()?;
    // Everything a user can get wrong is checked before the GPU is touched.
    if a.out.exists() && !a.out.is_dir() {
        return Err(hopgpu::Error::Invalid(format!(
            "--out {} exists and is not a directory",
            a.out.display()
        )));
    }
    let loaded = match &a.sample {
        Some(dir) => {
            let s = Sample::load(dir)?;
            let m = model_or_synthetic(a.mano.as_deref(), s.side)?;
            Some((s, m))
        }
        None => None,
    };
    let gpu = Gpu::new()?;
    eprintln!(
        "adapter {} ({:?})",
        gpu.adapter_name(),
        gpu.adapter_info().backend
    );
    let (sample, truth, model) = match loaded {
        Some((s, m)) => (s, None, m),
        None => {
            let model = model_or_synthetic(a.mano.as_deref(), Side::Right)?;
            let opts = SyntheticOptions {
                category: a.category.clone(),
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
            (s.sample.clone(), Some(s), m)
        }
    };
    for w in sample.warnings() {
        eprintln!("warning: {w}");
    }
    if model.synthetic {
        eprintln!("hand model: {} (synthetic stand-in)", model.source);
    }
    eprintln!(
        "{} initialisations, steps {}/{}/{}, {} steps per submit",
        cfg.initialisations,
        cfg.stage1.steps,
        cfg.stage2.steps,
        cfg.stage3.steps,
        cfg.steps_per_submit
    );
    let start = Instant::now();
    let r = fit::fit(&gpu, &sample, &model, &cfg, &mut |p| bar(p, start))?;
    // A mesh hand is drawn with its own faces; a MANO hand with the model's closed surface.
    let hand_faces = sample
        .hand_faces()
        .map_or_else(|| model.closed_faces(), <[_]>::to_vec);
    fit::output::write(&a.out, &sample, &r, &hand_faces)?;
    println!(
        "best initialisation {} ({}), scale {:.3}, stages {:.1} / {:.1} / {:.1} s",
        r.best, r.init_names[r.best], r.scale, r.seconds[0], r.seconds[1], r.seconds[2]
    );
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
