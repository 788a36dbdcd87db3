//! `eval`: evaluates hand-object pose predictions against ground truth with ARCTIC's metrics
//! (and the EPIC-Contact symmetry-aware protocol), prints the paper's table layouts and writes
//! JSON. See `examples/eval/FORMAT.md` for the file format.

mod demo;
mod table;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::metrics::format::{pair_files, read_pair};
use hopgpu::metrics::{evaluate_sequence, Aggregator, EvalConfig, MdevMode, SymmetryMode};
use serde::Serialize;

const USAGE: &str = "\
eval: ARCTIC / EPIC-Contact evaluation of hand-object pose predictions

USAGE:
  eval --pred PATH --gt PATH [options]     evaluate (two files, or two directories whose
                                           NAME.safetensors files pair by name)
  eval --generate-demo DIR                 write synthetic DIR/gt and DIR/pred to try it
  eval --help

OPTIONS:
  --json FILE              where to write the results (default: metrics.json)
  --table arctic|epic|both which table layout to print (default: both)
  --method NAME            row label in the tables (default: prediction)
  --mdev arctic|corrected  MDev window search: ARCTIC's code, quirks included (default), or
                           the corrected one (see the library docs of metrics::mdev)
  --symmetric gt|always|never
                           which sequences get the symmetry-aware variants in the EPIC
                           columns: those flagged object.symmetric in the ground truth
                           (default), all, or none
  --patch K                predicted vertices in the symmetry-aware MDev patch (default: 5)
  --fps F                  frame rate for ACC (default: 30)
  --per-sequence           also print one table row per sequence

Units: inputs in metres; lengths reported in mm, ACC in m/s^2, AAE in degrees, SR/Cls in %.
Aggregation as ARCTIC: NaN-mean over all valid frames (MDev: windows) of all sequences.
";

#[derive(Debug)]
struct Options {
    pred: PathBuf,
    gt: PathBuf,
    json: PathBuf,
    tables: (bool, bool),
    method: String,
    per_sequence: bool,
    config: EvalConfig,
}

enum Command {
    Help,
    Demo(PathBuf),
    Eval(Box<Options>),
}

fn parse(args: &[String]) -> Result<Command, String> {
    let mut pred = None;
    let mut gt = None;
    let mut json = PathBuf::from("metrics.json");
    let mut tables = (true, true);
    let mut method = "prediction".to_string();
    let mut per_sequence = false;
    let mut config = EvalConfig::default();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().cloned().ok_or(format!("{name} needs a value"));
        match a.as_str() {
            "-h" | "--help" => return Ok(Command::Help),
            "--generate-demo" => return Ok(Command::Demo(value(a)?.into())),
            "--pred" => pred = Some(PathBuf::from(value(a)?)),
            "--gt" => gt = Some(PathBuf::from(value(a)?)),
            "--json" => json = value(a)?.into(),
            "--method" => method = value(a)?,
            "--per-sequence" => per_sequence = true,
            "--table" => {
                tables = match value(a)?.as_str() {
                    "arctic" => (true, false),
                    "epic" => (false, true),
                    "both" => (true, true),
                    v => {
                        return Err(format!(
                            "--table: unknown layout `{v}` (arctic, epic, both)"
                        ))
                    }
                }
            }
            "--mdev" => {
                config.mdev_mode = match value(a)?.as_str() {
                    "arctic" => MdevMode::Arctic,
                    "corrected" => MdevMode::Corrected,
                    v => return Err(format!("--mdev: unknown mode `{v}` (arctic, corrected)")),
                }
            }
            "--symmetric" => {
                config.symmetry = match value(a)?.as_str() {
                    "gt" => SymmetryMode::FromGroundTruth,
                    "always" => SymmetryMode::Always,
                    "never" => SymmetryMode::Never,
                    v => {
                        return Err(format!(
                            "--symmetric: unknown mode `{v}` (gt, always, never)"
                        ))
                    }
                }
            }
            "--patch" => {
                let v = value(a)?;
                config.mdev_patch_size = v
                    .parse()
                    .ok()
                    .filter(|k| *k > 0)
                    .ok_or(format!("--patch: `{v}` is not a positive integer"))?;
            }
            "--fps" => {
                let v = value(a)?;
                config.fps = v
                    .parse()
                    .ok()
                    .filter(|f: &f64| f.is_finite() && *f > 0.0 && *f <= 1e6)
                    .ok_or(format!("--fps: `{v}` is not a frame rate (0 < F ≤ 10⁶)"))?;
            }
            other => return Err(format!("unknown argument `{other}`")),
        }
    }
    match (pred, gt) {
        (Some(pred), Some(gt)) => Ok(Command::Eval(Box::new(Options {
            pred,
            gt,
            json,
            tables,
            method,
            per_sequence,
            config,
        }))),
        (None, None) if args.is_empty() => Ok(Command::Help),
        _ => Err("both --pred and --gt are needed".to_string()),
    }
}

