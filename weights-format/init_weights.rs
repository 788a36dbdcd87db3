//! `init_weights`: writes a random-initialised HOPformer checkpoint for a named config
//! (`tiny` for tests, `full` = the paper's sizes) in f32, f16 or bf16, with the config in its
//! metadata and `random_init = "true"`.

use std::process::ExitCode;

use hopgpu::gpu::DType;
use hopgpu::hopformer::model::HopformerConfig;
use hopgpu::hopformer::weights::{checkpoint_with, size_of};
use hopgpu::nn::WeightStore;

const USAGE: &str = "\
usage: init_weights --config tiny|full [--dtype f32|f16|bf16] [--seed N] [--dinov2 HUB.safetensors] --out FILE.safetensors

Random weights for every tensor of the config, except those taken from --dinov2: a model hub
DINOv2 safetensors file (e.g. facebook/dinov2-giant's model.safetensors for `full`), copied
under `object_backbone.` after checking every name and shape.";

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
        let dinov2 = get("--dinov2").map(WeightStore::open).transpose()?;
        let sources: Vec<(&WeightStore, &str)> =
            dinov2.iter().map(|s| (s, "object_backbone.")).collect();
        let file = checkpoint_with(&c, dtype, seed, &sources)?;
        std::fs::write(&out, file).map_err(|e| hopgpu::Error::io(&out, e))
    });
    match result {
        Ok(()) => {
            eprintln!(
                "wrote {out} ({})",
                if get("--dinov2").is_some() {
                    "DINOv2 from the hub file, the rest random"
                } else {
                    "random weights"
                }
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
