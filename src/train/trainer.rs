//! HOPformer training: with the backbones frozen (the mode JointTransformer trains its head
//! in) their tokens are computed once per image ([`cache_tokens`]) and the head is trained on
//! them; either backbone can instead be trained end to end from the frames (the object view cut
//! on the GPU from the centre square, the hand views from each sample's hand boxes — HOPformer's
//! protocol, as inference's `Protocol::Hopformer` with [`HAND_BOX_SCALE`]). One plan records `steps_per_submit` optimisation steps of
//! `accumulation` micro-batches each — head forward on the [`Tape`], the output chain
//! (`train::outputs`), the loss (`hopformer::loss`), the chain's backward, the tape's backward
//! into the flat gradient tensor, and AdamW with its schedule — and one submit runs them all;
//! the loss terms are read back once per submit.

use super::batch::{BatchTensors, TokenSample};
use super::head::{head_table, record_head};
use super::outputs::{self, OutputChain};
use super::params::ParamTable;
use super::tape::{ParamViews, Tape};
use super::AdamWState;
use crate::error::{Error, Result};
use crate::gpu::{Gpu, Plan, PlanBuilder, Tensor, Value};
use crate::hopformer::loss::{self, LossWeights, TERM_COUNT};
use crate::hopformer::model::{Hopformer, HopformerConfig};
use crate::hopformer::protocol::{Frame, PlanSpec, Protocol};
use crate::kernels::elementwise;
use crate::kernels::layout::{self, CopyDesc};
use crate::kernels::optim::{AdamWConfig, ParamGroup};
use crate::kernels::preprocess::{self, pack_boxes, BoxCrop, BoxCropDesc, BOX_WORDS};
use crate::nn::WeightStore;

/// Prefix of the head's tensors in a HOPformer checkpoint.
pub const HEAD_PREFIX: &str = "head.";

/// The loss weights training uses by default: JointTransformer's, with the object's class
/// cross-entropy (1) and geodesic rotation (1) terms of the paper added, and the terms the
/// output chain cannot compute yet set to 0 — `object/kp2d`, `object/kp3d`, `cd/ro`, `cd/lo`
/// (they need the labelled class's template per sample; see `train::outputs`).
pub fn training_loss_weights() -> LossWeights {
    let mut w = LossWeights::joint_transformer();
    for (name, v) in [
        ("object/class", 1.0),
        ("object/rot_geodesic", 1.0),
        ("object/kp2d", 0.0),
        ("object/kp3d", 0.0),
        ("cd/ro", 0.0),
        ("cd/lo", 0.0),
    ] {
        w.set(name, v).expect("a loss term");
    }
    w
}

/// How a run trains.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    /// Samples per micro-batch B.
    pub batch: usize,
    /// Micro-batches whose gradients are summed per optimisation step (AdamW's `grad_scale`
    /// is set to 1 / this).
    pub accumulation: usize,
    /// Optimisation steps recorded per submit K.
    pub steps_per_submit: usize,
    /// AdamW and its schedule.
    pub adamw: AdamWConfig,
    /// Weight decay of the weight matrices (biases and norms get none).
    pub weight_decay: f32,
    /// The loss weights.
    pub loss: LossWeights,
    /// `Some((width, height))`: samples carry their frames (`TokenSample::frame`) of that
    /// size, which the backbones trained end to end read; `None`: no frames (both frozen).
    pub frame_size: Option<(usize, usize)>,
    /// Train the object backbone (DINOv2) end to end on the frames' centre squares; `false`:
    /// frozen, from the cached object tokens.
    pub train_object_backbone: bool,
    /// Train the hand backbone (WiLoR's ViT, its MANO query tokens frozen; `train::wilor`) end
    /// to end on the hand views of the samples' boxes; `false`: frozen, from the cached hand
    /// tokens.
    pub train_hand_backbone: bool,
}

impl TrainConfig {
    /// The optimiser's config as the run uses it: `grad_scale` = 1 / accumulation.
    pub fn optimiser(&self) -> AdamWConfig {
        let mut a = self.adamw;
        a.grad_scale = 1.0 / self.accumulation as f32;
        a
    }

