//! Long runs in one process: N consecutive `tiny` HOPformer forwards (default 1000) and M
//! consecutive EC-fit runs (default 100, on a small synthetic problem), measuring host memory
//! (resident set, from /proc/self/status) and device memory (the allocator's report) after the
//! first run and at the end, and whether every run's outputs are bit-identical to the first.
//!
//! `cargo bench --bench soak [-- quick]` (quick: 100 forwards, 10 fits). Reports; never asserts.

use std::time::Instant;

use hopgpu::fit::{self, synthetic, FitConfig};
use hopgpu::gpu::DType;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::nn::WeightStore;
use hopgpu::object::{Category, TemplatePool};
use hopgpu::Gpu;

/// Resident set size in KiB (Linux); 0 elsewhere.
fn rss_kib() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse().ok()))
        })
        .unwrap_or(0)
}

/// (host RSS MiB, device allocated MiB) now.
fn memory(gpu: &Gpu) -> (f64, f64) {
    let dev = gpu.memory_report().map_or(f64::NAN, |(a, _)| a as f64);
    (rss_kib() as f64 / 1024.0, dev / 1048576.0)
}

fn report(name: &str, first: (f64, f64), last: (f64, f64), runs: usize, differing: usize) {
    println!("{name}_runs {runs} count");
    println!("{name}_host_rss_after_first {:.1} MiB", first.0);
    println!("{name}_host_rss_after_last {:.1} MiB", last.0);
    println!("{name}_host_rss_growth {:.1} MiB", last.0 - first.0);
    println!("{name}_device_allocated_after_first {:.1} MiB", first.1);
    println!("{name}_device_allocated_after_last {:.1} MiB", last.1);
    println!("{name}_device_growth {:.1} MiB", last.1 - first.1);
    println!("{name}_runs_differing_from_the_first {differing} count");
}

fn forwards(gpu: &Gpu, n: usize) -> hopgpu::Result<()> {
    let c = HopformerConfig::tiny();
    let store = WeightStore::from_bytes("tiny", &random_checkpoint(&c, DType::F16, 1)?)?;
    let (r, l) = (synthetic_hand(Side::Right), synthetic_hand(Side::Left));
    let pool = TemplatePool::procedural()?;
    let model = Hopformer::load(gpu, &store, None, [&r, &l], &pool)?;
    let (w, h) = (456usize, 256usize);
    let plan = model.plan(gpu, w, h, (100.0, 0.0, 256.0))?;
    let image = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        image::Rgb([(x % 256) as u8, (y % 256) as u8, 128])
    });
    let outputs = |plan: &hopgpu::hopformer::model::InferencePlan| -> hopgpu::Result<Vec<u32>> {
        let v = &plan.values;
        let mut bits = Vec::new();
        for x in v
            .head
            .tokens
            .iter()
            .chain(&v.hand_vertices)
            .chain([&v.class_probs])
        {
            bits.extend(plan.read(gpu, *x)?.iter().map(|f| f.to_bits()));
        }
        Ok(bits)
    };
    let t = Instant::now();
    let (mut first, mut reference, mut differing) = ((0.0, 0.0), Vec::new(), 0);
    for i in 0..n {
        plan.set_image(gpu, &image)?;
        plan.plan.run(gpu)?;
        let bits = outputs(&plan)?;
        if i == 0 {
            first = memory(gpu);
            reference = bits;
        } else if bits != reference {
            differing += 1;
        }
    }
    report("tiny_forward", first, memory(gpu), n, differing);
    println!(
        "tiny_forward_mean {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
    Ok(())
}

fn fits(gpu: &Gpu, n: usize) -> hopgpu::Result<()> {
    let model = synthetic_hand(Side::Right);
    let opts = synthetic::SyntheticOptions {
        category: Category::Mug,
        seed: 3,
        hand_noise: false,
        contact_noise_m: 0.0,
    };
    let s = synthetic::generate(gpu, &model, &opts)?;
    let mut cfg = FitConfig {
        initialisations: 4,
        render_size: 48,
        steps_per_submit: 10,
        ..FitConfig::hopgpu_tuned()
    };
    cfg.stage1.steps = 20;
    cfg.stage2.steps = 20;
    cfg.stage3.steps = 10;
    let t = Instant::now();
    let (mut first, mut reference, mut differing) = ((0.0, 0.0), Vec::new(), 0);
    for i in 0..n {
        let r = fit::fit(gpu, &s.sample, &model, &cfg, &mut |_| {})?;
        let bits: Vec<u32> = [&r.stage2_params, &r.object_final, &r.hand_final]
            .into_iter()
            .flatten()
            .map(|x| x.to_bits())
            .collect();
        if i == 0 {
            first = memory(gpu);
            reference = bits;
        } else if bits != reference {
            differing += 1;
        }
    }
    report("fit", first, memory(gpu), n, differing);
    println!(
        "fit_mean {:.2} s (4 initialisations, 48 px window, 20/20/10 steps)",
        t.elapsed().as_secs_f64() / n as f64
    );
    Ok(())
}

fn main() -> hopgpu::Result<()> {
    let quick = std::env::args().any(|a| a == "quick");
    let gpu = Gpu::new()?;
    println!("adapter {}", gpu.adapter_name());
    forwards(&gpu, if quick { 100 } else { 1000 })?;
    fits(&gpu, if quick { 10 } else { 100 })?;
    Ok(())
}
