//! Training HOPformer on the GPU: AdamW's device state over one flat parameter tensor
//! ([`AdamWState`]) and checkpoints that save and resume it bit for bit ([`checkpoint`]); the
//! flat parameter layout ([`params`]), the reverse-mode tape ([`tape`]), the head's training
//! forward ([`head`]) and the backbones' ([`dinov2`], [`wilor`]), the output chain
//! ([`outputs`]), labels and micro-batches ([`batch`]) and the trainer ([`trainer`]: frozen
//! backbones from cached tokens, or either backbone end to end from the frames).

pub mod batch;
pub mod checkpoint;
pub mod dinov2;
pub mod evaluate;
pub mod head;
pub mod outputs;
pub mod params;
pub mod tape;
pub mod trainer;
pub mod wilor;

pub use checkpoint::Progress;

use crate::error::{Error, Result};
use crate::gpu::{Gpu, PlanBuilder, Tensor, Value};
use crate::kernels::optim::{self, AdamWConfig, ParamGroup};

/// AdamW's state on the device: f32 master weights `params` \[P\], `moments` [P, 2] = (m, v),
/// the step counter `step` \[1\] (a u32 bit pattern), and the group table [P, 2] built from
/// `groups`.
#[derive(Debug)]
pub struct AdamWState {
    /// Hyper-parameters and the learning-rate schedule.
    pub config: AdamWConfig,
    /// The parameter groups, covering the parameters in order.
    pub groups: Vec<ParamGroup>,
    /// Master weights \[P\].
    pub params: Tensor,
    /// (m, v) per parameter [P, 2].
    pub moments: Tensor,
    /// Completed steps \[1\], a u32 bit pattern in an f32 tensor.
    pub step: Tensor,
    /// (lr multiplier, λ) per parameter [P, 2].
    pub table: Tensor,
}

impl AdamWState {
    /// A fresh state at step 0 with zero moments from `init` \[P\]; the groups' lengths must sum
    /// to P.
    pub fn new(
        gpu: &Gpu,
        config: AdamWConfig,
        groups: Vec<ParamGroup>,
        init: &[f32],
    ) -> Result<AdamWState> {
        let p = init.len();
        Self::with_state(gpu, config, groups, init, &vec![0.0; 2 * p], 0)
    }

    /// A state from saved values (see [`checkpoint::load`]).
    pub fn with_state(
        gpu: &Gpu,
        config: AdamWConfig,
        groups: Vec<ParamGroup>,
        params: &[f32],
        moments: &[f32],
        step: u32,
    ) -> Result<AdamWState> {
        config.check()?;
        let p = params.len();
        let covered: usize = groups.iter().map(|g| g.len).sum();
        if p == 0 || covered != p {
            return Err(Error::Invalid(format!(
                "AdamW: the parameter groups cover {covered} parameters, the tensor has {p} \
                 (and must have at least 1)"
            )));
        }
        if moments.len() != 2 * p {
            return Err(Error::shape(
                "AdamW moments",
                format!("[{p}, 2]"),
                format!("{} elements", moments.len()),
            ));
        }
        let table = optim::group_table(&groups)?;
        Ok(AdamWState {
            config,
            params: gpu.upload("adamw.params", &[p], params)?,
            moments: gpu.upload("adamw.moments", &[p, 2], moments)?,
            step: gpu.upload("adamw.step", &[1], &[optim::step_bits(step)])?,
            table: gpu.upload("adamw.groups", &[p, 2], &table)?,
            groups,
        })
    }

    /// Number of parameters P.
    pub fn len(&self) -> usize {
        self.params.numel()
    }

    /// Always false (a state has at least one parameter).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Records one optimisation step from `grads` \[P\] into `plan`: AdamW, then the step
    /// counter's increment. Record it K times for K steps per submit.
    pub fn record_step(&self, plan: &mut PlanBuilder, grads: Value) -> Result<()> {
        let [p, g, m, s] =
            [&self.params, &self.table, &self.moments, &self.step].map(|t| plan.external(t));
        optim::adamw(plan, &self.config, p, grads, g, m, s)?;
        optim::adam_tick(plan, s)
    }

    /// The completed steps (one readback).
    pub fn read_step(&self, gpu: &Gpu) -> Result<u32> {
        Ok(gpu.download(&self.step)?[0].to_bits())
    }
}
