use crate::common::*;
use hopgpu::kernels::mask_loss::{self, cpu};

fn masks(w: usize, h: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let n = w * h;
    let disc = |cx: f32, cy: f32, r: f32| {
        (0..n).map(move |i| {
            (((i % w) as f32 - cx).powi(2) + ((i / w) as f32 - cy).powi(2) < r * r) as u8 as f32
        })
    };
    let alpha: Vec<f32> = (0..n)
        .map(|_| rng.uniform().abs())
        .zip(disc(w as f32 * 0.45, h as f32 * 0.5, w as f32 * 0.3))
        .map(|(u, d)| (0.7 * d + 0.3 * u).min(1.0))
        .collect();
    let target: Vec<f32> = disc(w as f32 * 0.55, h as f32 * 0.45, w as f32 * 0.28).collect();
    let hand: Vec<f32> = disc(w as f32 * 0.3, h as f32 * 0.3, w as f32 * 0.12)
        .map(|x| 0.8 * x)
        .collect();
    let occ: Vec<f32> = (0..n).map(|i| ((i % w) > w * 4 / 5) as u8 as f32).collect();
    (alpha, target, hand, occ)
}

#[test]
fn gpu_matches_twin() {
    for &(w, h) in &[(1usize, 1usize), (7, 5), (33, 17), (257, 33)] {
        let (alpha, target, hand, occ) = masks(w, h, 210);
        let t = [
            upload("alpha", &[h, w], &alpha),
            upload("target", &[h, w], &target),
            upload("hand", &[h, w], &hand),
            upload("occ", &[h, w], &occ),
        ];
        let losses = poisoned("losses", &[2]);
        let g = hopgpu::gpu::Gpu::zeros(gpu(), "g", &[h, w]).unwrap();
        let mut plan = hopgpu::PlanBuilder::new(gpu());
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let (gv, lv) = (plan.external(&g), plan.external(&losses));
        let form = mask_loss::MaskLossForm::Hopgpu;
        mask_loss::mask_loss(&mut plan, w, h, 0.01, form, v[0], v[1], v[2], v[3], gv, lv).unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let a64: Vec<f64> = alpha.iter().map(|&x| x as f64).collect();
        let (li, lc, grad) = cpu::mask_loss(w, 0.01, &a64, &target, &hand, &occ);
        let got_l = gpu().download(&losses).unwrap();
        assert_close(
            &format!("mask losses {w}x{h}"),
            &got_l,
            &[li as f32, lc as f32],
            1e-4,
        );
        let want: Vec<f32> = grad.iter().map(|&x| x as f32).collect();
        assert_close(
            &format!("mask gradient {w}x{h}"),
            &gpu().download(&g).unwrap(),
            &want,
            1e-4,
        );
    }
}

#[test]
fn twin_gradient_matches_central_differences() {
    let (w, h) = (20usize, 14usize);
    let (alpha, target, hand, occ) = masks(w, h, 211);
    let a64: Vec<f64> = alpha.iter().map(|&x| x as f64).collect();
    let lambda = 0.05;
    let total = |a: &[f64]| {
        let (li, lc, _) = cpu::mask_loss(w, lambda, a, &target, &hand, &occ);
        li + lambda * lc
    };
    let (_, _, grad) = cpu::mask_loss(w, lambda, &a64, &target, &hand, &occ);
    let eps = 1e-6;
    let mut num = Vec::new();
    let mut ana = Vec::new();
    for i in 0..w * h {
        // The clamp at the hand mask has a kink: skip pixels sitting on it.
        if (a64[i] - hand[i] as f64).abs() < 1e-3 {
            continue;
        }
        let (mut p, mut m) = (a64.clone(), a64.clone());
        p[i] += eps;
        m[i] -= eps;
        num.push(((total(&p) - total(&m)) / (2.0 * eps)) as f32);
        ana.push(grad[i] as f32);
    }
    assert!(num.len() > w * h / 2);
    assert_close("∂L/∂α vs central differences", &ana, &num, 1e-5);
    // Known value: identical masks, no occluder → IoU loss 0 and centroid distance 0.
    let same: Vec<f64> = target.iter().map(|&x| x as f64).collect();
    let (li, lc, _) = cpu::mask_loss(
        w,
        lambda,
        &same,
        &target,
        &vec![0.0; w * h],
        &vec![0.0; w * h],
    );
    assert!(li.abs() < 1e-12 && lc.abs() < 1e-12);
}

