//! The frozen-backbone trainer end to end on a tiny fixed synthetic set: the whole loss's
//! gradient (head on the tape → output chain → loss → back) against central differences of
//! the loss the same plan computes, and a few hundred AdamW steps driving the loss down.

use crate::common::*;
use hopgpu::data::synthetic::FIXED_FOCAL_SCALE;
use hopgpu::data::{Generator, SynthConfig};
use hopgpu::gpu::DType;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::loss::TERM_COUNT;
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::protocol::Frame;
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::kernels::optim::{AdamWConfig, Schedule};
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;
use hopgpu::train::batch::{LabelRow, TokenSample};
use hopgpu::train::trainer::{cache_tokens, training_loss_weights, TrainConfig, Trainer};

const SIDE: usize = 64;

/// tiny with a 56-pixel object view (16 tokens) and the fixed synthetic camera.
fn config() -> HopformerConfig {
    let mut c = HopformerConfig::tiny();
    c.object_input = 56;
    c.head.object_tokens = 16;
    c.focal_length = (FIXED_FOCAL_SCALE * c.object_input as f64) as f32;
    c.validate().unwrap();
    c
}

struct Setup {
    store: WeightStore,
    model: Hopformer,
    samples: Vec<TokenSample>,
}

fn setup(n: usize) -> Setup {
    let g = gpu();
    let c = config();
    let bytes = random_checkpoint(&c, DType::F32, 41).unwrap();
    let store = WeightStore::from_bytes("random tiny", &bytes).unwrap();
    let hands = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let pool = TemplatePool::procedural().unwrap();
    let model = Hopformer::load(g, &store, None, [&hands[0], &hands[1]], &pool).unwrap();
    let gen = Generator::synthetic().unwrap();
    let cfg = SynthConfig {
        width: SIDE,
        height: SIDE,
        fixed_camera: true,

        plain_background: false,
        class_colours: false,
        close_framing: false,
        egocentric_hands: false,
    };
    let synth: Vec<_> = (0..n as u64)
        .map(|i| gen.sample(1000 + i, &cfg).unwrap())
        .collect();
    let frames: Vec<Frame> = synth
        .iter()
        .map(|s| Frame {
            image: &s.image,
            hands: s.labels.hand_boxes(),
        })
        .collect();
    let tokens = cache_tokens(g, &model, &frames, 4, &mut |_, _| {}).unwrap();
    let samples = synth
        .iter()
        .zip(tokens)
        .map(|(s, (o, h))| TokenSample {
            object_tokens: o,
            frame: hopgpu::kernels::preprocess::pack_rgb8(s.image.as_raw()),
            hand_tokens: h,
            hand_boxes: s.labels.hand_boxes(),
            labels: LabelRow::from_labels(&s.labels, SIDE as f32).unwrap(),
        })
        .collect();
    Setup {
        store,
        model,
        samples,
    }
}

/// Which backbones a test trains end to end.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Backbones {
    Frozen,
    Object,
    Hand,
}

fn train_config(lr: f32, steps: u32, k: usize, accumulation: usize, e2e: Backbones) -> TrainConfig {
    TrainConfig {
        batch: 4,
        accumulation,
        steps_per_submit: k,
        adamw: AdamWConfig::new(Schedule {
            lr_start: lr,
            lr_max: lr,
            lr_min: lr * 0.1,
            warmup: 0,
            total: steps.max(1),
        }),
        weight_decay: 0.0,
        loss: training_loss_weights(),
        frame_size: (e2e != Backbones::Frozen).then_some((SIDE, SIDE)),
        train_object_backbone: e2e == Backbones::Object,
        train_hand_backbone: e2e == Backbones::Hand,
    }
}

fn hand_tokens(s: &Setup) -> usize {
    s.samples[0].hand_tokens.len() / s.model.config.head.hand_dim
}

#[test]
fn whole_loss_gradient_matches_central_differences_of_the_plan_loss() {
    whole_loss_gradient(Backbones::Frozen);
}

#[test]
fn whole_loss_gradient_with_the_object_backbone_trained() {
    whole_loss_gradient(Backbones::Object);
}

#[test]
fn whole_loss_gradient_with_the_hand_backbone_trained() {
    whole_loss_gradient(Backbones::Hand);
}

