//! The synthetic EC-fit benchmark: samples from the synthetic hand and the template pool, fitted
//! with the default configuration (8 initialisations, 250/500/500 steps). Per sample and on
//! average: object vertex error after stage 1 and at the end (the paper's "Pose L2 error"),
//! MRRPE, CDev, mask IoU, hand error, seconds — noise-free (exact hand, exact contacts) and
//! noisy (hand initialisation perturbed by 10–20 mm and 10°, contacts moved up to 5 mm).
//! `cargo bench --bench fit [-- quick] [-- samples N] [-- preset ecfit-epic|hopgpu-tuned|both]`
//! (default both: each preset's figures, on the same samples).

use hopgpu::fit::synthetic::{self, Evaluation, SyntheticOptions};
use hopgpu::fit::{self, FitConfig};
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::object::Category;
use hopgpu::Gpu;

fn main() -> hopgpu::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "quick");
    let samples = args
        .iter()
        .position(|a| a == "samples")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(if quick { 2 } else { 5 });
    let gpu = Gpu::new()?;
    println!(
        "adapter {} ({:?})",
        gpu.adapter_name(),
        gpu.adapter_info().backend
    );
    let preset = args
        .iter()
        .position(|a| a == "preset")
        .and_then(|i| args.get(i + 1))
        .map_or("both", String::as_str);
    let presets: Vec<&str> = match preset {
        "both" => vec!["ecfit-epic", "hopgpu-tuned"],
        p => vec![p],
    };
    for name in presets {
        let mut cfg = FitConfig::preset(name)?;
        if quick {
            cfg.stage1.steps = 100;
            cfg.stage2.steps = 100;
            cfg.stage3.steps = 100;
        }
        println!("preset {name}");
        bench(&gpu, &cfg, samples)?;
    }
    Ok(())
}

fn bench(gpu: &Gpu, cfg: &FitConfig, samples: usize) -> hopgpu::Result<()> {
    println!(
        "config {} initialisations, steps {}/{}/{}, render {} px, {} steps per submit",
        cfg.initialisations,
        cfg.stage1.steps,
        cfg.stage2.steps,
        cfg.stage3.steps,
        cfg.render_size,
        cfg.steps_per_submit
    );
    let model = synthetic_hand(Side::Right);
    let cats = [
        Category::Mug,
        Category::Bottle,
        Category::Can,
        Category::Bowl,
        Category::Cup,
    ];
    for (label, noisy) in [("noise_free", false), ("noisy", true)] {
        let mut all: Vec<Evaluation> = Vec::new();
        for i in 0..samples {
            let opts = SyntheticOptions {
                category: cats[i % cats.len()].clone(),
                seed: 100 + i as u64,
                hand_noise: noisy,
                contact_noise_m: if noisy { 0.005 } else { 0.0 },
            };
            let s = synthetic::generate(gpu, &model, &opts)?;
            let r = fit::fit(gpu, &s.sample, &model, cfg, &mut |_| {})?;
            let e = synthetic::evaluate(gpu, &s, &r, &model)?;
            println!(
                "fit_{label}_{i}_{} stage1 {:.2} mm final {:.2} mm mrrpe {:.2} mm cdev {:.2} mm iou {:.3} hand {:.2}->{:.2} mm pen {:.2} mm {:.2} cm3 {:.1} s ({} contacts, best init {})",
                opts.category.name(),
                e.object_error_stage1_mm,
                e.object_error_mm,
                e.mrrpe_mm,
                e.cdev_mm,
                e.mask_iou,
                e.hand_error_initial_mm,
                e.hand_error_mm,
                e.penetration_depth_mm,
                e.penetration_volume_cm3,
                e.seconds,
                s.sample.contacts.len(),
                r.init_names[r.best]
            );
            all.push(e);
        }
        let mean = |f: fn(&Evaluation) -> f64| all.iter().map(f).sum::<f64>() / all.len() as f64;
        println!(
            "fit_{label}_mean_object_error_stage1 {:.2} mm",
            mean(|e| e.object_error_stage1_mm)
        );
        println!(
            "fit_{label}_mean_object_error {:.2} mm",
            mean(|e| e.object_error_mm)
        );
        println!("fit_{label}_mean_mrrpe {:.2} mm", mean(|e| e.mrrpe_mm));
        println!("fit_{label}_mean_cdev {:.2} mm", mean(|e| e.cdev_mm));
        println!("fit_{label}_mean_mask_iou {:.3}", mean(|e| e.mask_iou));
        println!(
            "fit_{label}_mean_hand_error {:.2} mm",
            mean(|e| e.hand_error_mm)
        );
        println!(
            "fit_{label}_mean_penetration_depth {:.2} mm",
            mean(|e| e.penetration_depth_mm)
        );
        println!(
            "fit_{label}_mean_penetration_volume {:.2} cm3",
            mean(|e| e.penetration_volume_cm3)
        );
        println!(
            "fit_{label}_mean_seconds_per_sample {:.1} s",
            mean(|e| e.seconds)
        );
    }
    Ok(())
}
