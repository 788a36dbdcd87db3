//! Training throughput (samples/s) of the trainer with frozen backbones, with the object
//! backbone, the hand backbone or both trained end to end, and the backbone token cache's
//! images/s, on the current adapter, for `tiny-synthetic` (the embedded default's config:
//! 56-pixel object view, 16 object tokens) and `tiny` (224 px, 256 tokens, the same widths;
//! its object backbone cannot train end to end: its grid is interpolated).
//!
//! `name value unit` lines, the adapter first. `cargo bench --bench train [-- quick] [-- batches
//! 8,32]`; `HOPGPU_PROFILE=1` adds the slowest kernels of one step.

use std::time::Instant;

use hopgpu::data::synthetic::FIXED_FOCAL_SCALE;
use hopgpu::data::{Generator, SynthConfig};
use hopgpu::gpu::{DType, Gpu};
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::protocol::Frame;
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::kernels::optim::{AdamWConfig, Schedule};
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;
use hopgpu::train::batch::{LabelRow, TokenSample};
use hopgpu::train::trainer::{cache_tokens, training_loss_weights, TrainConfig, Trainer};

fn main() -> hopgpu::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let quick = args.iter().any(|a| a == "quick");
    let batches: Vec<usize> = args
        .iter()
        .position(|a| a == "batches")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_else(|| if quick { vec![8] } else { vec![8, 32] });
    let gpu = Gpu::new()?;
    println!("adapter: {}", gpu.adapter_info().name);
    let mut tiny = HopformerConfig::tiny();
    tiny.focal_length = (FIXED_FOCAL_SCALE * tiny.object_input as f64) as f32;
    let hands = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let pool = TemplatePool::procedural()?;
    let gen = Generator::synthetic()?;
    let side = 224;
    let cfg = SynthConfig {
        width: side,
        height: side,
        fixed_camera: true,
        plain_background: true,
        class_colours: true,
        close_framing: true,
        egocentric_hands: true,
    };
    let n = 32;
    let synth: Vec<_> = (0..n as u64)
        .map(|i| gen.sample(i, &cfg))
        .collect::<hopgpu::Result<_>>()?;
    for c in [HopformerConfig::tiny_synthetic(), tiny] {
        let bytes = random_checkpoint(&c, DType::F32, 0)?;
        let store = WeightStore::from_bytes("random", &bytes)?;
        let model = Hopformer::load(&gpu, &store, None, [&hands[0], &hands[1]], &pool)?;
        let frames: Vec<Frame> = synth
            .iter()
            .map(|s| Frame {
                image: &s.image,
                hands: s.labels.hand_boxes(),
            })
            .collect();
        let t0 = Instant::now();
        let tokens = cache_tokens(&gpu, &model, &frames, 16, &mut |_, _| {})?;
        let cache = n as f64 / t0.elapsed().as_secs_f64();
        let samples: Vec<TokenSample> = synth
            .iter()
            .zip(tokens)
            .map(|(s, (o, h))| {
                Ok(TokenSample {
                    object_tokens: o,
                    frame: hopgpu::kernels::preprocess::pack_rgb8(s.image.as_raw()),
                    hand_tokens: h,
                    hand_boxes: s.labels.hand_boxes(),
                    labels: LabelRow::from_labels(&s.labels, side as f32)?,
                })
            })
            .collect::<hopgpu::Result<_>>()?;
        let ht = samples[0].hand_tokens.len() / c.head.hand_dim;
        println!("{}_token_cache {cache:.1} images/s", c.name);
        let modes = [
            ("frozen", false, false),
            ("object", true, false),
            ("hand", false, true),
            ("both", true, true),
        ];
        for (&b, (mode, object, hand)) in batches.iter().flat_map(|b| modes.map(|m| (b, m))) {
            if object && c.object_backbone.image_size != c.object_input {
                continue;
            }
            let k = 4;
            let tc = TrainConfig {
                batch: b,
                accumulation: 1,
                steps_per_submit: k,
                adamw: AdamWConfig::new(Schedule {
                    lr_start: 1e-4,
                    lr_max: 1e-4,
                    lr_min: 1e-4,
                    warmup: 0,
                    total: 1000,
                }),
                weight_decay: 0.0,
                loss: training_loss_weights(),
                frame_size: (object || hand).then_some((side, side)),
                train_object_backbone: object,
                train_hand_backbone: hand,
            };
            let t = Trainer::new(&gpu, &model, &store, ht, tc, None)?;
            let batch: Vec<&TokenSample> = (0..t.samples_per_submit())
                .map(|i| &samples[i % n])
                .collect();
            t.submit(&gpu, &batch)?; // warm-up
            let reps = if quick { 1 } else { 3 };
            let t0 = Instant::now();
            for _ in 0..reps {
                t.submit(&gpu, &batch)?;
            }
            let secs = t0.elapsed().as_secs_f64() / reps as f64;
            println!(
                "{}_train_batch{b}_{mode} {:.1} samples/s ({:.0} ms/step, {} dispatches per {k}-step submit)",
                c.name,
                (b * k) as f64 / secs,
                secs * 1e3 / k as f64,
                t.dispatch_count()
            );
            if let Some(p) = t.last_profile() {
                println!("{}", p.table());
            }
        }
    }
    Ok(())
}
