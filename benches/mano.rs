//! MANO throughput on the GPU: hands per second at batch 1, 64 and 1024 of the forward, and of
//! the forward + backward (∂L/∂vertices, ∂L/∂joints → ∂L/∂pose, ∂L/∂transl) — one plan per
//! batch, one submit per run, inputs resident. `name value unit` lines, adapter first.
//!
//! `cargo bench --bench mano` (add `-- quick` for fewer iterations).

use std::time::Instant;

use hopgpu::gpu::Plan;
use hopgpu::hand::{synthetic_hand, HandPose, ManoInputs, ManoLayer, ManoOutputs, Side};
use hopgpu::Tensor;
use hopgpu::{Gpu, PlanBuilder};

fn main() -> hopgpu::Result<()> {
    let quick = std::env::args().any(|a| a == "quick");
    let gpu = Gpu::new()?;
    println!(
        "adapter {} ({:?})",
        gpu.adapter_name(),
        gpu.adapter_info().backend
    );
    let model = synthetic_hand(Side::Right);
    println!("model {}", model.source);
    let layer = ManoLayer::new(&gpu, &model)?;
    for batch in [1usize, 64, 1024] {
        let pose: Vec<f32> = (0..batch * 45)
            .map(|i| ((i * 37) % 100) as f32 * 0.01 - 0.5)
            .collect();
        let t = [
            gpu.upload("betas", &[batch, 10], &vec![0.1; batch * 10])?,
            gpu.upload("global_orient", &[batch, 3], &vec![0.2; batch * 3])?,
            gpu.upload("hand_pose", &[batch, 45], &pose)?,
            gpu.upload("transl", &[batch, 3], &vec![0.0; batch * 3])?,
        ];
        let mut plan = PlanBuilder::new(&gpu);
        let out = forward(&layer, &mut plan, &t, batch)?;
        plan.keep(out.vertices);
        let plan = plan.build()?;
        let iters = if quick { 3 } else { 20 };
        report(&gpu, &plan, iters, batch, "mano_forward")?;
        // Forward + backward (∂L/∂vertices and ∂L/∂joints given) in one plan, one submit.
        let gv: Vec<f32> = (0..batch * 778 * 3)
            .map(|i| ((i * 13) % 17) as f32 * 0.1 - 0.8)
            .collect();
        let g_in = [
            gpu.upload("∂L/∂vertices", &[batch, 778, 3], &gv)?,
            gpu.upload("∂L/∂joints", &[batch, 16, 3], &vec![0.1; batch * 48])?,
        ];
        let mut plan = PlanBuilder::new(&gpu);
        let (gvv, gjv) = (plan.external(&g_in[0]), plan.external(&g_in[1]));
        let out = forward(&layer, &mut plan, &t, batch)?;
        let grads = layer.backward(&mut plan, batch, &out, gvv, Some(gjv))?;
        for x in [
            out.vertices,
            grads.global_orient,
            grads.hand_pose,
            grads.transl,
        ] {
            plan.keep(x);
        }
        let plan = plan.build()?;
        report(&gpu, &plan, iters, batch, "mano_forward_backward")?;
    }
    Ok(())
}

/// The axis-angle forward of `batch` hands from the input tensors (betas, orient, pose, transl).
fn forward(
    layer: &ManoLayer,
    plan: &mut PlanBuilder,
    t: &[Tensor; 4],
    batch: usize,
) -> hopgpu::Result<ManoOutputs> {
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    layer.forward(
        plan,
        HandPose::AxisAngle,
        false,
        batch,
        &ManoInputs {
            betas: v[0],
            global_orient: v[1],
            hand_pose: v[2],
            transl: v[3],
        },
    )
}

/// Times `plan` and prints its `name_batchB hands/s` line (and the per-kernel table when
/// profiling).
fn report(gpu: &Gpu, plan: &Plan, iters: usize, batch: usize, name: &str) -> hopgpu::Result<()> {
    let (p50, p95) = time(gpu, plan, iters)?;
    if let Some(profile) = plan.last_profile() {
        eprintln!(
            "{name}, batch {batch}, GPU time per kernel:\n{}",
            profile.table()
        );
    }
    println!(
        "{name}_batch{batch} {:.0} hands/s (p50 {:.3} ms, p95 {:.3} ms, {} dispatches)",
        batch as f64 / p50,
        p50 * 1e3,
        p95 * 1e3,
        plan.dispatch_count()
    );
    Ok(())
}

/// (P50, P95) seconds of `iters` timed runs after two warm-up runs.
fn time(gpu: &Gpu, plan: &Plan, iters: usize) -> hopgpu::Result<(f64, f64)> {
    for _ in 0..2 {
        plan.run(gpu)?;
    }
    let mut times: Vec<f64> = Vec::with_capacity(iters);
    for _ in 0..iters {
        let s = Instant::now();
        plan.run(gpu)?;
        times.push(s.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((
        times[times.len() / 2],
        times[((times.len() - 1) as f64 * 0.95).round() as usize],
    ))
}