#[test]
fn batch_slices_match_twin_with_weights_and_slots() {
    use mask_loss::{MaskShape, MaskWeights, Masks};
    let (w, h, batch, stride, slot) = (19usize, 11usize, 3usize, 5usize, 2usize);
    let (_, target, hand, occ) = masks(w, h, 212);
    let alphas: Vec<Vec<f32>> = (0..batch as u64).map(|b| masks(w, h, 300 + b).0).collect();
    let flat: Vec<f32> = alphas.iter().flatten().copied().collect();
    let t = [
        upload("alpha", &[batch, h, w], &flat),
        upload("target", &[h, w], &target),
        upload("hand", &[h, w], &hand),
        upload("occ", &[h, w], &occ),
    ];
    let losses = poisoned("losses", &[batch, stride]);
    let g = poisoned("g", &[batch, h, w]);
    let mut plan = hopgpu::PlanBuilder::new(gpu());
    let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
    let (gv, lv) = (plan.external(&g), plan.external(&losses));
    let masks = Masks {
        target: v[1],
        hand: v[2],
        occluder: v[3],
    };
    let shape = MaskShape {
        batch,
        width: w,
        height: h,
    };
    let weights = MaskWeights {
        iou: 0.5,
        centroid: 0.03,
    };
    mask_loss::mask_loss_batch(
        &mut plan,
        shape,
        weights,
        mask_loss::MaskLossForm::Hopgpu,
        v[0],
        masks,
        gv,
        lv,
        (stride, slot),
    )
    .unwrap();
    plan.build().unwrap().run(gpu()).unwrap();
    let got_l = gpu().download(&losses).unwrap();
    let got_g = gpu().download(&g).unwrap();
    for (b, alpha) in alphas.iter().enumerate() {
        let a64: Vec<f64> = alpha.iter().map(|&x| x as f64).collect();
        // The twin's gradient is ∂(L_iou + λ L_c); with weight w on L_iou, combine two runs:
        // ∂(w L_iou + λ L_c) = w ∂(L_iou + 0) + ∂(0 + λ L_c) via λ = 0 and linearity.
        let (li, lc, g_iou) = cpu::mask_loss(w, 0.0, &a64, &target, &hand, &occ);
        let (_, _, g_both) = cpu::mask_loss(w, 0.03, &a64, &target, &hand, &occ);
        let want: Vec<f32> = g_iou
            .iter()
            .zip(&g_both)
            .map(|(gi, gb)| (0.5 * gi + (gb - gi)) as f32)
            .collect();
        assert_close(
            &format!("batch {b} losses"),
            &got_l[b * stride + slot..b * stride + slot + 2],
            &[li as f32, lc as f32],
            1e-4,
        );
        assert_close(
            &format!("batch {b} gradient"),
            &got_g[b * w * h..(b + 1) * w * h],
            &want,
            1e-4,
        );
    }
}