#[derive(Serialize)]
struct SequenceReport {
    num_frames: usize,
    symmetric_variants: bool,
    mdev_windows: usize,
    means: BTreeMap<String, f64>,
}

#[derive(Serialize)]
struct Report<'a> {
    config: &'a EvalConfig,
    num_sequences: usize,
    num_frames: usize,
    /// NaN-mean over all valid frames (MDev: windows) of all sequences; null = undefined (no
    /// value entered the mean). Never infinite: see `check_reportable`.
    aggregate: BTreeMap<String, f64>,
    /// How many values entered each mean.
    counts: BTreeMap<String, usize>,
    per_sequence: BTreeMap<String, SequenceReport>,
    pending: Vec<&'static str>,
}

/// JSON has no NaN or infinity (serde_json writes `null`): a mean is written as `null` only
/// when it is undefined — no value entered it (no valid frame, no window, no articulation or
/// class to compare). An infinite mean, or a NaN one over values, is an error instead.
fn check_reportable(
    what: &str,
    means: &BTreeMap<String, f64>,
    counts: &BTreeMap<String, usize>,
) -> Result<(), String> {
    for (k, v) in means {
        let n = counts.get(k).copied().unwrap_or(0);
        if v.is_infinite() || (v.is_nan() && n > 0) {
            return Err(format!(
                "{what}: metric `{k}` is {v} over {n} value(s); it cannot be reported \
                 (JSON would show it as null, like an undefined metric)"
            ));
        }
    }
    Ok(())
}

fn run(o: &Options) -> Result<(), String> {
    let start = Instant::now();
    let pairs = pair_files(&o.pred, &o.gt).map_err(|e| e.to_string())?;
    let mut agg = Aggregator::new();
    let mut per_sequence = BTreeMap::new();
    let mut rows = Vec::new();
    for p in &pairs {
        let (pred, gt) = read_pair(p).map_err(|e| e.to_string())?;
        let m = evaluate_sequence(&p.name, &pred, &gt, &o.config)
            .map_err(|e| format!("{}: {e}", p.name))?;
        agg.add(&m);
        let means = m.means();
        let counts: BTreeMap<String, usize> = m
            .series
            .iter()
            .map(|(k, v)| (k.clone(), v.iter().filter(|x| !x.is_nan()).count()))
            .collect();
        check_reportable(&format!("sequence {}", p.name), &means, &counts)?;
        if o.per_sequence {
            rows.push((p.name.clone(), means.clone()));
        }
        let report = SequenceReport {
            num_frames: m.num_frames,
            symmetric_variants: m.symmetric,
            mdev_windows: m
                .series
                .get(hopgpu::metrics::keys::MDEV)
                .map_or(0, Vec::len),
            means,
        };
        per_sequence.insert(p.name.clone(), report);
    }
    let aggregate = agg.finish();
    check_reportable("the aggregate", &aggregate, &agg.counts())?;
    rows.push((o.method.clone(), aggregate.clone()));
    println!(
        "{} sequence(s), {} frames, MDev mode {:?}, symmetry {:?}\n",
        agg.num_sequences(),
        agg.num_frames(),
        o.config.mdev_mode,
        o.config.symmetry
    );
    if o.tables.0 {
        println!("{}", table::arctic(&rows));
    }
    if o.tables.1 {
        println!("{}", table::epic(&rows));
    }
    print!("{}", table::extras(&aggregate));
    let report = Report {
        config: &o.config,
        num_sequences: agg.num_sequences(),
        num_frames: agg.num_frames(),
        aggregate,
        counts: agg.counts(),
        per_sequence,
        pending: vec!["penetration depth/volume: computed by the GPU kernels (pending)"],
    };
    let text = serde_json::to_string_pretty(&report).map_err(|e| format!("JSON: {e}"))?;
    std::fs::write(&o.json, text).map_err(|e| format!("{}: {e}", o.json.display()))?;
    println!(
        "\nwrote {} ({:.2} s)",
        o.json.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let command = match parse(&args) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}\n\nrun `eval --help` for usage");
            return ExitCode::from(2);
        }
    };
    let result = match command {
        Command::Help => {
            print!("{USAGE}");
            Ok(())
        }
        Command::Demo(dir) => demo::generate(&dir).map_err(|e| e.to_string()).map(|names| {
            println!("wrote {} demo sequence(s) to {}: {}", names.len(), dir.display(), names.join(", "));
            println!(
                "try: cargo run --release --example eval -- --pred {0}/pred --gt {0}/gt --per-sequence",
                dir.display()
            );
        }),
        Command::Eval(o) => run(&o),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
