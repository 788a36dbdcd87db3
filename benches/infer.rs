//! HOPformer forward, the paper's protocol: warm-up, then timed iterations (each = write the
//! image, one submit, wait), P50/P95 latency, throughput, FLOPs per forward, achieved GFLOP/s,
//! plan memory. `tiny` always; `full` with `-- full` (needs ~8 GiB of device memory and, on a
//! CPU adapter, minutes). Paper (GH200, PyTorch): 106.63 ms P50, 165.89 ms P95, 1.157 TFLOP.
//!
//! Then batches under HOPformer's protocol (a crop per hand, the left mirrored, K): frames/s of
//! `tiny` at batch 1, 8 and 32 (or `-- batches 1,4,16`), with the plan memory of each.
//!
//! `cargo bench --bench infer [-- quick] [-- full] [-- batches LIST]`

use std::time::Instant;

use hopgpu::gpu::DType;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::protocol::{Frame, Intrinsics, PlanSpec, Protocol};
use hopgpu::hopformer::weights::{forward_flops, forward_flops_with, random_checkpoint, size_of};
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;
use hopgpu::Gpu;

fn bench(gpu: &Gpu, c: &HopformerConfig, warmup: usize, iters: usize) -> hopgpu::Result<()> {
    let (params, bytes) = size_of(c, DType::F16);
    let t = Instant::now();
    let store = WeightStore::from_bytes(&c.name, &random_checkpoint(c, DType::F16, 1)?)?;
    let (r, l) = (synthetic_hand(Side::Right), synthetic_hand(Side::Left));
    let pool = TemplatePool::procedural()?;
    let model = Hopformer::load(gpu, &store, None, [&r, &l], &pool)?;
    let (w, h) = (456usize, 256usize); // an EPIC-KITCHENS frame
    let plan = model.plan(gpu, w, h, (100.0, 0.0, 256.0))?;
    let image = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, 128])
    });
    println!("{}_setup {:.0} ms", c.name, t.elapsed().as_secs_f64() * 1e3);
    for _ in 0..warmup {
        plan.set_image(gpu, &image)?;
        plan.plan.run(gpu)?;
    }
    let mut times = Vec::with_capacity(iters);
    for _ in 0..iters {
        let s = Instant::now();
        plan.set_image(gpu, &image)?;
        plan.plan.run(gpu)?;
        times.push(s.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let p50 = times[times.len() / 2];
    let p95 = times[((times.len() - 1) as f64 * 0.95).round() as usize];
    let flops = forward_flops(c);
    let n = &c.name;
    println!("{n}_params {params} count");
    println!("{n}_weights_f16 {:.3} GB", bytes as f64 / 1e9);
    println!(
        "{n}_plan_memory {:.1} MiB",
        plan.plan.peak_bytes() as f64 / 1048576.0
    );
    println!(
        "{n}_dispatches {} per forward (one submit)",
        plan.plan.dispatch_count()
    );
    println!("{n}_latency_p50 {:.2} ms", p50 * 1e3);
    println!("{n}_latency_p95 {:.2} ms", p95 * 1e3);
    println!("{n}_throughput {:.2} frames/s", 1.0 / p50);
    println!("{n}_flops {:.3} GFLOP per forward", flops * 1e-9);
    println!("{n}_achieved {:.2} GFLOP/s", flops / p50 * 1e-9);
    if let Some(p) = plan.plan.last_profile() {
        eprintln!("{}", p.table());
    }
    Ok(())
}

/// Frames/s under HOPformer's protocol at each batch size: one plan per batch size, each
/// timed iteration = write `batch` frames and their hand boxes, one submit, wait.
fn bench_batches(
    gpu: &Gpu,
    c: &HopformerConfig,
    batches: &[usize],
    iters: usize,
) -> hopgpu::Result<()> {
    let store = WeightStore::from_bytes(&c.name, &random_checkpoint(c, DType::F16, 1)?)?;
    let (r, l) = (synthetic_hand(Side::Right), synthetic_hand(Side::Left));
    let pool = TemplatePool::procedural()?;
    let model = Hopformer::load(gpu, &store, None, [&r, &l], &pool)?;
    let (w, h) = (456usize, 256usize);
    let image = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, 128])
    });
    let k = Intrinsics {
        fx: 300.0,
        fy: 300.0,
        cx: 228.0,
        cy: 128.0,
    };
    let n = &c.name;
    for &b in batches {
        let spec = PlanSpec {
            width: w,
            height: h,
            batch: b,
            protocol: Protocol::Hopformer {
                intrinsics: Some(k),
                hand_box_scale: 1.0,
            },
        };
        let plan = model.plan_with(gpu, &spec)?;
        let frames: Vec<Frame> = (0..b)
            .map(|i| Frame {
                image: &image,
                hands: [
                    Some([100.0 + i as f32, 60.0, 200.0, 180.0]),
                    if i % 4 == 3 {
                        None
                    } else {
                        Some([260.0, 50.0, 360.0, 170.0])
                    },
                ],
            })
            .collect();
        plan.set_frames(gpu, &frames)?;
        plan.plan.run(gpu)?; // warm-up
        let mut times = Vec::with_capacity(iters);
        for _ in 0..iters {
            let s = Instant::now();
            plan.set_frames(gpu, &frames)?;
            plan.plan.run(gpu)?;
            times.push(s.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let p50 = times[times.len() / 2];
        println!(
            "{n}_hopformer_protocol_batch{b} {:.2} frames/s ({:.1} ms per batch, {:.2} ms per frame, plan memory {:.1} MiB)",
            b as f64 / p50,
            p50 * 1e3,
            p50 * 1e3 / b as f64,
            plan.plan.peak_bytes() as f64 / 1048576.0
        );
    }
    Ok(())
}

fn main() -> hopgpu::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "quick");
    let gpu = Gpu::new()?;
    println!(
        "adapter {} ({:?})",
        gpu.adapter_name(),
        gpu.adapter_info().backend
    );
    bench(
        &gpu,
        &HopformerConfig::tiny(),
        if quick { 1 } else { 3 },
        if quick { 3 } else { 20 },
    )?;
    let batches: Vec<usize> = match args.iter().position(|a| a == "batches") {
        Some(i) => args
            .get(i + 1)
            .map(|v| v.split(',').filter_map(|x| x.parse().ok()).collect())
            .unwrap_or_default(),
        None => vec![1, 8, 32],
    };
    bench_batches(
        &gpu,
        &HopformerConfig::tiny(),
        &batches,
        if quick { 2 } else { 5 },
    )?;
    let full = HopformerConfig::full();
    if args.iter().any(|a| a == "full") {
        bench_batches(&gpu, &full, &[1], if quick { 1 } else { 3 })?;
        let cpu = gpu.adapter_info().device_type == wgpu::DeviceType::Cpu;
        let (warm, iters) = if cpu || quick { (1, 3) } else { (30, 300) };
        bench(&gpu, &full, warm, iters)?;
    } else {
        let (params, bytes) = size_of(&full, DType::F16);
        println!("full_params {params} count");
        println!("full_weights_f16 {:.3} GB", bytes as f64 / 1e9);
        println!(
            "full_flops {:.3} GFLOP per forward",
            forward_flops(&full) * 1e-9
        );
        println!(
            "full_flops_hopformer_protocol {:.3} GFLOP per forward (two hand crops; the paper: 1157)",
            forward_flops_with(&full, 2) * 1e-9
        );
        println!("full_latency skipped (pass `-- full` to run the full model)");
    }
    Ok(())
}
