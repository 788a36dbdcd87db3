//! hopgpu as a dependency: one HOPformer forward on an image and one EC-fit, through the
//! library's public API only (no code from the other examples). Everything it needs is in
//! the repository; it prints what it computed.
//!
//! `cargo run --release --example embed [-- IMAGE]` (default: the shipped sample image).
//!
//! The HOPformer weights here are random (`tiny`), as no trained checkpoint ships with the
//! library yet, and the hand model is the synthetic stand-in for MANO: in your application,
//! open your checkpoint with `WeightStore::open` and your MANO file with `ManoModel::open`.

use hopgpu::fit::{self, synthetic, FitConfig};
use hopgpu::gpu::DType;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::nn::WeightStore;
use hopgpu::object::{Category, TemplatePool};
use hopgpu::Gpu;

fn main() -> hopgpu::Result<()> {
    let image_path = std::env::args().nth(1).unwrap_or_else(|| {
        concat!(env!("CARGO_MANIFEST_DIR"), "/examples/infer/sample.png").into()
    });
    // One device per process: it holds the pipeline cache.
    let gpu = Gpu::new()?;
    println!("adapter: {}", gpu.adapter_name());

    // --- HOPformer: image → hands and object ---
    let config = HopformerConfig::tiny();
    let weights =
        WeightStore::from_bytes("random tiny", &random_checkpoint(&config, DType::F16, 0)?)?;
    let (right, left) = (synthetic_hand(Side::Right), synthetic_hand(Side::Left));
    let pool = TemplatePool::procedural()?;
    let model = Hopformer::load(&gpu, &weights, Some(&config), [&right, &left], &pool)?;
    let image = hopgpu::io::image::load_rgb(&image_path)?;
    let (w, h) = image.dimensions();
    // The crop (x0, y0, side) in pixels: here the centre square of the image.
    let side = w.min(h) as f32;
    let crop = ((w as f32 - side) / 2.0, (h as f32 - side) / 2.0, side);
    // A plan is compiled once per image size and crop; run it again for every new frame.
    let plan = model.plan(&gpu, w as usize, h as usize, crop)?;
    plan.set_image(&gpu, &image)?;
    plan.plan.run(&gpu)?; // one submit
    plan.check_finite(&gpu)?;
    let probs = plan.read(&gpu, plan.values.class_probs)?;
    let class = (0..probs.len())
        .max_by(|&a, &b| probs[a].total_cmp(&probs[b]))
        .unwrap_or(0);
    let right_verts = plan.read(&gpu, plan.values.hand_vertices[0])?;
    let object_t = plan.read(&gpu, plan.values.object_translation)?;
    println!(
        "HOPformer (random weights): class {} (p = {:.2}), right hand {} vertices, object at \
         ({:.3}, {:.3}, {:.3}) m",
        config.classes[class],
        probs[class],
        right_verts.len() / 3,
        object_t[0],
        object_t[1],
        object_t[2]
    );

    // --- EC-fit: masks + hand + contacts → posed object and hand ---
    // A synthetic sample (the stand-in hand grasping a mug); load yours with `fit::Sample::load`.
    let hand_model = synthetic_hand(Side::Right);
    let options = synthetic::SyntheticOptions {
        category: Category::Mug,
        seed: 1,
        hand_noise: false,
        contact_noise_m: 0.0,
    };
    let truth = synthetic::generate(&gpu, &hand_model, &options)?;
    let mut cfg = FitConfig {
        initialisations: 4,
        render_size: 64,
        ..FitConfig::hopgpu_tuned()
    };
    (cfg.stage1.steps, cfg.stage2.steps, cfg.stage3.steps) = (100, 50, 25);
    cfg.validate()?;
    let result = fit::fit(&gpu, &truth.sample, &hand_model, &cfg, &mut |p| {
        if p.step == p.steps {
            println!(
                "EC-fit stage {}: {} steps, loss {:.5}",
                p.stage, p.steps, p.loss
            );
        }
    })?;
    let error_mm = result
        .object_final
        .chunks_exact(3)
        .zip(truth.true_object.chunks_exact(3))
        .map(|(a, b)| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        })
        .sum::<f32>()
        / (result.object_final.len() / 3) as f32
        * 1e3;
    println!(
        "EC-fit: translation ({:.3}, {:.3}, {:.3}) m, scale {:.3}, mean object vertex error \
         {error_mm:.2} mm against the synthetic truth",
        result.translation[0], result.translation[1], result.translation[2], result.scale
    );
    Ok(())
}
