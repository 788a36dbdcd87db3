//! Every Linear variant (linear.wgsl, linear_subgroup.wgsl, and the tiled matmul) against the
//! twin, at awkward sizes that are not multiples of any tile, in f32, f16 and bf16; and the
//! generator's kernels at other tile parameters than the embedded ones.

use crate::common::*;
use crate::gen_linear;
use hopgpu::gpu::{
    bf16_to_f32, f16_to_f32, f32_to_bf16, f32_to_f16, Access, DType, KernelSpec, PlanBuilder, Value,
};
use hopgpu::kernels::linear::{self, cpu, LinearVariant};

const VARIANTS: [LinearVariant; 3] = [
    LinearVariant::Tiled,
    LinearVariant::RegisterBlocked,
    LinearVariant::Subgroup8,
];

fn run_variant(
    v: LinearVariant,
    m: usize,
    n: usize,
    k: usize,
    dtype: DType,
    bias: bool,
    rng: &mut Rng,
) {
    run_case(
        &format!("{v:?}"),
        m,
        n,
        k,
        dtype,
        bias,
        rng,
        |p, x, w, b, o| linear::linear_with(p, v, x, w, b, o),
    );
}

/// `record(plan, x, w, bias, out)` on random operands against the twin; `what` names the kernel.
#[allow(clippy::too_many_arguments)]
fn run_case(
    what: &str,
    m: usize,
    n: usize,
    k: usize,
    dtype: DType,
    bias: bool,
    rng: &mut Rng,
    record: impl FnOnce(&mut PlanBuilder, Value, Value, Option<Value>, Value) -> hopgpu::Result<()>,
) {
    let x = rng.vec(m * k, 1.0);
    let w = rng.vec(n * k, 1.0);
    let b = rng.vec(n, 1.0);
    let (tw, wf) = match dtype {
        DType::F32 => (upload("w", &[n, k], &w), w.clone()),
        _ => {
            let enc = |x: f32| {
                if dtype == DType::F16 {
                    f32_to_f16(x)
                } else {
                    f32_to_bf16(x)
                }
            };
            let dec = |h: u16| {
                if dtype == DType::F16 {
                    f16_to_f32(h)
                } else {
                    bf16_to_f32(h)
                }
            };
            let halves: Vec<u16> = w.iter().map(|&x| enc(x)).collect();
            let bytes: Vec<u8> = halves.iter().flat_map(|h| h.to_le_bytes()).collect();
            (
                gpu().upload_raw("w_half", &[n, k], dtype, &bytes).unwrap(),
                halves.iter().map(|&h| dec(h)).collect(),
            )
        }
    };
    let (tx, tb) = (upload("x", &[m, k], &x), upload("b", &[n], &b));
    let out = poisoned("out", &[m, n]);
    let got = run_one(&out, |p, o| {
        let (xv, wv, bv) = (p.external(&tx), p.external(&tw), p.external(&tb));
        record(p, xv, wv, bias.then_some(bv), o)
    });
    let want = cpu::linear(&x, &wf, bias.then_some(&b[..]), k);
    assert_close(
        &format!("{what} {dtype:?} {m}x{n}x{k} bias={bias}"),
        &got,
        &want,
        1e-4,
    );
}

#[test]
fn every_variant_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(130);
    for v in VARIANTS {
        if !v.supported(gpu()) {
            eprintln!("{v:?} not supported on {}: skipped", gpu().adapter_name());
            continue;
        }
        for &m in &[1usize, 7, 33, 257] {
            for &(n, k) in &[(1usize, 1usize), (7, 33), (33, 7), (129, 65), (257, 3)] {
                run_variant(v, m, n, k, DType::F32, (m + n) % 2 == 0, &mut rng);
            }
        }
    }
}

#[test]
fn every_variant_reads_half_weights_with_even_and_odd_k() {
    let mut rng = Rng::new(131);
    for v in VARIANTS.into_iter().filter(|v| v.supported(gpu())) {
        for dtype in [DType::F16, DType::BF16] {
            // Odd K puts rows across word boundaries: the kernels' unaligned path.
            for &(m, n, k) in &[(9usize, 13usize, 33usize), (33, 130, 64), (1, 1, 2)] {
                run_variant(v, m, n, k, dtype, true, &mut rng);
            }
        }
    }
}