    /// Checks the counts and the optimiser.
    pub fn check(&self) -> Result<()> {
        for (name, v, max) in [
            ("batch", self.batch, 4096),
            ("accumulation", self.accumulation, 1024),
            ("steps_per_submit", self.steps_per_submit, 1024),
        ] {
            if v == 0 || v > max {
                return Err(Error::Invalid(format!(
                    "training config: {name} {v} must lie in 1..={max}"
                )));
            }
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(Error::Invalid(format!(
                "training config: weight decay {} must be finite and ≥ 0",
                self.weight_decay
            )));
        }
        if (self.train_object_backbone || self.train_hand_backbone) && self.frame_size.is_none() {
            return Err(Error::Invalid(
                "training config: training a backbone end to end needs frame_size".into(),
            ));
        }
        self.loss.validate()?;
        self.adamw.check()
    }
}

/// Side of a hand view's square / the hand box's longer side, in training, its token cache and
/// its evaluation (inference's `--hand-box-scale` default): 1, the box letterboxed.
pub const HAND_BOX_SCALE: f32 = 1.0;

/// Prefix of the hand backbone's tensors in a HOPformer checkpoint.
pub const HAND_BACKBONE_PREFIX: &str = "hand_backbone.";

/// Prefix of the object backbone's tensors in a HOPformer checkpoint.
pub const OBJECT_BACKBONE_PREFIX: &str = "object_backbone.";

/// The parameter table of the trained parts (the object backbone when `object_backbone`,
/// the hand backbone when `hand_backbone`, then the head) and its AdamW groups (decay on
/// weight matrices only).
pub fn head_layout(
    c: &HopformerConfig,
    weight_decay: f32,
    object_backbone: bool,
    hand_backbone: bool,
) -> Result<(ParamTable, Vec<ParamGroup>)> {
    let mut table = ParamTable::new();
    if object_backbone {
        super::dinov2::dinov2_table(&c.object_backbone, OBJECT_BACKBONE_PREFIX, &mut table)?;
    }
    if hand_backbone {
        super::wilor::wilor_table(&c.hand_backbone, HAND_BACKBONE_PREFIX, &mut table)?;
    }
    head_table(&c.head, HEAD_PREFIX, &mut table)?;
    let segs = table.segments();
    let groups = segs
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let end = segs.get(i + 1).map_or(table.len(), |n| n.offset);
            let matrix = s.shape.len() == 2;
            ParamGroup {
                name: format!("{}[{}..{}]", s.tensor, s.rows.0, s.rows.1),
                len: end - s.offset,
                lr_scale: 1.0,
                weight_decay: if matrix { weight_decay } else { 0.0 },
            }
        })
        .collect();
    Ok((table, groups))
}

