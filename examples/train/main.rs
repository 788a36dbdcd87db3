//! Trains HOPformer on the GPU — the head, and the backbones end to end or frozen — on
//! synthetic renders (or a synthetic dataset folder), with periodic held-out evaluation. See
//! `--help`.

mod plot;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::data::{read_index, read_sample, Generator, Labels, SynthConfig};
use hopgpu::gpu::{DType, Gpu};
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::loss::{TERMS, TERM_COUNT};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::protocol::Frame;
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::kernels::optim::{AdamWConfig, Schedule};
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;
use hopgpu::train::batch::{LabelRow, TokenSample};
use hopgpu::train::checkpoint::{self, Progress};
use hopgpu::train::evaluate::{
    evaluate_model, evaluate_predictions, markdown, mean_pose_predictions, named_classes,
    EvalSample, EvalTable,
};
use hopgpu::train::trainer::{
    cache_tokens, head_layout, model_bytes, training_loss_weights, TrainConfig, Trainer,
};

const USAGE: &str = "\
usage: train [--train N] [--val N] [--seed S] [--size PX] [--data DIR] [--steps N]
             [--batch B] [--accumulation A] [--steps-per-submit K] [--lr LR] [--warmup W]
             [--weight-decay L] [--backbone both|object|hand|frozen] [--full-scenes]
             [--loss NAME=W]
             [--eval-every N] [--out DIR] [--resume]

