//! `synth_data`: writes a synthetic labelled training set (the synthetic stand-in hands grasping
//! procedural pool objects, rendered on the CPU) as a dataset folder (`src/data/DATA.md`).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::data::{write_dataset, Generator, SynthConfig};

const USAGE: &str = "\
usage: synth_data [--count N] [--seed S] [--size W[xH]] [--fixed-camera] [--plain-background]
                  [--class-colours] [--close-framing] [--egocentric-hands]
                  [--out DIR]

Renders N samples (one or two synthetic hands grasping a random pool object, random camera,
light and background) deterministically from seed S into DIR: images/<name>.png,
masks/<name>.png (0 background, 1 object, 2 right hand, 3 left hand), labels/<name>.json,
index.json and hand_boxes.json (the form `infer --hand-boxes` reads). Format: src/data/DATA.md.

  --count N     samples (default 100)
  --seed S      dataset seed, u64 (default 0)
  --size W[xH]  image size in pixels, 16..=4096 (default 224; one number = square)
  --fixed-camera  one camera for all samples: f = 1.25 × the longer side, principal point
                at the centre (what a model with one focal length trains on)
  --plain-background  a plain grey background instead of the random ones
  --class-colours     each class's object in its own colour instead of random ones
  --close-framing     the scene fills 56–90 % of the shorter side
  --egocentric-hands  hands turned at most 45° from an egocentric orientation (fingers
                forward, palm inwards) instead of uniformly random ones
                (the embedded default model's training data: all five options)
  --out DIR     output folder (default out/synth)";

struct Args {
    count: usize,
    seed: u64,
    size: (usize, usize),
    fixed_camera: bool,
    plain_background: bool,
    class_colours: bool,
    close_framing: bool,
    egocentric_hands: bool,
    out: PathBuf,
}

fn parse(args: &[String]) -> Result<Option<Args>, String> {
    let mut a = Args {
        count: 100,
        seed: 0,
        size: (224, 224),
        fixed_camera: false,
        plain_background: false,
        class_colours: false,
        close_framing: false,
        egocentric_hands: false,
        out: PathBuf::from("out/synth"),
    };
    let mut i = 0;
    while i < args.len() {
        let flag = args[i].as_str();
        if flag == "--help" || flag == "-h" {
            return Ok(None);
        }
        if flag == "--fixed-camera" {
            a.fixed_camera = true;
            i += 1;
            continue;
        }
        let switch = match flag {
            "--plain-background" => Some(&mut a.plain_background),
            "--class-colours" => Some(&mut a.class_colours),
            "--close-framing" => Some(&mut a.close_framing),
            "--egocentric-hands" => Some(&mut a.egocentric_hands),
            _ => None,
        };
        if let Some(on) = switch {
            *on = true;
            i += 1;
            continue;
        }
        let value = args
            .get(i + 1)
            .ok_or_else(|| format!("{flag} needs a value"))?;
        match flag {
            "--count" => {
                a.count = value
                    .parse()
                    .map_err(|_| format!("--count: `{value}` is not a count"))?
            }
            "--seed" => {
                a.seed = value
                    .parse()
                    .map_err(|_| format!("--seed: `{value}` is not a u64"))?
            }
            "--size" => {
                let p = |s: &str| {
                    s.parse::<usize>()
                        .map_err(|_| format!("--size: `{value}` is not W or WxH"))
                };
                a.size = match value.split_once('x') {
                    Some((w, h)) => (p(w)?, p(h)?),
                    None => (p(value)?, p(value)?),
                };
            }
            "--out" => a.out = PathBuf::from(value),
            _ => return Err(format!("unknown argument `{flag}`")),
        }
        i += 2;
    }
    Ok(Some(a))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let a = match parse(&args) {
        Ok(Some(a)) => a,
        Ok(None) => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("synth_data: {e}\n\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let cfg = SynthConfig {
        width: a.size.0,
        height: a.size.1,
        fixed_camera: a.fixed_camera,
        plain_background: a.plain_background,
        class_colours: a.class_colours,
        close_framing: a.close_framing,
        egocentric_hands: a.egocentric_hands,
    };
    let run = || -> hopgpu::Result<()> {
        let generator = Generator::synthetic()?;
        let start = Instant::now();
        let mut last = 0.0f64;
        write_dataset(&a.out, &generator, &cfg, a.seed, a.count, &mut |done, n| {
            let t = start.elapsed().as_secs_f64();
            if done == n || t - last > 0.5 {
                last = t;
                eprint!(
                    "\r{done}/{n} samples, {:.1} images/s   ",
                    done as f64 / t.max(1e-9)
                );
                let _ = std::io::stderr().flush();
            }
        })?;
        let t = start.elapsed().as_secs_f64();
        eprintln!();
        println!(
            "wrote {} samples of {}×{} to {} in {t:.2} s ({:.1} images/s); hands: synthetic \
             stand-in (not MANO)",
            a.count,
            cfg.width,
            cfg.height,
            a.out.display(),
            a.count as f64 / t.max(1e-9)
        );
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("synth_data: {e}");
            ExitCode::FAILURE
        }
    }
}
