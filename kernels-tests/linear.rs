//! Every Linear variant (linear.wgsl, linear_subgroup.wgsl, and the tiled matmul) against the
//! twin, at awkward sizes that are not multiples of any tile, in f32, f16 and bf16.

use crate::common::*;
use hopgpu::gpu::{bf16_to_f32, f16_to_f32, f32_to_bf16, f32_to_f16, DType};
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
        linear::linear_with(p, v, xv, wv, bias.then_some(bv), o)
    });
    let want = cpu::linear(&x, &wf, bias.then_some(&b[..]), k);
    assert_close(
        &format!("{v:?} {dtype:?} {m}x{n}x{k} bias={bias}"),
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