fn whole_loss_gradient(e2e: Backbones) {
    let g = gpu();
    let s = setup(4);
    // lr 0: every submit evaluates the loss and its gradient at the same parameters.
    let tc = train_config(0.0, 1, 1, 1, e2e);
    let t = Trainer::new(g, &s.model, &s.store, hand_tokens(&s), tc, None).unwrap();
    let batch: Vec<&TokenSample> = s.samples.iter().collect();
    let total = |t: &Trainer| t.submit(g, &batch).unwrap()[0][TERM_COUNT] as f64;
    let base = g.download(&t.state.params).unwrap();
    let l0 = total(&t);
    assert!(l0.is_finite() && l0 > 0.0, "loss {l0}");
    let grads = t.read_grads(g).unwrap();
    assert!(grads.iter().all(|v| v.is_finite()));
    // The parameters with the largest gradients, one per segment for the 12 largest segments
    // (f32 losses: a relative check needs a gradient well above rounding).
    let mut picks: Vec<(f32, usize)> = t
        .table
        .segments()
        .iter()
        .map(|seg| {
            let (i, v) = grads[seg.offset..seg.offset + seg.numel()]
                .iter()
                .enumerate()
                .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .unwrap();
            (v.abs(), seg.offset + i)
        })
        .collect();
    picks.sort_by(|a, b| b.0.total_cmp(&a.0));
    let first_head = t
        .table
        .segment("head.hand_mlp.fc1.weight", 0)
        .unwrap()
        .offset;
    let fd_of = |indices: &[usize]| -> (Vec<f32>, Vec<f32>) {
        let (mut got, mut fd) = (Vec::new(), Vec::new());
        for &i in indices {
            let h = 1e-3f32 * base[i].abs().max(1.0);
            let mut p = base.clone();
            p[i] = base[i] + h;
            g.write(&t.state.params, &p).unwrap();
            let up = total(&t);
            p[i] = base[i] - h;
            g.write(&t.state.params, &p).unwrap();
            let down = total(&t);
            got.push(grads[i]);
            fd.push(((up - down) / (2.0 * h as f64)) as f32);
        }
        (got, fd)
    };
    let top: Vec<usize> = picks.iter().take(12).map(|p| p.1).collect();
    let (got, fd) = fd_of(&top);
    let e = rel_err(&got, &fd);
    assert!(
        e < 2e-2,
        "whole-loss gradient (trained backbones: {e2e:?}) vs central differences: \
         {e:.2e}\n{got:?}\n{fd:?}"
    );
    if e2e != Backbones::Frozen {
        // The trained backbone's own parameters, checked on their own: the 4 segments with
        // the largest gradients before the head's.
        let backbone: Vec<usize> = picks
            .iter()
            .filter(|p| p.1 < first_head)
            .take(4)
            .map(|p| p.1)
            .collect();
        assert_eq!(backbone.len(), 4, "{e2e:?}: the backbone has parameters");
        let (got, fd) = fd_of(&backbone);
        let e = rel_err(&got, &fd);
        assert!(
            e < 5e-2,
            "{e2e:?} backbone gradient vs central differences: {e:.2e}\n{got:?}\n{fd:?}"
        );
    }
}

#[test]
fn three_hundred_steps_cut_the_loss_by_a_factor_of_four() {
    let g = gpu();
    let s = setup(8);
    let (k, submits) = (10, 30);
    let t = Trainer::new(
        g,
        &s.model,
        &s.store,
        hand_tokens(&s),
        train_config(2e-3, (k * submits) as u32, k, 2, Backbones::Frozen),
        None,
    )
    .unwrap();
    let all: Vec<&TokenSample> = s.samples.iter().collect();
    // 2 micro-batches of 4 per step: each step sees the whole set of 8.
    let per_submit: Vec<&TokenSample> = (0..k).flat_map(|_| all.iter().copied()).collect();
    let mut first = 0.0;
    let mut last = 0.0;
    for i in 0..submits {
        let rows = t.submit(g, &per_submit).unwrap();
        let mean = rows.iter().map(|r| r[TERM_COUNT] as f64).sum::<f64>() / rows.len() as f64;
        assert!(mean.is_finite(), "submit {i}: loss {mean}");
        if i == 0 {
            first = rows[0][TERM_COUNT] as f64 + rows[1][TERM_COUNT] as f64;
        }
        last = rows[rows.len() - 2][TERM_COUNT] as f64 + rows[rows.len() - 1][TERM_COUNT] as f64;
    }
    assert!(
        last * 4.0 < first,
        "300 steps: loss {first:.4} → {last:.4}, less than a factor of 4"
    );
    assert_eq!(t.state.read_step(g).unwrap(), (k * submits) as u32);
}
