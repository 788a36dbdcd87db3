//! `torch_to_safetensors`: lists a PyTorch checkpoint (`.ckpt`, `.pth`, `.pt` written by
//! `torch.save`) or converts it to safetensors, reading it with `hopgpu::io::torch` (no Python,
//! no code from the file run); with `--map`, under hopgpu's tensor names through a name map
//! (`hopgpu::nn::NameMap`, `weights-format/NAMEMAP.md`), every mapping problem reported.

use std::collections::HashMap;
use std::process::ExitCode;

use hopgpu::hopformer::dinov2::Dinov2Config;
use hopgpu::hopformer::model::HopformerConfig;
use hopgpu::hopformer::wilor::WilorVitConfig;
use hopgpu::io::torch::{self, TorchDtype};
use hopgpu::nn::{Mapping, NameMap};

const USAGE: &str = "\
usage: torch_to_safetensors --list IN.ckpt
       torch_to_safetensors [--floats-only] IN.ckpt OUT.safetensors
       torch_to_safetensors --map MAP [--expect SPEC] [--partial] --list IN
       torch_to_safetensors --map MAP [--expect SPEC] [--partial] IN OUT.safetensors
       torch_to_safetensors --maps

--list prints each tensor's name, dtype and shape, then the scalar values beside them
(epoch, global_step, hyper_parameters...) and the values skipped.
Converting writes every tensor under its flattened name (a Lightning checkpoint's
`state_dict.` prefix dropped) in its own dtype, contiguous, with the scalar values as the
file's string metadata. --floats-only leaves out tensors that are not float32, float16 or
bfloat16 (e.g. BatchNorm's int64 num_batches_tracked), which hopgpu's models cannot load.

--map MAP renames through a name map: a built-in one (--maps lists them) or a JSON map file
(weights-format/NAMEMAP.md). IN may then be a checkpoint or a safetensors file. Tensors the
map drops are left out; every upstream tensor no rule maps, every tensor without a hopgpu
counterpart and every transpose or split that does not fit is reported, all at once.
--expect SPEC also checks the result against a model's tensors, reporting every one missing,
unexpected or mis-shaped; SPEC is KIND:CONFIG[:PREFIX] with KIND hopformer (CONFIG tiny, full
or a HopformerConfig JSON file), dinov2 (a transformers config.json) or wilor-vit (tiny, full
or a WilorVitConfig JSON file), the model's names under PREFIX (default none), e.g.
`wilor-vit:full:hand_backbone.`. With problems nothing is written and the exit status is 1,
unless --partial: then what mapped is written (or listed) and the problems are still printed.";

/// The `(name, shape)` list of `--expect KIND:CONFIG[:PREFIX]`.
fn expected(spec: &str) -> Result<Vec<(String, Vec<usize>)>, String> {
    let mut it = spec.splitn(3, ':');
    let (kind, config) = match (it.next(), it.next()) {
        (Some(k), Some(c)) if !c.is_empty() => (k, c),
        _ => return Err(format!("--expect `{spec}` is not KIND:CONFIG[:PREFIX]")),
    };
    let prefix = it.next().unwrap_or("");
    fn read<T: serde::de::DeserializeOwned>(path: &str) -> Result<T, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: {e}"))?;
        serde_json::from_str(&text).map_err(|e| format!("{path}: {e}"))
    }
    let specs = match kind {
        "hopformer" => {
            let c = match config {
                "tiny" | "full" => HopformerConfig::named(config).map_err(|e| e.to_string())?,
                path => read::<HopformerConfig>(path)?,
            };
            c.validate().map_err(|e| e.to_string())?;
            hopgpu::hopformer::weights::tensor_specs(&c)
        }
        "dinov2" => {
            let c: Dinov2Config = read(config)?;
            c.validate().map_err(|e| e.to_string())?;
            c.tensor_specs()
        }
        "wilor-vit" => {
            let c = match config {
                "tiny" => WilorVitConfig::tiny(),
                "full" => WilorVitConfig::full(),
                path => read::<WilorVitConfig>(path)?,
            };
            c.validate().map_err(|e| e.to_string())?;
            c.tensor_specs()
        }
        other => {
            return Err(format!(
                "--expect kind `{other}` is not hopformer, dinov2 or wilor-vit"
            ))
        }
    };
    Ok(specs
        .into_iter()
        .map(|(n, s)| (format!("{prefix}{n}"), s))
        .collect())
}