Trains the `tiny-synthetic` HOPformer (tiny, 56-px object view, the synthetic generator's
fixed camera) on the GPU under HOPformer's input protocol (the centre square as the object
view, one view per hand cut from the sample's hand box): the head and, by default, both
backbones (DINOv2 and WiLoR's ViT, its MANO query tokens frozen) end to end; a frozen
backbone's tokens are computed once per image. K AdamW steps (warm-up + cosine) run per
submit. Training data: N renders of the synthetic generator (seeds from S; the easy scenes
unless --full-scenes), or a dataset folder written by
`synth_data --fixed-camera`. The held-out set (renders from seed S + 1) is
scored with the paper's metrics for the trained model, its random initialisation and a
constant mean-pose predictor.

Writes into DIR: model.safetensors (the trained checkpoint: `infer --weights`), checkpoint.safetensors
(optimiser state: --resume continues it), losses.json and losses.png (the loss curve),
eval.json and eval.md (the held-out table, at every evaluation), train.json (the command's settings
and throughput).

  --train N            training renders (default 2000)
  --val N              held-out renders (default 200)
  --seed S             seed of the data, the initialisation and the shuffling (default 0)
  --size PX            square image side of the renders (default 224)
  --data DIR           train on a synthetic dataset folder instead of fresh renders
  --steps N            optimisation steps (default 3000)
  --batch B            samples per micro-batch (default 32)
  --accumulation A     micro-batches per step (default 1)
  --steps-per-submit K steps recorded per submit (default 10)
  --lr LR              peak learning rate (default 1e-3)
  --warmup W           warm-up steps (default 100)
  --weight-decay L     AdamW's decoupled weight decay on weight matrices (default 0.01)
  --backbone B         which backbones train with the head: both (default), object, hand,
                       or frozen (the head only, on cached tokens)
  --eval-every N       evaluate every N steps (default: steps / 4; 0 = only at the end)
  --full-scenes        render the generator's full variety: random backgrounds, object colours
                       and framing (default: plain grey background, per-class object colours,
                       close framing — the embedded default's data)
  --object-input PX    object view side (default 56; a multiple of 14)
  --out DIR            output folder (default out/train)
  --loss NAME=W        set one loss term's weight (repeatable; names as in losses.json's
                       terms, e.g. object/class=2; defaults: JointTransformer's, class 1)
  --resume             continue from DIR/checkpoint.safetensors (same settings)";

struct Args {
    train: usize,
    val: usize,
    seed: u64,
    size: usize,
    data: Option<PathBuf>,
    steps: usize,
    batch: usize,
    accumulation: usize,
    k: usize,
    lr: f32,
    warmup: u32,
    weight_decay: f32,
    eval_every: Option<usize>,
    train_object: bool,
    train_hand: bool,
    full_scenes: bool,
    object_input: Option<usize>,
    out: PathBuf,
    resume: bool,
    loss: Vec<(String, f32)>,
}

fn parse(args: &[String]) -> Result<Option<Args>, String> {
    let mut a = Args {
        train: 2000,
        val: 200,
        seed: 0,
        size: 224,
        data: None,
        steps: 3000,
        batch: 32,
        accumulation: 1,
        k: 10,
        lr: 1e-3,
        warmup: 100,
        weight_decay: 0.01,
        eval_every: None,
        train_object: true,
        train_hand: true,
        full_scenes: false,
        object_input: None,
        out: PathBuf::from("out/train"),
        resume: false,
        loss: Vec::new(),
    };
    let mut i = 0;
    while i < args.len() {
        let flag = args[i].as_str();
        match flag {
            "--help" | "-h" => return Ok(None),
            "--resume" => {
                a.resume = true;
                i += 1;
                continue;
            }
            "--full-scenes" => {
                a.full_scenes = true;
                i += 1;
                continue;
            }
            _ => {}
        }
        let v = args
            .get(i + 1)
            .ok_or_else(|| format!("{flag} needs a value"))?;
        fn num<T: std::str::FromStr>(flag: &str, v: &str) -> Result<T, String> {
            v.parse()
                .map_err(|_| format!("{flag}: `{v}` is not a valid number"))
        }
        match flag {
            "--train" => a.train = num(flag, v)?,
            "--val" => a.val = num(flag, v)?,
            "--seed" => a.seed = num(flag, v)?,
            "--size" => a.size = num(flag, v)?,
            "--data" => a.data = Some(PathBuf::from(v)),
            "--steps" => a.steps = num(flag, v)?,
            "--batch" => a.batch = num(flag, v)?,
            "--accumulation" => a.accumulation = num(flag, v)?,
            "--steps-per-submit" => a.k = num(flag, v)?,
            "--lr" => a.lr = num(flag, v)?,
            "--warmup" => a.warmup = num(flag, v)?,
            "--weight-decay" => a.weight_decay = num(flag, v)?,
            "--eval-every" => a.eval_every = Some(num(flag, v)?),
            "--object-input" => a.object_input = Some(num(flag, v)?),
            "--backbone" => {
                (a.train_object, a.train_hand) = match v.as_str() {
                    "both" => (true, true),
                    "object" => (true, false),
                    "hand" => (false, true),
                    "frozen" => (false, false),
                    _ => {
                        return Err(format!(
                            "--backbone: `{v}` is not both, object, hand or frozen"
                        ))
                    }
                }
            }
            "--out" => a.out = PathBuf::from(v),
            "--loss" => {
                let (name, w) = v
                    .split_once('=')
                    .ok_or_else(|| format!("--loss: `{v}` is not NAME=WEIGHT"))?;
                a.loss.push((name.to_string(), num(flag, w)?));
            }
            _ => return Err(format!("unknown argument `{flag}`")),
        }
        i += 2;
    }
    if a.train == 0 || a.val == 0 || a.steps == 0 {
        return Err("--train, --val and --steps must be at least 1".into());
    }
    if a.k == 0 || a.steps % a.k != 0 {
        return Err(format!(
            "--steps {} must be a multiple of --steps-per-submit {}",
            a.steps, a.k
        ));
    }
    Ok(Some(a))
}

/// A tiny xorshift for the epoch shuffles (deterministic from the seed).
struct Shuffle(u64);
impl Shuffle {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn permutation(&mut self, n: usize) -> Vec<usize> {
        let mut p: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            p.swap(i, (self.next() % (i as u64 + 1)) as usize);
        }
        p
    }
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), String> {
    std::fs::write(path, bytes).map_err(|e| format!("{}: {e}", path.display()))
}

fn render(
    gen: &Generator,
    n: usize,
    seed: u64,
    size: usize,
    easy: bool,
) -> Result<Vec<(image::RgbImage, Labels)>, String> {
    let cfg = SynthConfig {
        width: size,
        height: size,
        fixed_camera: true,
        plain_background: easy,
        class_colours: easy,
        close_framing: easy,
        egocentric_hands: easy,
    };
    let t0 = Instant::now();
    let mut out = Vec::with_capacity(n);
    for i in 0..n as u64 {
        let s = gen
            .sample(hopgpu::data::synthetic::sample_seed(seed, i), &cfg)
            .map_err(err)?;
        out.push((s.image, s.labels));
        if (i + 1) % 200 == 0 || i + 1 == n as u64 {
            eprint!(
                "\r  rendered {}/{n} ({:.0} img/s)",
                i + 1,
                (i + 1) as f64 / t0.elapsed().as_secs_f64()
            );
        }
    }
    eprintln!();
    Ok(out)
}

/// The random initialisation with every camera head's scale bias set to the scale of a scene at
/// the generator's mean depth, `s₀ = 2f / (res · 0.575 m)` (HMR-style mean-camera init): with a
/// scale near 0 the translation's depth sits at the 0.1 clamp, where its gradient is zero.
fn with_camera_prior(random: &WeightStore, c: &HopformerConfig) -> WeightStore {
    let s0 = 2.0 * c.focal_length / (c.object_input as f32 * 0.575);
    let (source, mut tensors, meta) = random.clone().into_parts();
    for head in ["right_cam", "left_cam", "object_cam"] {
        if let Some(t) = tensors.get_mut(&format!("head.heads.{head}.fc2.bias")) {
            let mut v = t.to_f32();
            v[0] = s0;
            t.bytes = v.iter().flat_map(|x| x.to_le_bytes()).collect();
            t.dtype = DType::F32;
        }
    }
    WeightStore::from_tensors(&source, tensors, meta)
}

fn read_folder(dir: &Path) -> Result<Vec<(image::RgbImage, Labels)>, String> {
    let index = read_index(dir).map_err(err)?;
    index
        .samples
        .iter()
        .map(|n| {
            read_sample(dir, n)
                .map(|s| (s.image, s.labels))
                .map_err(err)
        })
        .collect()
}

fn run(a: Args) -> Result<(), String> {
    std::fs::create_dir_all(&a.out).map_err(|e| format!("{}: {e}", a.out.display()))?;
    let gpu = Gpu::new().map_err(err)?;
    eprintln!("adapter: {}", gpu.adapter_info().name);
    let mut config = HopformerConfig::tiny_synthetic();
    if let Some(px) = a.object_input {
        // Another object-view size: the native grid, the token count and the focal follow.
        let c = &mut config;
        c.object_input = px;
        c.object_backbone.image_size = px;
        let g = px / c.object_backbone.patch_size;
        c.head.object_tokens = g * g;
        c.focal_length = (hopgpu::data::synthetic::FIXED_FOCAL_SCALE * px as f64) as f32;
        c.validate().map_err(err)?;
    }
    let init_bytes = random_checkpoint(&config, DType::F32, a.seed).map_err(err)?;
    let random = WeightStore::from_bytes("random initialisation", &init_bytes).map_err(err)?;
    let init = with_camera_prior(&random, &config);
    let hands = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let pool = TemplatePool::procedural().map_err(err)?;
    let model = Hopformer::load(&gpu, &random, None, [&hands[0], &hands[1]], &pool).map_err(err)?;
    let gen = Generator::synthetic().map_err(err)?;
    let pool_names: Vec<String> = pool
        .templates
        .iter()
        .map(|t| t.category.name().to_string())
        .collect();
    if pool_names != config.classes {
        return Err("the generator's classes differ from the model's".into());
    }
    // Data.
    eprintln!("data:");
    let train = match &a.data {
        Some(d) => read_folder(d)?,
        None => render(&gen, a.train, a.seed, a.size, !a.full_scenes)?,
    };
    let val = render(
        &gen,
        a.val,
        a.seed + 1,
        train[0].0.width() as usize,
        !a.full_scenes,
    )?;
    let side = train[0].0.width();
    if let Some((i, _)) = train
        .iter()
        .enumerate()
        .find(|(_, s)| s.0.dimensions() != (side, side) || s.1.intrinsics != train[0].1.intrinsics)
    {
        return Err(format!(
            "training sample {i}: every image must be a {side}×{side} square with the first's \
             camera (render the folder with `synth_data --fixed-camera`)"
        ));
    }
    let t0 = Instant::now();
    let frames: Vec<Frame> = train
        .iter()
        .map(|(im, l)| Frame {
            image: im,
            hands: l.hand_boxes(),
        })
        .collect();
    let tokens = cache_tokens(&gpu, &model, &frames, 16, &mut |d, n| {
        if d % 160 == 0 || d == n {
            eprint!(
                "\r  backbone tokens {d}/{n} ({:.1} img/s)",
                d as f64 / t0.elapsed().as_secs_f64()
            );
        }
    })
    .map_err(err)?;
    eprintln!();
    let cache_rate = train.len() as f64 / t0.elapsed().as_secs_f64();
    let samples: Vec<TokenSample> = train
        .iter()
        .zip(tokens)
        .map(|((im, l), (o, h))| {
            Ok(TokenSample {
                object_tokens: o,
                frame: if a.train_object || a.train_hand {
                    hopgpu::kernels::preprocess::pack_rgb8(im.as_raw())
                } else {
                    Vec::new()
                },
                hand_tokens: h,
                hand_boxes: l.hand_boxes(),
                labels: LabelRow::from_labels(l, side as f32).map_err(err)?,
            })
        })
        .collect::<Result<_, String>>()?;
    // The job.
    let tc = TrainConfig {
        batch: a.batch,
        accumulation: a.accumulation,
        steps_per_submit: a.k,
        adamw: AdamWConfig::new(Schedule {
            lr_start: a.lr * 0.01,
            lr_max: a.lr,
            lr_min: a.lr * 0.01,
            warmup: a.warmup.min(a.steps as u32),
            total: a.steps as u32,
        }),
        weight_decay: a.weight_decay,
        loss: {
            let mut w = training_loss_weights();
            for (name, v) in &a.loss {
                w.set(name, *v).map_err(err)?;
            }
            w
        },
        frame_size: (a.train_object || a.train_hand).then_some((side as usize, side as usize)),
        train_object_backbone: a.train_object,
        train_hand_backbone: a.train_hand,
    };
    let ckpt = a.out.join("checkpoint.safetensors");
    let (resume, mut progress) = if a.resume {
        let (_, groups) =
            head_layout(&config, a.weight_decay, a.train_object, a.train_hand).map_err(err)?;
        let (s, p) = checkpoint::load(&ckpt, &gpu, &tc.optimiser(), &groups).map_err(err)?;
        (Some(s), p)
    } else {
        (
            None,
            Progress {
                seed: a.seed,
                epoch: 0,
                cursor: 0,
            },
        )
    };
    let hand_tokens = samples[0].hand_tokens.len() / config.head.hand_dim;
    let t1 = Instant::now();
    let trainer = Trainer::new(&gpu, &model, &init, hand_tokens, tc, resume).map_err(err)?;
    eprintln!(
        "plan: {} trainable parameters, compiled in {:.1} s",
        trainer.table.parameter_count(),
        t1.elapsed().as_secs_f64()
    );
    let mut step = trainer.state.read_step(&gpu).map_err(err)? as usize;
    let per_submit = trainer.samples_per_submit();
    let mut shuffle = Shuffle(progress.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let mut order = shuffle.permutation(samples.len());
    for _ in 0..progress.epoch {
        order = shuffle.permutation(samples.len());
    }
    let curve_path = a.out.join("losses.json");
    let mut curve: Vec<serde_json::Value> = if a.resume {
        std::fs::read_to_string(&curve_path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default()
    } else {
        Vec::new()
    };
    // Baselines, once: the random initialisation and the constant mean-pose predictor.
    let val_samples: Vec<EvalSample> = val
        .iter()
        .map(|(im, l)| EvalSample {
            image: im,
            labels: l,
        })
        .collect();
    let train_labels: Vec<&Labels> = train.iter().map(|s| &s.1).collect();
    let random_table = evaluate_model(&gpu, &model, &val_samples, 16).map_err(err)?;
    let classes = named_classes(&pool, &config.classes).map_err(err)?;
    let mean_preds = mean_pose_predictions(
        &train_labels,
        &val_samples,
        [&hands[0], &hands[1]],
        &classes,
    )
    .map_err(err)?;
    let mean_table = evaluate_predictions(&mean_preds, &val_samples, &classes).map_err(err)?;
    let eval_every = a.eval_every.unwrap_or((a.steps / 4).max(a.k));
    let started = Instant::now();
    let start_step = step;
    let mut evals: Vec<(usize, EvalTable)> = Vec::new();
    while step < a.steps {
        let mut batch = Vec::with_capacity(per_submit);
        while batch.len() < per_submit {
            if progress.cursor as usize >= order.len() {
                progress.epoch += 1;
                progress.cursor = 0;
                order = shuffle.permutation(samples.len());
            }
            batch.push(&samples[order[progress.cursor as usize]]);
            progress.cursor += 1;
        }
        let rows = trainer.submit(&gpu, &batch).map_err(err)?;
        step += a.k;
        let mean = |i: usize| rows.iter().map(|r| r[i] as f64).sum::<f64>() / rows.len() as f64;
        let total = mean(TERM_COUNT);
        if !total.is_finite() {
            return Err(format!(
                "step {step}: the loss is {total}; stopping (lower --lr?)"
            ));
        }
        let mut terms = serde_json::Map::new();
        for (i, name) in TERMS.iter().enumerate() {
            terms.insert(name.to_string(), mean(i).into());
        }
        curve.push(serde_json::json!({"step": step, "total": total, "terms": terms}));
        let done = step - start_step;
        let rate = (done * a.batch * a.accumulation) as f64 / started.elapsed().as_secs_f64();
        let eta = (a.steps - step) as f64 * a.batch as f64 * a.accumulation as f64 / rate;
        eprint!(
            "\rstep {step}/{} loss {total:.4} epoch {} · {rate:.0} samples/s · ETA {:.0} s   ",
            a.steps, progress.epoch, eta
        );
        let last = step >= a.steps;
        if last || (eval_every > 0 && step % eval_every == 0) {
            eprintln!();
            let head = trainer.head_tensors(&gpu).map_err(err)?;
            let note = format!(
                "trained by hopgpu's examples/train on synthetic renders (seed {}, {} samples, {step} steps); not the paper's checkpoint",
                a.seed,
                samples.len()
            );
            let bytes = model_bytes(&random, &head, &config, &note).map_err(err)?;
            write(&a.out.join("model.safetensors"), &bytes)?;
            checkpoint::save(&ckpt, &gpu, &trainer.state, &progress).map_err(err)?;
            write(
                &curve_path,
                serde_json::to_string_pretty(&curve)
                    .map_err(err)?
                    .as_bytes(),
            )?;
            plot::loss_png(&curve, &a.out.join("losses.png")).map_err(err)?;
            let store = WeightStore::from_bytes("trained", &bytes).map_err(err)?;
            let trained =
                Hopformer::load(&gpu, &store, None, [&hands[0], &hands[1]], &pool).map_err(err)?;
            let table = evaluate_model(&gpu, &trained, &val_samples, 16).map_err(err)?;
            evals.push((step, table.clone()));
            let md = markdown(&[
                (&format!("trained ({step} steps)"), &table),
                ("random weights", &random_table),
                ("constant mean pose", &mean_table),
            ]);
            eprintln!("{md}");
            write(&a.out.join("eval.md"), md.as_bytes())?;
            let json = serde_json::json!({
                "held_out_samples": val.len(),
                "trained": table,
                "random_weights": random_table,
                "mean_pose": mean_table,
                "history": evals.iter().map(|(s, t)| serde_json::json!({"step": s, "table": t})).collect::<Vec<_>>(),
            });
            write(
                &a.out.join("eval.json"),
                serde_json::to_string_pretty(&json).map_err(err)?.as_bytes(),
            )?;
        }
    }
    let secs = started.elapsed().as_secs_f64();
    let info = serde_json::json!({
        "adapter": gpu.adapter_info().name,
        "config": config.name,
        "train_samples": samples.len(),
        "held_out_samples": val.len(),
        "seed": a.seed,
        "steps": a.steps,
        "batch": a.batch,
        "accumulation": a.accumulation,
        "steps_per_submit": a.k,
        "lr": a.lr,
        "warmup": a.warmup,
        "weight_decay": a.weight_decay,
        "backbone_tokens_images_per_s": cache_rate,
        "training_samples_per_s": ((step - start_step) * a.batch * a.accumulation) as f64 / secs.max(1e-9),
        "training_seconds": secs,
    });
    write(
        &a.out.join("train.json"),
        serde_json::to_string_pretty(&info).map_err(err)?.as_bytes(),
    )?;
    eprintln!("wrote {}", a.out.display());
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let a = match parse(&args) {
        Ok(Some(a)) => a,
        Ok(None) => {
            println!("{USAGE}");
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            eprintln!("train: {e}\n\n{USAGE}");
            return ExitCode::from(2);
        }
    };
    match run(a) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("\ntrain: {e}");
            ExitCode::FAILURE
        }
    }
}
