//! The `wilor` → `fit` chain on a small synthetic image, through the library calls the two
//! examples make: WiLoR (random weights of the tiny config, the synthetic MANO) on the
//! synthetic sample's hand box, its frame hand written as the sample's hand initialisation
//! (mesh + MANO parameters, WiLoR's camera), the sample saved and loaded, and EC-fit run on it.

use crate::common::*;
use hopgpu::fit::synthetic::{self, SyntheticOptions};
use hopgpu::fit::{self, FitConfig, HandInit, Sample};
use hopgpu::hand::{forward_cpu, synthetic_hand, HandPose, Side};
use hopgpu::hopformer::wilor_model::{
    estimate, random_store, HandCrop, WilorModel, WilorModelConfig, DEMO_RESCALE,
};
use hopgpu::object::Category;

/// The hand mask's bounding box `[x0, y0, x1, y1]` (pixels).
fn mask_box(s: &Sample) -> [f64; 4] {
    let m = &s.hand_mask;
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for y in 0..m.height {
        for x in 0..m.width {
            if m.data[y * m.width + x] > 0.5 {
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
            }
        }
    }
    [x0 as f64, y0 as f64, x1 as f64, y1 as f64]
}

#[test]
fn wilor_hand_initialises_fit() {
    let g = gpu();
    let right = synthetic_hand(Side::Right);
    let syn = synthetic::generate(
        g,
        &right,
        &SyntheticOptions {
            category: Category::Can,
            seed: 3,
            hand_noise: false,
            contact_noise_m: 0.0,
        },
    )
    .expect("synthetic sample");
    let mut s = syn.sample.clone();
    let (w, h) = (s.camera.width as u32, s.camera.height as u32);
    // A synthetic frame: a colour ramp with the hand's silhouette drawn in skin tone.
    let img = image::RgbImage::from_fn(w, h, |x, y| {
        let mx = x as usize * s.hand_mask.width / w as usize;
        let my = y as usize * s.hand_mask.height / h as usize;
        if s.hand_mask.data[my * s.hand_mask.width + mx] > 0.5 {
            image::Rgb([220, 170, 140])
        } else {
            image::Rgb([(x * 255 / w) as u8, (y * 255 / h) as u8, 90])
        }
    });
    let bbox = mask_box(&s);
    let cfg = WilorModelConfig::tiny();
    let store = random_store(&cfg, 5).unwrap();
    let model = WilorModel::load(g, &store, "", &cfg, &right).unwrap();
    let plan = model
        .plan_frame(g, img.width() as usize, img.height() as usize, 2)
        .unwrap();
    // The same box as a right and as a left hand in one batch.
    let crops = [true, false].map(|r| HandCrop::from_box(bbox, r, DEMO_RESCALE).unwrap());
    let (out, frames) = estimate(g, &model, &plan, &img, &crops).unwrap();
    assert_eq!(out.batch, 2);
    // Both crops come from one box: the left one is the right one mirrored, so the two
    // estimates differ (a random model is not mirror-symmetric).
    assert!(rel_err(&out.vertices[..778 * 3], &out.vertices[778 * 3..]) > 1e-6);
    for f in &frames {
        // The MANO parameters written for this side's MANO model reproduce the posed mesh
        // (mirrored rotations for the left hand, on the mirrored left model).
        let m = synthetic_hand(f.side);
        let p = &f.mano;
        let h = forward_cpu(
            &m,
            HandPose::AxisAngle,
            p.flat_hand_mean,
            &p.betas,
            &p.global_orient,
            &p.hand_pose,
            [p.transl[0], p.transl[1], p.transl[2]],
        );
        let v: Vec<f32> = h.vertices.iter().map(|&x| x as f32).collect();
        assert_close(
            &format!("{:?} MANO params vs mesh", f.side),
            &v,
            &f.posed_vertices(),
            1e-5,
        );
        assert!(f.cam_t_full[2] > 0.0 && f.cam_t_full.iter().all(|x| x.is_finite()));
        // WiLoR blurs before crops over 2.2 × the input side (here 64 px), and so does hopgpu.
        let factor = crops[0].size / 64.0 / 2.0;
        match f.antialias_sigma {
            Some(sigma) => assert!(factor > 1.1 && (sigma - (factor - 1.0) / 2.0).abs() < 1e-12),
            None => assert!(factor <= 1.1),
        }
    }
    // The right hand as the sample's hand initialisation, in WiLoR's camera.
    let f = &frames[0];
    s.camera = f.camera();
    s.image = Some(img);
    s.hand = f.hand_init(&right.faces);
    let dir = std::env::temp_dir().join(format!("hopgpu-wilor-chain-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    s.save(&dir).unwrap();
    let loaded = Sample::load(&dir).unwrap();
    let HandInit::Mesh(mesh) = &loaded.hand else {
        panic!("the hand initialisation should be a mesh with MANO parameters");
    };
    assert_close("saved mesh", &mesh.vertices, &f.posed_vertices(), 1e-6);
    assert_eq!(mesh.mano.as_ref().map(|m| m.flat_hand_mean), Some(true));
    assert!(
        (loaded.camera.fx / s.hand_mask.width as f32 * w as f32 - f.focal).abs() < 1e-2 * f.focal
    );
    let mut fc = FitConfig {
        initialisations: 2,
        render_size: 32,
        steps_per_submit: 5,
        ..FitConfig::hopgpu_tuned()
    };
    fc.stage1.steps = 5;
    fc.stage2.steps = 5;
    fc.stage3.steps = 5;
    let r = fit::fit(g, &loaded, &right, &fc, &mut |_| {}).unwrap();
    assert!(r.translation.iter().all(|x| x.is_finite()) && r.scale.is_finite());
    let hp = r
        .hand_params
        .expect("stage 3 ran from WiLoR's MANO parameters");
    assert!(hp.hand_pose.iter().all(|x| x.is_finite()));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn wilor_model_names_every_weight_problem() {
    let cfg = WilorModelConfig::tiny();
    let good = random_store(&cfg, 1).unwrap();
    let mut tensors: Vec<(String, hopgpu::nn::weights::HostTensor)> = good
        .names()
        .iter()
        .filter(|n| !n.ends_with("deconv.deconv.1.4.running_var"))
        .map(|n| (n.to_string(), good.get(n).unwrap().clone()))
        .collect();
    // A mis-shaped refinement weight, a non-finite backbone one, an unexpected tensor.
    for (n, t) in tensors.iter_mut() {
        if n == "refine_net.dec_cam.weight" {
            t.shape = vec![t.shape[1], t.shape[0]];
        }
        if n == "backbone.last_norm.bias" {
            t.bytes[..4].copy_from_slice(&f32::NAN.to_le_bytes());
        }
    }
    let extra = good.get("refine_net.dec_cam.bias").unwrap().clone();
    tensors.push(("refine_net.extra.bias".into(), extra.clone()));
    tensors.push(("discriminator.x".into(), extra));
    let bad = hopgpu::nn::WeightStore::from_tensors("bad", tensors, Default::default());
    let e = WilorModel::load(gpu(), &bad, "", &cfg, &synthetic_hand(Side::Right))
        .unwrap_err()
        .to_string();
    for want in [
        "refine_net.deconv.deconv.1.4.running_var",
        "refine_net.dec_cam.weight",
        "backbone.last_norm.bias",
        "unexpected tensor `refine_net.extra.bias`",
    ] {
        assert!(e.contains(want), "{want} not in: {e}");
    }
    assert!(!e.contains("discriminator"), "{e}");
    // A left MANO model is refused.
    assert!(WilorModel::load(gpu(), &good, "", &cfg, &synthetic_hand(Side::Left)).is_err());
}

#[test]
fn estimate_is_one_submit_and_equals_the_model_on_the_twins_crops() {
    use hopgpu::gpu::Gpu;
    use hopgpu::kernels::preprocess::{cpu as pre, BoxCropDesc};
    let g = Gpu::new().unwrap(); // own device: exact submit count
    let right = hopgpu::hand::synthetic_hand(hopgpu::hand::Side::Right);
    let cfg = WilorModelConfig::tiny();
    let store = random_store(&cfg, 8).unwrap();
    let model = WilorModel::load(&g, &store, "", &cfg, &right).unwrap();
    let (w, h) = (120u32, 90u32);
    let mut rng = Rng::new(200);
    let raw: Vec<u8> = (0..w * h * 3)
        .map(|_| (rng.next_u64() >> 56) as u8)
        .collect();
    let img = image::RgbImage::from_raw(w, h, raw.clone()).unwrap();
    let crops = [
        HandCrop::from_box([20.0, 15.0, 60.0, 70.0], true, DEMO_RESCALE).unwrap(),
        HandCrop::from_box([70.0, 30.0, 110.0, 80.0], false, DEMO_RESCALE).unwrap(),
    ];
    let plan = model.plan_frame(&g, w as usize, h as usize, 2).unwrap();
    plan.set_frame(&g, &img, &crops, cfg.image_size).unwrap();
    let before = g.submit_count();
    plan.run(&g).unwrap();
    assert_eq!(g.submit_count() - before, 1, "crops and model: one submit");
    let (out, _) = estimate(&g, &model, &plan, &img, &crops).unwrap();
    // The same model on crops from the crop kernel's twin, through the crop-input plan.
    let s = cfg.image_size;
    let items: Vec<_> = crops.iter().map(|c| c.box_crop(0, s)).collect();
    let d = BoxCropDesc::imagenet(w as usize, h as usize, 1, 2, s, s);
    let x = pre::crop_boxes_antialias(&d, &raw, &items);
    let two = model.plan(&g, 2).unwrap();
    two.set_input(&g, &x).unwrap();
    two.run(&g).unwrap();
    let want = two.outputs(&g).unwrap();
    assert_close("vertices", &out.vertices, &want.vertices, 1e-5);
    assert_close("pred_cam_t", &out.pred_cam_t, &want.pred_cam_t, 1e-5);
}