/// The backbones' tokens of each frame under HOPformer's protocol (the centre square as the
/// object view, one view per hand from the frame's hand boxes at [`HAND_BOX_SCALE`], a missing
/// hand an all-zero view), `batch` frames per submit: (object tokens [T · object_dim], hand
/// tokens [2 · S · hand_dim], right's then left's) per frame. Every frame must have the first
/// one's size.
pub fn cache_tokens(
    gpu: &Gpu,
    model: &Hopformer,
    frames: &[Frame],
    batch: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Vec<(Vec<f32>, Vec<f32>)>> {
    let Some(first) = frames.first() else {
        return Ok(Vec::new());
    };
    let (w, h) = first.image.dimensions();
    let spec = PlanSpec {
        width: w as usize,
        height: h as usize,
        batch: batch.clamp(1, frames.len()),
        protocol: Protocol::Hopformer {
            intrinsics: None,
            hand_box_scale: HAND_BOX_SCALE,
        },
    };
    let plan = model.plan_with(gpu, &spec)?;
    let mut out = Vec::with_capacity(frames.len());
    let b = spec.batch;
    for start in (0..frames.len()).step_by(b) {
        let mut chunk: Vec<Frame> = frames[start..(start + b).min(frames.len())].to_vec();
        let real = chunk.len();
        while chunk.len() < b {
            chunk.push(chunk[0]);
        }
        plan.set_frames(gpu, &chunk)?;
        plan.plan.run(gpu)?;
        let o = plan.read(gpu, plan.values.object_tokens)?;
        let ht = plan.read(gpu, plan.values.hand_tokens)?;
        let (on, hn) = (o.len() / b, ht.len() / b);
        for i in 0..real {
            out.push((
                o[i * on..(i + 1) * on].to_vec(),
                ht[i * hn..(i + 1) * hn].to_vec(),
            ));
        }
        progress(out.len(), frames.len());
    }
    Ok(out)
}

/// A compiled training job: the optimiser state, the flat gradient tensor, the micro-batch
/// tensors and the plan of one submit.
pub struct Trainer {
    /// The layout of the trained parameters.
    pub table: ParamTable,
    /// AdamW's state (the master weights are `state.params`).
    pub state: AdamWState,
    /// The run's configuration.
    pub config: TrainConfig,
    grads: Tensor,
    _accumulators: Vec<Tensor>,
    _mean_weights: Tensor,
    _boxes: Option<Tensor>,
    hand_crop: Option<BoxCropDesc>,
    batches: Vec<BatchTensors>,
    plan: Plan,
    terms: Vec<Value>,
}

impl Trainer {
    /// Compiles the job for `model`'s trained parts with their current weights (`init`, the
    /// model's checkpoint) or from a resumed optimiser state (`train::checkpoint::load`);
    /// samples carry `hand_tokens` hand tokens each (what [`cache_tokens`] gives:
    /// `hand_tokens.len() / hand_dim`; with the hand backbone trained, the two views' tokens,
    /// 2 · its `tokens()`).
    pub fn new(
        gpu: &Gpu,
        model: &Hopformer,
        init: &WeightStore,
        hand_tokens: usize,
        config: TrainConfig,
        resume: Option<AdamWState>,
    ) -> Result<Trainer> {
        config.check()?;
        let c = &model.config;
        let (table, groups) = head_layout(
            c,
            config.weight_decay,
            config.train_object_backbone,
            config.train_hand_backbone,
        )?;
        if config.train_hand_backbone && hand_tokens != 2 * c.hand_backbone.tokens() {
            return Err(Error::shape(
                "hand tokens per sample (training the hand backbone: right and left views)",
                format!("{}", 2 * c.hand_backbone.tokens()),
                format!("{hand_tokens}"),
            ));
        }
        let adamw = config.optimiser();
        let state = match resume {
            None => {
                let flat = table.flatten(|n| init.get(n).map(|t| (t.shape.clone(), t.to_f32())))?;
                AdamWState::new(gpu, adamw, groups, &flat)?
            }
            Some(s) => s,
        };
        let p = table.len();
        if state.len() != p {
            return Err(Error::shape(
                "resumed parameters",
                format!("[{p}]"),
                format!("[{}]", state.len()),
            ));
        }
        let grads = gpu.zeros("flat gradients", &[p])?;
        let acc_n = if config.accumulation > 1 { 2 } else { 0 };
        let accumulators = (0..acc_n)
            .map(|i| gpu.zeros(&format!("gradient sum {i}"), &[p]))
            .collect::<Result<Vec<_>>>()?;
        let t = c.head.object_tokens;
        let mean_weights = gpu.upload("token mean weights", &[t], &vec![1.0 / t as f32; t])?;
        let res = c.object_input as f32;
        let micro = config.steps_per_submit * config.accumulation;
        let frame_pixels = config.frame_size.map_or(0, |(w, h)| w * h);
        let batches = (0..micro)
            .map(|_| {
                BatchTensors::new(
                    gpu,
                    config.batch,
                    (!config.train_object_backbone).then_some((t, c.head.object_dim)),
                    (!config.train_hand_backbone).then_some((hand_tokens, c.head.hand_dim)),
                    frame_pixels,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        // The object view of every frame: the whole (square) image, ImageNet-normalised at
        // `object_input`², as the inference plan's shared crop.
        let b = config.batch;
        let s = c.object_input;
        let crop = match config.frame_size.filter(|_| config.train_object_backbone) {
            Some((w, h)) => {
                if c.object_backbone.image_size != s {
                    return Err(Error::Invalid(format!(
                        "training the object backbone needs object_input {s} = its image_size {} \
                         (the native position grid)",
                        c.object_backbone.image_size
                    )));
                }
                let desc = BoxCropDesc::imagenet(w, h, b, b, s, s);
                desc.validate()?;
                let (x0, y0, side) = crate::hopformer::protocol::centre_square(w, h);
                let boxes: Vec<BoxCrop> = (0..b)
                    .map(|i| BoxCrop {
                        image: i,
                        rect: Some([x0, y0, side, side]),
                        mirror: false,
                        blur_sigma: 0.0,
                    })
                    .collect();
                let table = gpu.upload(
                    "object view boxes",
                    &[b, BOX_WORDS],
                    &pack_boxes(&desc, &boxes)?,
                )?;
                Some((desc, table))
            }
            None => None,
        };
        // The hand views: each sample's right and left crops from its boxes (written per
        // submit), as inference's `Protocol::Hopformer` cuts them.
        let (hh, hw) = (c.hand_backbone.img_h, c.hand_backbone.img_w);
        let hand_crop = match config.frame_size.filter(|_| config.train_hand_backbone) {
            Some((w, h)) => {
                let desc = BoxCropDesc::imagenet(w, h, b, 2 * b, hh, hw);
                desc.validate()?;
                Some(desc)
            }
            None => None,
        };
        let mano_tokens = match (
            config.train_hand_backbone,
            model.hand_backbone().mano_query_tokens(),
        ) {
            (true, Some(m)) => Some(m.clone()),
            _ => None,
        };
        let frame_k = [c.focal_length, c.focal_length, res / 2.0, res / 2.0];
        let chain = OutputChain {
            mano: [&model.mano_layers()[0], &model.mano_layers()[1]],
            focal: c.focal_length,
            res,
            frame_k,
            kp2d_scale: res,
        };
        let mut plan = PlanBuilder::new(gpu);
        let views = ParamViews {
            table: &table,
            params: &state.params,
            grads: &grads,
        };
        let mw = plan.external(&mean_weights);
        let mut terms = Vec::new();
        for step in 0..config.steps_per_submit {
            let mut summed: Option<Value> = None;
            for a in 0..config.accumulation {
                let bt = &batches[step * config.accumulation + a];
                let mut tape = Tape::new();
                let hv = match &hand_crop {
                    None => plan.external(&bt.hand_tokens),
                    Some(desc) => {
                        let (img, bx) = (plan.external(&bt.frames), plan.external(&bt.hand_boxes));
                        let px = plan.temp("hand_pixels", &[2 * b, 3, hh, hw])?;
                        preprocess::crop_boxes_normalize(&mut plan, desc, img, bx, px)?;
                        let mt = mano_tokens.as_ref().map(|m| plan.external(m));
                        let per_view = super::wilor::record_wilor(
                            &mut plan,
                            &mut tape,
                            &views,
                            &c.hand_backbone,
                            HAND_BACKBONE_PREFIX,
                            px,
                            mt,
                        )?;
                        // [2B, S, D] in (sample, side) order is each sample's [right | left].
                        let n = c.hand_backbone.tokens();
                        tape.reshape(
                            &mut plan,
                            per_view,
                            &[b, 2 * n, c.hand_backbone.dim],
                            "hand_tokens (right | left)",
                        )?
                    }
                };
                let ov = match &crop {
                    None => plan.external(&bt.object_tokens),
                    Some((desc, boxes)) => {
                        let (img, bx) = (plan.external(&bt.frames), plan.external(boxes));
                        let px = plan.temp("object_pixels", &[b, 3, s, s])?;
                        preprocess::crop_boxes_normalize(&mut plan, desc, img, bx, px)?;
                        let hidden = super::dinov2::record_dinov2(
                            &mut plan,
                            &mut tape,
                            &views,
                            &c.object_backbone,
                            OBJECT_BACKBONE_PREFIX,
                            px,
                        )?;
                        tape.slice_tokens(&mut plan, hidden, 1, t, "object_tokens")?
                    }
                };
                let head = record_head(
                    &mut plan,
                    &mut tape,
                    &views,
                    &c.head,
                    HEAD_PREFIX,
                    ov,
                    hv,
                    mw,
                )?;
                let fwd = outputs::record_forward(&mut plan, &chain, b, &head)?;
                let (labels, masks) = bt.values(&mut plan);
                let l = loss::record(&mut plan, b, &fwd.pred, &labels, &masks, &config.loss)?;
                terms.push(l.terms);
                let hg = outputs::record_backward(&mut plan, &chain, b, &fwd, &l.grads)?;
                let mut seeds: Vec<(Value, Value)> =
                    head.tokens.iter().copied().zip(hg.tokens).collect();
                seeds.push((head.class_logits, hg.class_logits));
                tape.backward(&mut plan, &seeds)?;
                if config.accumulation > 1 {
                    let g = plan.external(&grads);
                    let dst = plan.external(&accumulators[a % 2]);
                    match summed {
                        None => layout::copy2d(&mut plan, &CopyDesc::flat(p), g, dst)?,
                        Some(prev) => elementwise::add(&mut plan, prev, g, dst)?,
                    }
                    summed = Some(dst);
                }
            }
            let g = match summed {
                Some(s) => s,
                None => plan.external(&grads),
            };
            state.record_step(&mut plan, g)?;
        }
        let plan = plan.build()?;
        Ok(Trainer {
            table,
            state,
            config,
            grads,
            _accumulators: accumulators,
            _mean_weights: mean_weights,
            _boxes: crop.map(|c| c.1),
            hand_crop,
            batches,
            plan,
            terms,
        })
    }

    /// Samples consumed per submit (B · accumulation · K).
    pub fn samples_per_submit(&self) -> usize {
        self.batches.len() * self.config.batch
    }

    /// Runs one submit on `samples` (exactly [`samples_per_submit`](Self::samples_per_submit),
    /// in micro-batch order); returns each micro-batch's loss terms (the [`loss::TERMS`], then
    /// the weighted total).
    pub fn submit(
        &self,
        gpu: &Gpu,
        samples: &[&TokenSample],
    ) -> Result<Vec<[f32; TERM_COUNT + 1]>> {
        if samples.len() != self.samples_per_submit() {
            return Err(Error::shape(
                "training submit",
                format!("{} samples", self.samples_per_submit()),
                format!("{}", samples.len()),
            ));
        }
        for (bt, chunk) in self.batches.iter().zip(samples.chunks(self.config.batch)) {
            bt.write(gpu, chunk)?;
            if let Some(desc) = &self.hand_crop {
                let hands: Vec<_> = chunk.iter().map(|s| s.hand_boxes).collect();
                let crops = crate::hopformer::protocol::hand_view_crops(
                    &hands,
                    HAND_BOX_SCALE,
                    desc.out_h,
                    desc.out_w,
                )?;
                gpu.write(&bt.hand_boxes, &pack_boxes(desc, &crops)?)?;
            }
        }
        self.plan.run(gpu)?;
        self.terms
            .iter()
            .map(|&v| {
                let t = self
                    .plan
                    .output(v)
                    .ok_or_else(|| Error::Invalid("loss terms not kept".into()))?;
                let d = gpu.download(t)?;
                let mut row = [0.0f32; TERM_COUNT + 1];
                row.copy_from_slice(&d[..TERM_COUNT + 1]);
                Ok(row)
            })
            .collect()
    }

    /// GPU time per kernel of the last submit (with `HOPGPU_PROFILE=1` on adapters with
    /// timestamp queries).
    pub fn last_profile(&self) -> Option<crate::gpu::Profile> {
        self.plan.last_profile()
    }

    /// Dispatches per submit.
    pub fn dispatch_count(&self) -> usize {
        self.plan.dispatch_count()
    }

    /// The last step's flat gradient \[P\] (one readback; for tests and diagnostics).
    pub fn read_grads(&self, gpu: &Gpu) -> Result<Vec<f32>> {
        gpu.download(&self.grads)
    }

    /// The trained head's tensors (one readback), named as in the checkpoint.
    pub fn head_tensors(&self, gpu: &Gpu) -> Result<Vec<super::params::NamedTensor>> {
        self.table.unflatten(&gpu.download(&self.state.params)?)
    }
}

/// A HOPformer checkpoint (safetensors bytes, f32) of `base`'s tensors with the trained `head`
/// tensors in place of theirs, the config in the `config` metadata, and `trained` (a sentence
/// saying what made it) — the form `Hopformer::load` and `examples/infer --weights` read.
pub fn model_bytes(
    base: &WeightStore,
    head: &[super::params::NamedTensor],
    config: &HopformerConfig,
    trained: &str,
) -> Result<Vec<u8>> {
    let mut tensors: std::collections::BTreeMap<String, (Vec<usize>, Vec<u8>)> = base
        .names()
        .into_iter()
        .filter_map(|n| {
            base.get(n).map(|t| {
                let bytes = t.to_f32().iter().flat_map(|v| v.to_le_bytes()).collect();
                (n.to_string(), (t.shape.clone(), bytes))
            })
        })
        .collect();
    for (name, shape, data) in head {
        match tensors.get(name) {
            Some((s, _)) if s == shape => {}
            other => {
                return Err(Error::Invalid(format!(
                    "trained tensor `{name}` {shape:?} does not replace a base tensor (base: {:?})",
                    other.map(|o| &o.0)
                )))
            }
        }
        let bytes = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        tensors.insert(name.clone(), (shape.clone(), bytes));
    }
    let views = tensors
        .iter()
        .map(|(n, (s, b))| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| Error::Invalid(format!("building the trained checkpoint: {e}")))?;
    let mut meta = std::collections::HashMap::new();
    meta.insert(
        "config".to_string(),
        serde_json::to_string(config).map_err(|e| Error::Invalid(e.to_string()))?,
    );
    meta.insert("format".to_string(), "hopgpu HOPformer v1".to_string());
    meta.insert("trained".to_string(), trained.to_string());
    safetensors::serialize(views, Some(meta))
        .map_err(|e| Error::Invalid(format!("writing the trained checkpoint: {e}")))
}
