//! Kernel throughput: matmul GFLOP/s (512³ and the model's shapes), attention and LayerNorm
//! GB/s. One line per figure, `name value unit`, the adapter's name first. Each figure is the
//! median (P50, and P95 beside it) over timed runs after warm-up; a run is one plan holding
//! `reps` copies of the dispatch (one submit), so submit overhead is amortised.
//!
//! `cargo bench --bench kernels` (add `-- quick` for fewer iterations).

use std::time::Instant;

use hopgpu::gpu::{f32_to_bf16, DType, Gpu, PlanBuilder, Tensor};
use hopgpu::kernels::attention::{self, AttentionDesc, Rows};
use hopgpu::kernels::layernorm;
use hopgpu::kernels::linear::{self, LinearVariant};

struct Timing {
    p50: f64,
    p95: f64,
}

/// Seconds per repetition: warm-up, then `iters` timed runs of a plan holding `reps` dispatches.
fn time_plan(
    gpu: &Gpu,
    iters: usize,
    reps: usize,
    record: &dyn Fn(&mut PlanBuilder) -> hopgpu::Result<()>,
) -> hopgpu::Result<Timing> {
    let mut plan = PlanBuilder::new(gpu);
    for _ in 0..reps {
        record(&mut plan)?;
    }
    let plan = plan.build()?;
    for _ in 0..2 {
        plan.run(gpu)?;
    }
    let mut t: Vec<f64> = (0..iters)
        .map(|_| {
            let s = Instant::now();
            plan.run(gpu)
                .map(|_| s.elapsed().as_secs_f64() / reps as f64)
        })
        .collect::<hopgpu::Result<_>>()?;
    t.sort_by(f64::total_cmp);
    let pick = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
    Ok(Timing {
        p50: pick(0.5),
        p95: pick(0.95),
    })
}

fn fill(gpu: &Gpu, name: &str, shape: &[usize]) -> hopgpu::Result<Tensor> {
    let n: usize = shape.iter().product();
    let data: Vec<f32> = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 * 1e-3 - 0.5)
        .collect();
    gpu.upload(name, shape, &data)
}

fn bench_linear(
    gpu: &Gpu,
    quick: bool,
    variant: LinearVariant,
    m: usize,
    n: usize,
    k: usize,
    dtype: DType,
) -> hopgpu::Result<()> {
    let dt = format!("{dtype:?}").to_lowercase();
    let label = format!("linear_{m}x{n}x{k}_{dt}_{variant:?}");
    let bytes = (n * k * dtype.size()) as u64;
    if gpu.check_binding_size("weight", bytes).is_err() {
        println!("{label} skipped (weight exceeds the adapter's binding limit)");
        return Ok(());
    }
    let x = fill(gpu, "x", &[m, k])?;
    let w = match dtype {
        DType::F32 => fill(gpu, "w", &[n, k])?,
        _ => {
            let halves: Vec<u8> = (0..n * k)
                .flat_map(|i| f32_to_bf16(((i * 31) % 997) as f32 * 1e-3 - 0.5).to_le_bytes())
                .collect();
            gpu.upload_raw("w", &[n, k], DType::BF16, &halves)?
        }
    };
    let out = gpu.zeros("out", &[m, n])?;
    let flops = 2.0 * (m * n * k) as f64;
    let reps = ((4e9 / flops) as usize).clamp(1, 16);
    let iters = if quick { 3 } else { 10 };
    let t = time_plan(gpu, iters, reps, &|p| {
        let (xv, wv, ov) = (p.external(&x), p.external(&w), p.external(&out));
        linear::linear_with(p, variant, xv, wv, None, ov)
    })?;
    println!(
        "{label} {:.2} GFLOP/s (p50 {:.3} ms, p95 {:.3} ms)",
        flops / t.p50 * 1e-9,
        t.p50 * 1e3,
        t.p95 * 1e3
    );
    Ok(())
}

fn main() -> hopgpu::Result<()> {
    let quick = std::env::args().any(|a| a == "quick");
    let gpu = Gpu::new()?;
    println!(
        "adapter {} ({:?}, {})",
        gpu.adapter_name(),
        gpu.adapter_info().backend,
        gpu.adapter_info().driver_info
    );
    let chosen = LinearVariant::for_adapter(&gpu);
    println!("linear_variant_chosen {chosen:?}");
    let all = [
        LinearVariant::Subgroup8,
        LinearVariant::RegisterBlocked,
        LinearVariant::Tiled,
    ];
    for v in all.into_iter().filter(|v| v.supported(&gpu)) {
        bench_linear(&gpu, quick, v, 512, 512, 512, DType::F32)?;
        bench_linear(&gpu, quick, v, 512, 512, 512, DType::BF16)?;
    }
    // The model's shapes, scaled down to 256 tokens, with the adapter's chosen variant.
    for (m, n, k) in [(256, 1536, 1536), (256, 6144, 1536), (256, 1536, 6144)] {
        bench_linear(&gpu, quick, chosen, m, n, k, DType::F32)?;
        bench_linear(&gpu, quick, chosen, m, n, k, DType::BF16)?;
    }

    // Attention at DINOv2-g's 224 px shape: 257 tokens, 24 heads of 64, from a packed qkv.
    let (t, heads, dh) = (257usize, 24usize, 64usize);
    let w = heads * dh;
    let qkv = fill(&gpu, "qkv", &[1, t, 3 * w])?;
    let out = gpu.zeros("ctx", &[1, t, w])?;
    let desc = AttentionDesc {
        batch: 1,
        t,
        s: t,
        heads,
        head_dim: dh,
        scale: 0.125,
        q: Rows::packed(0, t, 3 * w),
        k: Rows::packed(w, t, 3 * w),
        v: Rows::packed(2 * w, t, 3 * w),
        out: Rows::packed(0, t, w),
    };
    let tm = time_plan(&gpu, if quick { 3 } else { 10 }, 2, &|p| {
        let (q, o) = (p.external(&qkv), p.external(&out));
        attention::attention(p, &desc, q, q, q, o)
    })?;
    // Bytes a perfect kernel must move: q, k, v once and the output once.
    let bytes = (4 * t * w * 4) as f64;
    let flops = (4 * heads * t * t * dh) as f64;
    println!(
        "attention_257x24x64 {:.2} GB/s ({:.2} GFLOP/s, p50 {:.3} ms, p95 {:.3} ms)",
        bytes / tm.p50 * 1e-9,
        flops / tm.p50 * 1e-9,
        tm.p50 * 1e3,
        tm.p95 * 1e3
    );

    let (rows, cols) = (257usize, 1536usize);
    let x = fill(&gpu, "x", &[rows, cols])?;
    let g = fill(&gpu, "gamma", &[cols])?;
    let b = fill(&gpu, "beta", &[cols])?;
    let y = gpu.zeros("y", &[rows, cols])?;
    let tm = time_plan(&gpu, if quick { 3 } else { 10 }, 16, &|p| {
        let (xv, gv, bv, yv) = (
            p.external(&x),
            p.external(&g),
            p.external(&b),
            p.external(&y),
        );
        layernorm::layernorm(p, xv, gv, bv, 1e-6, yv)
    })?;
    println!(
        "layernorm_257x1536 {:.2} GB/s (p50 {:.3} ms, p95 {:.3} ms)",
        (2 * rows * cols * 4) as f64 / tm.p50 * 1e-9,
        tm.p50 * 1e3,
        tm.p95 * 1e3
    );
    Ok(())
}