#[test]
fn the_adapter_gets_a_supported_variant() {
    let v = LinearVariant::for_adapter(gpu());
    assert!(v.supported(gpu()));
    eprintln!("Linear variant on {}: {v:?}", gpu().adapter_name());
}

/// A generated kernel, launched the way `linear::linear_with` launches the embedded ones: the
/// parameter block of the shaders' `Params`, one workgroup per `tile` of C.
struct Generated {
    spec: KernelSpec,
    tile: (u32, u32),
}

impl Generated {
    fn new(family: String, entry: &'static str, source: String, tile: (u32, u32)) -> Generated {
        const BINDINGS: &[Access] = &[
            Access::Uniform,
            Access::ReadWrite,
            Access::Read,
            Access::Read,
            Access::Read,
        ];
        // The pipeline cache keys modules by family and wants 'static text: leak, once per test.
        let spec = KernelSpec {
            family: Box::leak(family.into_boxed_str()),
            source: Box::leak(source.into_boxed_str()),
            entry,
            bindings: BINDINGS,
        };
        Generated { spec, tile }
    }

    fn record(
        &self,
        p: &mut PlanBuilder,
        [m, n, k]: [usize; 3],
        x: Value,
        w: Value,
        b: Option<Value>,
        out: Value,
    ) -> hopgpu::Result<()> {
        let u = |v: usize| v as u32;
        let params: Vec<u8> = [u(m), u(n), u(k), b.is_some() as u32, 0, 0, 0, 0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let (tm, tn) = self.tile;
        let groups = [u(n).div_ceil(tn), u(m).div_ceil(tm), 1];
        let dtype = p.dtype(w).shader_code() as f64;
        p.dispatch(
            &self.spec,
            &[("W_DTYPE", dtype)],
            &params,
            &[out, x, w, b.unwrap_or(x)],
            groups,
        )
    }
}

/// The generator at other tile parameters than the embedded ones computes the same Linear: rows
/// and columns on both sides of a tile edge, K with and without a tail, half weights on both
/// the aligned and the unaligned path.
fn generated_matches_twin(kernel: &Generated, rng: &mut Rng) {
    let (tm, tn) = (kernel.tile.0 as usize, kernel.tile.1 as usize);
    let what = kernel.spec.family;
    for &(m, n, k) in &[(1, 1, 1), (tm + 1, tn - 1, 9), (2 * tm - 1, tn + 3, 64)] {
        let run = |p: &mut PlanBuilder, x, w, b, o| kernel.record(p, [m, n, k], x, w, b, o);
        run_case(what, m, n, k, DType::F32, (m + n) % 2 == 1, rng, run);
    }
    for dtype in [DType::F16, DType::BF16] {
        for &(m, n, k) in &[(tm + 2, tn + 1, 33), (3, 2 * tn + 1, 20)] {
            let run = |p: &mut PlanBuilder, x, w, b, o| kernel.record(p, [m, n, k], x, w, b, o);
            run_case(what, m, n, k, dtype, true, rng, run);
        }
    }
}

#[test]
fn generated_register_blocked_kernels_at_other_tiles_match_twin() {
    let mut rng = Rng::new(132);
    for (tm, tn, wx, wy) in [(8, 8, 8, 1), (3, 5, 2, 2)] {
        let kernel = Generated::new(
            format!("linear_rb_{tm}_{tn}_{wx}_{wy}"),
            "linear",
            gen_linear::register_blocked(tm, tn, wx, wy),
            gen_linear::register_blocked_tile(tm, tn, wx, wy),
        );
        generated_matches_twin(&kernel, &mut rng);
    }
}

#[test]
fn generated_subgroup_kernels_at_other_tiles_match_twin() {
    if !LinearVariant::Subgroup8.supported(gpu()) {
        eprintln!("no 8-lane subgroups on {}: skipped", gpu().adapter_name());
        return;
    }
    let mut rng = Rng::new(133);
    for (rb, tn) in [(2, 8), (1, 3)] {
        let kernel = Generated::new(
            format!("linear_subgroup_{rb}_{tn}"),
            "linear_subgroup",
            gen_linear::subgroup(rb, tn),
            gen_linear::subgroup_tile(rb, tn),
        );
        generated_matches_twin(&kernel, &mut rng);
    }
}
