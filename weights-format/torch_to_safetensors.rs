//! `torch_to_safetensors`: lists a PyTorch checkpoint (`.ckpt`, `.pth`, `.pt` written by
//! `torch.save`) or converts it to safetensors, reading it with `hopgpu::io::torch` (no Python,
//! no code from the file run).

use std::collections::HashMap;
use std::process::ExitCode;

use hopgpu::io::torch::{self, TorchDtype};

const USAGE: &str = "\
usage: torch_to_safetensors --list IN.ckpt
       torch_to_safetensors [--floats-only] IN.ckpt OUT.safetensors

--list prints each tensor's name, dtype and shape, then the scalar values beside them
(epoch, global_step, hyper_parameters...) and the values skipped.
Converting writes every tensor under its flattened name (a Lightning checkpoint's
`state_dict.` prefix dropped) in its own dtype, contiguous, with the scalar values as the
file's string metadata. --floats-only leaves out tensors that are not float32, float16 or
bfloat16 (e.g. BatchNorm's int64 num_batches_tracked), which hopgpu's models cannot load.";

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
    let files: Vec<&String> = args.iter().filter(|a| !a.starts_with("--")).collect();
    if let Some(bad) = args
        .iter()
        .find(|a| a.starts_with("--") && !matches!(a.as_str(), "--list" | "--floats-only"))
    {
        eprintln!("error: unknown option `{bad}`\n{USAGE}");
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
