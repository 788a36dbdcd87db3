//! `infer`: an RGB image → both hands' MANO poses and the object's class, 6D rotation,
//! translation and articulation, with HOPformer.
//!
//! Not implemented yet: the HOPformer model lands with the inference issue. Until then this
//! opens the GPU and reports what it found, so that the quick start checks the machine.

use std::process::ExitCode;

const USAGE: &str = "\
usage: infer [--help] [IMAGE] [--weights FILE.safetensors] [--out DIR]

HOPformer inference (not implemented yet: lands with the inference issue).
Today this only opens the GPU adapter and reports it.

environment:
  WGPU_BACKEND    restrict wgpu's backends (vulkan, metal, dx12)
  HOPGPU_ADAPTER  choose an adapter by (part of) its name
  HOPGPU_PROFILE  1 = per-kernel GPU timings";

fn main() -> ExitCode {
    if std::env::args().any(|a| a == "--help" || a == "-h") {
        println!("{USAGE}");
        return ExitCode::SUCCESS;
    }
    match hopgpu::Gpu::new() {
        Ok(gpu) => {
            let info = gpu.adapter_info();
            println!(
                "adapter: {} ({:?}, {})",
                gpu.adapter_name(),
                info.backend,
                info.driver_info
            );
            println!("features: {:?}", gpu.features());
            println!(
                "max storage binding: {} MiB",
                gpu.limits().max_storage_buffer_binding_size >> 20
            );
            println!("HOPformer inference: not yet (the model lands with the inference issue)");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
