//! `init_weights`: writes a random-initialised HOPformer checkpoint for a named config
//! (`tiny` for tests, `full` = the paper's sizes) in f32, f16 or bf16, with the config in its
//! metadata and `random_init = "true"`.

use std::process::ExitCode;

use hopgpu::gpu::DType;
use hopgpu::hopformer::model::HopformerConfig;
use hopgpu::hopformer::weights::{random_checkpoint, size_of};

const USAGE: &str = "usage: init_weights --config tiny|full [--dtype f32|f16|bf16] [--seed N] --out FILE.safetensors";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--help" || a == "-h") {
        println!("{USAGE}");
        return ExitCode::SUCCESS;
    }
    let get = |k: &str| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let (Some(config), Some(out)) = (get("--config"), get("--out")) else {
        eprintln!("error: --config and --out are required\n{USAGE}");
        return ExitCode::from(2);
    };
    let dtype = match get("--dtype").as_deref().unwrap_or("f16") {
        "f32" => DType::F32,
        "f16" => DType::F16,
        "bf16" => DType::BF16,
        d => {
            eprintln!("error: unknown dtype `{d}`\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    let seed: u64 = get("--seed").and_then(|s| s.parse().ok()).unwrap_or(0);
    let result = HopformerConfig::named(&config).and_then(|c| {
        let (params, bytes) = size_of(&c, dtype);
        eprintln!(
            "config `{}`: {params} parameters, {bytes} bytes as {dtype:?}",
            c.name
        );
        let file = random_checkpoint(&c, dtype, seed)?;
        std::fs::write(&out, file).map_err(|e| hopgpu::Error::io(&out, e))
    });
    match result {
        Ok(()) => {
            eprintln!("wrote {out} (random weights)");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
