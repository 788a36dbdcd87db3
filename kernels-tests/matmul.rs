use crate::common::*;
use hopgpu::gpu::{bf16_to_f32, f16_to_f32, f32_to_bf16, f32_to_f16, DType};
use hopgpu::kernels::linear::{self, LinearVariant};
use hopgpu::kernels::matmul::{self, cpu, BLayout, MatmulDesc, Strides};

#[test]
fn linear_matches_twin_at_awkward_sizes() {
    let mut rng = Rng::new(10);
    for &m in &[1usize, 7, 33, 257] {
        for &(n, k) in &[(1usize, 1usize), (7, 33), (33, 7), (257, 65), (40, 1)] {
            let x = rng.vec(m * k, 1.0);
            let w = rng.vec(n * k, 1.0);
            let b = rng.vec(n, 1.0);
            let (tx, tw, tb) = (
                upload("x", &[m, k], &x),
                upload("w", &[n, k], &w),
                upload("b", &[n], &b),
            );
            let out = poisoned("out", &[m, n]);
            let got = run_one(&out, |p, o| {
                let (xv, wv, bv) = (p.external(&tx), p.external(&tw), p.external(&tb));
                linear::linear_with(p, LinearVariant::Tiled, xv, wv, Some(bv), o)
            });
            assert_close(
                &format!("linear {m}x{n}x{k}"),
                &got,
                &linear::cpu::linear(&x, &w, Some(&b), k),
                1e-4,
            );
            let got = run_one(&out, |p, o| {
                let (xv, wv) = (p.external(&tx), p.external(&tw));
                linear::linear_with(p, LinearVariant::Tiled, xv, wv, None, o)
            });
            assert_close(
                &format!("linear no bias {m}x{n}x{k}"),
                &got,
                &linear::cpu::linear(&x, &w, None, k),
                1e-4,
            );
        }
    }
}

#[test]
fn half_precision_weights_are_unpacked_in_the_shader() {
    let mut rng = Rng::new(11);
    let (m, n, k) = (9usize, 13usize, 33usize); // odd sizes: the last word holds one half
    let x = rng.vec(m * k, 1.0);
    let w = rng.vec(n * k, 1.0);
    for dtype in [DType::F16, DType::BF16] {
        let halves: Vec<u16> = w
            .iter()
            .map(|&v| {
                if dtype == DType::F16 {
                    f32_to_f16(v)
                } else {
                    f32_to_bf16(v)
                }
            })
            .collect();
        let decoded: Vec<f32> = halves
            .iter()
            .map(|&h| {
                if dtype == DType::F16 {
                    f16_to_f32(h)
                } else {
                    bf16_to_f32(h)
                }
            })
            .collect();
        let bytes: Vec<u8> = halves.iter().flat_map(|h| h.to_le_bytes()).collect();
        let tw = gpu().upload_raw("w_half", &[n, k], dtype, &bytes).unwrap();
        let tx = upload("x", &[m, k], &x);
        let out = poisoned("out", &[m, n]);
        let got = run_one(&out, |p, o| {
            let (xv, wv) = (p.external(&tx), p.external(&tw));
            linear::linear_with(p, LinearVariant::Tiled, xv, wv, None, o)
        });
        assert_close(
            &format!("{dtype:?} weights"),
            &got,
            &linear::cpu::linear(&x, &decoded, None, k),
            1e-5,
        );
        assert_eq!(
            gpu().download(&tw).unwrap(),
            decoded,
            "{dtype:?} download widens exactly"
        );
    }
}

#[test]
fn half_conversions_round_trip_known_values() {
    for (v, h) in [
        (1.0f32, 0x3c00u16),
        (-2.0, 0xc000),
        (0.5, 0x3800),
        (65504.0, 0x7bff),
        (5.960_464_5e-8, 0x0001),
    ] {
        assert_eq!(f32_to_f16(v), h, "f16 of {v}");
        assert_eq!(f16_to_f32(h), v, "f32 of f16 {h:#x}");
    }
    assert_eq!(f32_to_bf16(1.0), 0x3f80);
    assert_eq!(bf16_to_f32(0xc040), -3.0);
}