/// The value after `flag`, if given.
fn value_of<'a>(args: &'a [String], flag: &str) -> Result<Option<&'a String>, String> {
    match args.iter().position(|a| a == flag) {
        None => Ok(None),
        Some(i) => args
            .get(i + 1)
            .filter(|v| !v.starts_with("--"))
            .map(Some)
            .ok_or_else(|| format!("{flag} needs a value")),
    }
}

/// `--map`: map IN, report, then list or write.
fn run_mapped(
    map: &str,
    expect: Option<&String>,
    partial: bool,
    list: bool,
    files: &[&String],
) -> ExitCode {
    let (input, output) = match (list, files) {
        (true, [input]) => (*input, None),
        (false, [input, output]) => (*input, Some(*output)),
        _ => {
            eprintln!("error: give --list IN, or IN OUT\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let map = match NameMap::resolve(map) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let specs = match expect.map(|s| expected(s)).transpose() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let mut mapping: Mapping = match map.map_file(input) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::FAILURE;
        }
    };
    if let Some(specs) = &specs {
        mapping.expect(specs);
    }
    let report = &mapping.report;
    eprintln!(
        "{input} through name map `{}`: {} tensor(s) out, {} dropped",
        map.name(),
        report.produced.len(),
        report.dropped.len()
    );
    let problems = report.problems();
    if !problems.is_empty() {
        eprintln!("{} problem(s):", problems.len());
        for p in &problems {
            eprintln!("  - {p}");
        }
    }
    let failed = !problems.is_empty();
    if failed && !partial {
        if output.is_some() {
            eprintln!("nothing written (--partial writes what mapped)");
        }
        return ExitCode::FAILURE;
    }
    match output {
        None => {
            use std::io::Write;
            let mut out = std::io::stdout().lock();
            // A closed pipe (`| head`) ends the listing quietly.
            let _ = (|| -> std::io::Result<()> {
                for (name, from) in &report.produced {
                    if let Some(t) = mapping.store.get(name) {
                        writeln!(out, "{name}\t{:?}\t{:?}\t<- {from}", t.dtype, t.shape)?;
                    }
                }
                for (name, why) in &report.dropped {
                    writeln!(out, "# dropped {name}: {why}")?;
                }
                Ok(())
            })();
        }
        Some(output) => {
            let (_, tensors, meta) = mapping.store.into_parts();
            let mut names: Vec<&String> = tensors.keys().collect();
            names.sort();
            let views: Result<Vec<_>, _> = names
                .iter()
                .map(|n| {
                    let t = &tensors[*n];
                    let d = match t.dtype {
                        hopgpu::gpu::DType::F32 => safetensors::Dtype::F32,
                        hopgpu::gpu::DType::F16 => safetensors::Dtype::F16,
                        hopgpu::gpu::DType::BF16 => safetensors::Dtype::BF16,
                    };
                    safetensors::tensor::TensorView::new(d, t.shape.clone(), &t.bytes)
                        .map(|v| ((*n).clone(), v))
                })
                .collect();
            let result = views.and_then(|v| {
                safetensors::serialize_to_file(v, Some(meta), std::path::Path::new(output))
            });
            match result {
                Ok(()) => eprintln!("wrote {} tensors to {output}", names.len()),
                Err(e) => {
                    eprintln!("error: writing {output}: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

fn dtype(d: TorchDtype) -> safetensors::Dtype {
    use safetensors::Dtype as D;
    match d {
        TorchDtype::F32 => D::F32,
        TorchDtype::F16 => D::F16,
        TorchDtype::BF16 => D::BF16,
        TorchDtype::F64 => D::F64,
        TorchDtype::I64 => D::I64,
        TorchDtype::I32 => D::I32,
        TorchDtype::I16 => D::I16,
        TorchDtype::I8 => D::I8,
        TorchDtype::U8 => D::U8,
        TorchDtype::Bool => D::BOOL,
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.is_empty() || args.iter().any(|a| a == "--help" || a == "-h") {
        println!("{USAGE}");
        return if args.is_empty() {
            ExitCode::from(2)
        } else {
            ExitCode::SUCCESS
        };
    }
    let floats_only = args.iter().any(|a| a == "--floats-only");
    let list = args.iter().any(|a| a == "--list");
    let partial = args.iter().any(|a| a == "--partial");
    if let Some(bad) = args.iter().find(|a| {
        a.starts_with("--")
            && !matches!(
                a.as_str(),
                "--list" | "--floats-only" | "--map" | "--expect" | "--partial" | "--maps"
            )
    }) {
        eprintln!("error: unknown option `{bad}`\n{USAGE}");
        return ExitCode::from(2);
    }
    if args.iter().any(|a| a == "--maps") {
        for name in NameMap::builtin_names() {
            match NameMap::builtin(name) {
                Ok(m) => println!("{name}\t{}", m.description()),
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            }
        }
        return ExitCode::SUCCESS;
    }
    let (map, expect) = match (value_of(&args, "--map"), value_of(&args, "--expect")) {
        (Ok(m), Ok(x)) => (m, x),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    // Positional arguments: everything that is neither an option nor an option's value.
    let mut files: Vec<&String> = Vec::new();
    let mut skip = false;
    for a in &args {
        if skip {
            skip = false;
        } else if a == "--map" || a == "--expect" {
            skip = true;
        } else if !a.starts_with("--") {
            files.push(a);
        }
    }
    if let Some(map) = map {
        if floats_only {
            eprintln!("error: --floats-only does not go with --map (the map's drop rules decide)");
            return ExitCode::from(2);
        }
        return run_mapped(map, expect, partial, list, &files);
    }
    if expect.is_some() || partial {
        eprintln!("error: --expect and --partial go with --map\n{USAGE}");
        return ExitCode::from(2);
    }
    match (list, files.as_slice()) {
        (true, [input]) => match torch::load(input) {
            Ok(ck) => {
                for (name, t) in &ck.tensors {
                    println!("{name}\t{}\t{:?}", t.dtype, t.shape);
                }
                for (k, v) in &ck.info {
                    println!("# {k} = {v}");
                }
                for (k, what) in &ck.skipped {
                    println!("# skipped {k}: {what}");
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        (false, [input, output]) => {
            let mut ck = match torch::load(input) {
                Ok(ck) => ck,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::FAILURE;
                }
            };
            if floats_only {
                for name in ck.retain_floats() {
                    eprintln!("left out `{name}` (not a float32/float16/bfloat16 tensor)");
                }
            }
            let views: Result<Vec<_>, _> = ck
                .tensors
                .iter()
                .map(|(name, t)| {
                    safetensors::tensor::TensorView::new(dtype(t.dtype), t.shape.clone(), &t.data)
                        .map(|v| (name.clone(), v))
                })
                .collect();
            let meta: HashMap<String, String> = ck.info.clone().into_iter().collect();
            let result = views.and_then(|v| {
                safetensors::serialize_to_file(v, Some(meta), std::path::Path::new(output))
            });
            match result {
                Ok(()) => {
                    eprintln!("wrote {} tensors to {output}", ck.tensors.len());
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: writing {output}: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        _ => {
            eprintln!("error: give --list IN, or IN OUT\n{USAGE}");
            ExitCode::from(2)
        }
    }
}