/// Soft masks in [0, 1], as bilinear resizing leaves them: discs and a band with ramps of a
/// few pixels, a noisy silhouette; α + target exceeds 1 inside both, so the union's clamp acts.
fn soft_masks(w: usize, h: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Rng::new(seed);
    let n = w * h;
    let ramp = 2.5f32;
    let disc = |cx: f32, cy: f32, r: f32| {
        (0..n).map(move |i| {
            let d = (((i % w) as f32 - cx).powi(2) + ((i / w) as f32 - cy).powi(2)).sqrt();
            ((r - d) / ramp + 0.5).clamp(0.0, 1.0)
        })
    };
    let (wf, hf) = (w as f32, h as f32);
    let alpha: Vec<f32> = disc(wf * 0.45, hf * 0.5, wf.min(hf) * 0.4)
        .map(|d| (0.8 * d + 0.25 * rng.uniform().abs()).min(1.0))
        .collect();
    let target: Vec<f32> = disc(wf * 0.55, hf * 0.45, wf.min(hf) * 0.35).collect();
    let hand: Vec<f32> = disc(wf * 0.3, hf * 0.3, wf.min(hf) * 0.2)
        .map(|x| 0.7 * x)
        .collect();
    let occ: Vec<f32> = (0..n)
        .map(|i| (((i % w) as f32 - wf * 0.75) / ramp).clamp(0.0, 1.0))
        .collect();
    (alpha, target, hand, occ)
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

#[test]
fn ec_fit_form_matches_twin_batched_with_soft_masks_and_an_empty_silhouette() {
    use mask_loss::{MaskLossForm, MaskShape, MaskWeights, Masks};
    let (stride, slot) = (5usize, 2usize);
    for &(w, h, batch) in &[
        (2usize, 2usize, 2usize),
        (7, 5, 3),
        (33, 17, 3),
        (257, 33, 4),
    ] {
        let (_, target, hand, occ) = soft_masks(w, h, 400 + w as u64);
        let mut alphas: Vec<Vec<f32>> = (0..batch as u64)
            .map(|b| soft_masks(w, h, 500 + b * 7 + w as u64).0)
            .collect();
        // Hypothesis 1 renders nothing: `cur` is all zero, its centroid the constant, and the
        // gradient still flows through the clamps where α − hand = 0 and 0 − occ = 0.
        alphas[1] = vec![0.0; w * h];
        let flat: Vec<f32> = alphas.iter().flatten().copied().collect();
        let t = [
            upload("alpha", &[batch, h, w], &flat),
            upload("target", &[h, w], &target),
            upload("hand", &[h, w], &hand),
            upload("occ", &[h, w], &occ),
        ];
        let losses = poisoned("losses", &[batch, stride]);
        let g = poisoned("g", &[batch, h, w]);
        let mut plan = hopgpu::PlanBuilder::new(gpu());
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let (gv, lv) = (plan.external(&g), plan.external(&losses));
        let (norm, empty) = (1.5 * h as f32, [0.7 * h as f32, 0.4 * w as f32]);
        let form = MaskLossForm::EcFit {
            centroid_norm: norm,
            empty_centroid: empty,
        };
        let weights = MaskWeights {
            iou: 0.6,
            centroid: 0.4,
        };
        let masks = Masks {
            target: v[1],
            hand: v[2],
            occluder: v[3],
        };
        let shape = MaskShape {
            batch,
            width: w,
            height: h,
        };
        mask_loss::mask_loss_batch(
            &mut plan,
            shape,
            weights,
            form,
            v[0],
            masks,
            gv,
            lv,
            (stride, slot),
        )
        .unwrap();
        plan.build().unwrap().run(gpu()).unwrap();
        let got_l = gpu().download(&losses).unwrap();
        let got_g = gpu().download(&g).unwrap();
        for (b, alpha) in alphas.iter().enumerate() {
            let (li, lc, grad) = cpu::mask_loss_ec_fit(
                w,
                (0.6, 0.4),
                norm as f64,
                [empty[0] as f64, empty[1] as f64],
                &f64s(alpha),
                &target,
                &hand,
                &occ,
            );
            let what = format!("EC-fit form {w}x{h} hypothesis {b}");
            if b == 1 {
                assert_eq!(li, 1.0, "{what}: an empty silhouette has IoU 0");
                // Where the hand mask covers every pixel (2 × 2) nothing passes the clamp.
                let flows = grad.iter().any(|&x| x != 0.0);
                assert!(flows || w < 33, "{what}: no gradient");
            }
            assert_close(
                &format!("{what} losses"),
                &got_l[b * stride + slot..b * stride + slot + 2],
                &[li as f32, lc as f32],
                1e-4,
            );
            let want: Vec<f32> = grad.iter().map(|&x| x as f32).collect();
            assert_close(
                &format!("{what} gradient"),
                &got_g[b * w * h..(b + 1) * w * h],
                &want,
                1e-4,
            );
        }
    }
}

#[test]
fn ec_fit_twin_gradient_matches_central_differences() {
    let (w, h) = (20usize, 14usize);
    let (alpha, target, hand, occ) = soft_masks(w, h, 411);
    let a64 = f64s(&alpha);
    let (wts, norm, empty) = ((0.7, 0.3), 2.0 * h as f64, [7.0, 10.0]);
    let total = |a: &[f64]| {
        let (li, lc, _) = cpu::mask_loss_ec_fit(w, wts, norm, empty, a, &target, &hand, &occ);
        wts.0 * li + wts.1 * lc
    };
    let (_, lc, grad) = cpu::mask_loss_ec_fit(w, wts, norm, empty, &a64, &target, &hand, &occ);
    assert!(lc > 1e-3, "the centroids should differ: {lc}");
    let eps = 1e-6;
    let (mut num, mut ana) = (Vec::new(), Vec::new());
    for i in 0..w * h {
        // Skip the kinks: both clamps of `cur` and the union's clamp at 1.
        let x1 = a64[i] - hand[i] as f64;
        let x2 = x1.max(0.0) - occ[i] as f64;
        let u = x2.max(0.0) + target[i] as f64;
        if x1.abs() < 1e-3 || x2.abs() < 1e-3 || (u - 1.0).abs() < 1e-3 {
            continue;
        }
        let (mut p, mut m) = (a64.clone(), a64.clone());
        p[i] += eps;
        m[i] -= eps;
        num.push(((total(&p) - total(&m)) / (2.0 * eps)) as f32);
        ana.push(grad[i] as f32);
    }
    assert!(num.len() > w * h / 2, "{} pixels checked", num.len());
    assert!(ana.iter().any(|&x| x != 0.0));
    assert_close("EC-fit ∂L/∂α vs central differences", &ana, &num, 1e-5);
}

#[test]
fn ec_fit_twin_known_values() {
    // 2 × 2, row-major; written out by hand from EC-fit's definitions.
    let alpha = [0.5, 0.8, 0.2, 0.0];
    let hand = [0.0, 0.5, 0.0, 0.0];
    let occ = [0.0, 0.0, 0.5, 0.0];
    let target = [1.0, 0.5, 0.6, 0.25];
    // cur = [0.5, 0.3, 0, 0]; the occluded pixel 2 stays in the target (no (1 − occ) there).
    let (i, u) = (0.5 + 0.3 * 0.5, 1.0 + 0.8 + 0.6 + 0.25);
    let cc = [0.0f64, 0.3 / 0.8];
    let st: f64 = 1.0 + 0.5 + 0.6 + 0.25;
    let ct = [(0.6 + 0.25) / st, (0.5 + 0.25) / st];
    let norm = 4.0;
    let want_c = ((ct[0] - cc[0]).powi(2) + (ct[1] - cc[1]).powi(2)).sqrt() / norm;
    let t32 = target.map(|x| x as f32);
    let (h32, o32) = (hand.map(|x| x as f32), occ.map(|x| x as f32));
    let (li, lc, g) =
        cpu::mask_loss_ec_fit(2, (1.0, 1.0), norm, [1.0, 1.0], &alpha, &t32, &h32, &o32);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-7;
    assert!(close(li, 1.0 - i / u), "{li} vs {}", 1.0 - i / u);
    assert!(close(lc, want_c), "{lc} vs {want_c}");
    // Pixel 2 is clamped (0.2 − 0.5 < 0); pixel 3 sits on both clamps (0 − 0 = 0), which pass
    // gradient, but it is outside the centroid's non-zero pixels: only the IoU term, −(t U − I)/U².
    assert_eq!(g[2], 0.0);
    assert!(close(g[3], -(0.25 * u - i) / (u * u)), "{}", g[3]);
    // Empty silhouette: the constant centroid; both masks empty: IoU loss 1, no NaN, no gradient.
    let zero = [0.0f32; 4];
    let (li, lc, _) =
        cpu::mask_loss_ec_fit(2, (1.0, 1.0), norm, [1.0, 1.0], &[0.0; 4], &t32, &h32, &o32);
    let d = ((ct[0] - 1.0).powi(2) + (ct[1] - 1.0).powi(2)).sqrt() / norm;
    assert!(close(li, 1.0) && close(lc, d), "{li} {lc} vs 1 {d}");
    let (li, lc, g) = cpu::mask_loss_ec_fit(
        2,
        (1.0, 1.0),
        norm,
        [1.0, 1.0],
        &[0.0; 4],
        &zero,
        &zero,
        &zero,
    );
    assert!(
        li == 1.0 && lc == 0.0 && g.iter().all(|&x| x == 0.0),
        "{li} {lc} {g:?}"
    );
}

#[test]
fn ec_fit_form_refuses_bad_constants() {
    use mask_loss::{MaskLossForm, MaskShape, MaskWeights, Masks};
    let (w, h) = (4usize, 3usize);
    for (norm, empty) in [
        (0.0f32, [1.0f32, 1.0]),
        (f32::NAN, [1.0, 1.0]),
        (3.0, [f32::INFINITY, 0.0]),
    ] {
        let t: Vec<_> = (0..4)
            .map(|k| upload(&format!("m{k}"), &[h, w], &[0.5; 12]))
            .collect();
        let g = poisoned("g", &[h, w]);
        let losses = poisoned("losses", &[2]);
        let mut plan = hopgpu::PlanBuilder::new(gpu());
        let v: Vec<_> = t.iter().map(|x| plan.external(x)).collect();
        let (gv, lv) = (plan.external(&g), plan.external(&losses));
        let e = mask_loss::mask_loss_batch(
            &mut plan,
            MaskShape {
                batch: 1,
                width: w,
                height: h,
            },
            MaskWeights {
                iou: 1.0,
                centroid: 1.0,
            },
            MaskLossForm::EcFit {
                centroid_norm: norm,
                empty_centroid: empty,
            },
            v[0],
            Masks {
                target: v[1],
                hand: v[2],
                occluder: v[3],
            },
            gv,
            lv,
            (2, 0),
        )
        .unwrap_err();
        assert!(e.to_string().contains("centroid"), "{e}");
    }
}