#[test]
fn strided_two_level_batches_in_both_b_layouts() {
    // Per-(batch, head) products over packed [B, T, H·dh] tensors, as attention uses them.
    let mut rng = Rng::new(12);
    let (bsz, heads, t, s, dh) = (2usize, 3usize, 7usize, 33usize, 5usize);
    let w = heads * dh;
    let q = rng.vec(bsz * t * w, 1.0);
    let kv = rng.vec(bsz * s * w, 1.0);
    for layout in [BLayout::NK, BLayout::KN] {
        let (n, k) = match layout {
            BLayout::NK => (s, dh), // scores = Q Kᵀ: [t, s]
            BLayout::KN => (dh, s), // needs A [t, s]: use a scores-shaped A below
        };
        let a = if layout == BLayout::NK {
            q.clone()
        } else {
            rng.vec(bsz * heads * t * s, 1.0)
        };
        let a_str = if layout == BLayout::NK {
            Strides {
                off: 0,
                row_stride: w,
                batch_outer: t * w,
                batch_inner: dh,
            }
        } else {
            Strides {
                off: 0,
                row_stride: s,
                batch_outer: heads * t * s,
                batch_inner: t * s,
            }
        };
        let desc = MatmulDesc {
            m: t,
            n,
            k,
            batch_outer: bsz,
            batch_inner: heads,
            b_layout: layout,
            a: a_str,
            b: Strides {
                off: 0,
                row_stride: w,
                batch_outer: s * w,
                batch_inner: dh,
            },
            c: Strides {
                off: 1,
                row_stride: n + 2,
                batch_outer: heads * t * (n + 2),
                batch_inner: t * (n + 2),
            },
            bias_off: 0,
        };
        let c_len = bsz * heads * t * (n + 2) + 1;
        let (ta, tb) = (upload("a", &[a.len()], &a), upload("b", &[kv.len()], &kv));
        let out = poisoned("c", &[c_len]);
        let got = run_one(&out, |p, o| {
            let (av, bv) = (p.external(&ta), p.external(&tb));
            matmul::matmul(p, &desc, av, bv, None, o)
        });
        let mut want = vec![f32::NAN; c_len];
        cpu::matmul(&desc, &a, &kv, None, &mut want);
        // Elements outside the addressed block must stay untouched (NaN in both).
        let (gw, ww): (Vec<f32>, Vec<f32>) = got
            .iter()
            .zip(&want)
            .filter(|(_, w)| !w.is_nan())
            .map(|(g, w)| (*g, *w))
            .unzip();
        assert_eq!(
            got.iter().filter(|v| v.is_nan()).count(),
            want.iter().filter(|v| v.is_nan()).count(),
            "{layout:?}: wrote outside the block"
        );
        assert_close(&format!("strided {layout:?}"), &gw, &ww, 1e-4);
    }
}

#[test]
fn mismatched_linear_shapes_name_the_tensors() {
    let tx = upload("tokens", &[4, 8], &[0.0; 32]);
    let tw = upload("proj.weight", &[6, 7], &[0.0; 42]);
    let out = poisoned("out", &[4, 6]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let (x, w, o) = (plan.external(&tx), plan.external(&tw), plan.external(&out));
    let e = linear::linear(&mut plan, x, w, None, o)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tokens") && e.contains("proj.weight"), "{e}");
}

#[test]
fn oversize_tensor_is_an_error_naming_it_and_the_limit() {
    let limit = gpu().limits().max_storage_buffer_binding_size as usize;
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let e = plan
        .temp("huge_scores", &[limit / 4 + 1])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("huge_scores")
            && e.contains("max_storage_buffer_binding_size")
            && e.contains(&limit.to_string()),
        "{e}"
    );
}
