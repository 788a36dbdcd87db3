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
        mask_loss::mask_loss(&mut plan, w, h, 0.01, v[0], v[1], v[2], v[3], gv, lv).unwrap();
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
