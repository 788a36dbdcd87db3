//! MANO forward throughput on the GPU: hands per second at batch 1, 64 and 1024 (one plan per
//! batch, one submit per forward, inputs resident). `name value unit` lines, adapter first.
//!
//! `cargo bench --bench mano` (add `-- quick` for fewer iterations).

use std::time::Instant;

use hopgpu::hand::{synthetic_hand, HandPose, ManoInputs, ManoLayer, Side};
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
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let out = layer.forward(
            &mut plan,
            HandPose::AxisAngle,
            false,
            batch,
            &ManoInputs {
                betas: v[0],
                global_orient: v[1],
                hand_pose: v[2],
                transl: v[3],
            },
        )?;
        plan.keep(out.vertices);
        let plan = plan.build()?;
        for _ in 0..2 {
            plan.run(&gpu)?;
        }
        let iters = if quick { 3 } else { 20 };
        let mut times: Vec<f64> = Vec::with_capacity(iters);
        for _ in 0..iters {
            let s = Instant::now();
            plan.run(&gpu)?;
            times.push(s.elapsed().as_secs_f64());
        }
        times.sort_by(f64::total_cmp);
        let p50 = times[times.len() / 2];
        let p95 = times[((times.len() - 1) as f64 * 0.95).round() as usize];
        if let Some(profile) = plan.last_profile() {
            eprintln!(
                "batch {batch}, GPU time per kernel (HOPGPU_PROFILE=1):\n{}",
                profile.table()
            );
        }
        println!(
            "mano_forward_batch{batch} {:.0} hands/s (p50 {:.3} ms, p95 {:.3} ms, {} dispatches)",
            batch as f64 / p50,
            p50 * 1e3,
            p95 * 1e3,
            plan.dispatch_count()
        );
    }
    Ok(())
}
