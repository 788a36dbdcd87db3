//! HOPformer's input protocol and batching through the whole model: per-hand crops (the left
//! mirrored, a missing hand all zeros), the frame's centre square, intrinsics rescaled to the
//! object view, and batch > 1 — GPU against the per-frame CPU twin.

use crate::common::*;
use hopgpu::gpu::{DType, Gpu};
use hopgpu::hand::{synthetic_hand, ManoModel, Side};
use hopgpu::hopformer::model::{cpu_forward_frame, Hopformer, HopformerConfig, InferencePlan};
use hopgpu::hopformer::protocol::{Frame, HandBox, Intrinsics, PlanSpec, Protocol};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;

struct Setup {
    c: HopformerConfig,
    store: WeightStore,
    hands: [ManoModel; 2],
    pool: TemplatePool,
}

fn setup() -> Setup {
    let c = HopformerConfig::tiny();
    let bytes = random_checkpoint(&c, DType::F32, 11).unwrap();
    Setup {
        store: WeightStore::from_bytes("tiny random", &bytes).unwrap(),
        c,
        hands: [synthetic_hand(Side::Right), synthetic_hand(Side::Left)],
        pool: TemplatePool::procedural().unwrap(),
    }
}

fn random_image(rng: &mut Rng, w: usize, h: usize) -> image::RgbImage {
    let rgb: Vec<u8> = (0..w * h * 3)
        .map(|_| (rng.next_u64() >> 56) as u8)
        .collect();
    image::RgbImage::from_raw(w as u32, h as u32, rgb).unwrap()
}

/// Checks every kept output of frame `t` of a run against the twin of that frame alone.
fn check_frame(
    gpu: &Gpu,
    plan: &InferencePlan,
    s: &Setup,
    t: usize,
    image: &image::RgbImage,
    hands: [Option<HandBox>; 2],
    what: &str,
) {
    let spec = PlanSpec {
        batch: 1,
        ..plan.spec
    };
    let m = [&s.hands[0], &s.hands[1]];
    let want = cpu_forward_frame(&s.store, &s.c, m, &s.pool, &spec, image.as_raw(), hands).unwrap();
    let b = plan.spec.batch;
    let slice = |v: Vec<f32>| {
        let n = v.len() / b;
        v[t * n..(t + 1) * n].to_vec()
    };
    let v = &plan.values;
    for (i, (val, want)) in v.head.tokens.iter().zip(&want.head).enumerate() {
        let got = slice(plan.read(gpu, *val).unwrap());
        assert_close(
            &format!("{what}: frame {t} head output {i}"),
            &got,
            want,
            1e-4,
        );
    }
    let got = slice(plan.read(gpu, v.class_probs).unwrap());
    assert_close(
        &format!("{what}: frame {t} classes"),
        &got,
        &want.class_probs,
        1e-4,
    );
    for side in 0..2 {
        let got = slice(plan.read(gpu, v.hand_vertices[side]).unwrap());
        let w = &want.hand_vertices[side];
        assert_close(
            &format!("{what}: frame {t} hand {side} vertices"),
            &got,
            w,
            1e-4,
        );
        // The 2D keypoints are the keypoints through the frame's camera.
        let kp = slice(plan.read(gpu, v.hand_keypoints[side]).unwrap());
        let k = plan.frame_intrinsics;
        let proj: Vec<f32> = kp
            .chunks_exact(3)
            .flat_map(|p| [k.fx * p[0] / p[2] + k.cx, k.fy * p[1] / p[2] + k.cy])
            .collect();
        let got = slice(plan.read(gpu, v.hand_keypoints_2d[side]).unwrap());
        assert_close(
            &format!("{what}: frame {t} hand {side} 2D"),
            &got,
            &proj,
            1e-5,
        );
    }
    for (k, (val, want)) in v
        .object_vertices
        .iter()
        .zip(&want.object_vertices)
        .enumerate()
    {
        let got = slice(plan.read(gpu, *val).unwrap());
        assert_close(&format!("{what}: frame {t} object {k}"), &got, want, 1e-4);
    }
}

#[test]
fn hopformer_protocol_batch_of_three_matches_the_twin_frame_by_frame() {
    let s = setup();
    let gpu = Gpu::new().unwrap(); // own device: exact submit count
    let model = Hopformer::load(&gpu, &s.store, None, [&s.hands[0], &s.hands[1]], &s.pool).unwrap();
    let (w, h) = (90usize, 64usize);
    let mut rng = Rng::new(180);
    let images: Vec<_> = (0..3).map(|_| random_image(&mut rng, w, h)).collect();
    // Both hands (one box partly outside the frame), the right only, none.
    let hands: [[Option<HandBox>; 2]; 3] = [
        [
            Some([50.0, 10.5, 80.0, 40.0]),
            Some([-6.0, 30.0, 20.0, 70.0]),
        ],
        [Some([10.0, 12.0, 25.0, 50.0]), None],
        [None, None],
    ];
    let k = Intrinsics {
        fx: 120.0,
        fy: 110.0,
        cx: 47.0,
        cy: 30.5,
    };
    let spec = PlanSpec {
        width: w,
        height: h,
        batch: 3,
        protocol: Protocol::Hopformer {
            intrinsics: Some(k),
            hand_box_scale: 1.25,
        },
    };
    let plan = model.plan_with(&gpu, &spec).unwrap();
    let frames: Vec<Frame> = images
        .iter()
        .zip(&hands)
        .map(|(image, h)| Frame { image, hands: *h })
        .collect();
    plan.set_frames(&gpu, &frames).unwrap();
    let before = gpu.submit_count();
    plan.plan.run(&gpu).unwrap();
    assert_eq!(gpu.submit_count() - before, 1, "a batch = one submit");
    for t in 0..3 {
        check_frame(
            &gpu,
            &plan,
            &s,
            t,
            &images[t],
            hands[t],
            "HOPformer protocol, K",
        );
    }
    // K rescaled to the object view: the centre square of a 90×64 frame is x0 = 13, side 64.
    let kv = plan.view_intrinsics;
    let r = s.c.object_input as f32 / 64.0;
    assert_close(
        "K'",
        &kv.array(),
        &[120.0 * r, 110.0 * r, (47.0 - 13.0) * r, 30.5 * r],
        1e-6,
    );
}

#[test]
fn shared_crop_batch_matches_the_twin_and_the_batch_one_plan() {
    let s = setup();
    let g = gpu();
    let model = Hopformer::load(g, &s.store, None, [&s.hands[0], &s.hands[1]], &s.pool).unwrap();
    let (w, h) = (64usize, 48usize);
    let mut rng = Rng::new(181);
    let images: Vec<_> = (0..2).map(|_| random_image(&mut rng, w, h)).collect();
    let crop = (5.0, -3.0, 50.0);
    let spec = PlanSpec {
        width: w,
        height: h,
        batch: 2,
        protocol: Protocol::SharedCrop { crop },
    };
    let plan = model.plan_with(g, &spec).unwrap();
    let frames: Vec<Frame> = images
        .iter()
        .map(|image| Frame {
            image,
            hands: [None, None],
        })
        .collect();
    plan.set_frames(g, &frames).unwrap();
    plan.plan.run(g).unwrap();
    for (t, image) in images.iter().enumerate() {
        check_frame(g, &plan, &s, t, image, [None, None], "shared crop");
    }
    // Frame 1 of the batch equals the batch-1 plan on that frame.
    let one = model.plan(g, w, h, crop).unwrap();
    one.set_image(g, &images[1]).unwrap();
    one.plan.run(g).unwrap();
    let got = plan.read(g, plan.values.hand_vertices[1]).unwrap();
    let single = one.read(g, one.values.hand_vertices[1]).unwrap();
    assert_close("batch vs single", &got[got.len() / 2..], &single, 1e-6);
}

#[test]
fn a_missing_hand_ignores_the_image_and_a_box_does_not() {
    let s = setup();
    let g = gpu();
    let model = Hopformer::load(g, &s.store, None, [&s.hands[0], &s.hands[1]], &s.pool).unwrap();
    let (w, h) = (96usize, 48usize);
    let mut rng = Rng::new(182);
    let a = random_image(&mut rng, w, h);
    // b: the same centre square (x 24..72, with the bilinear taps a pixel beyond its edges),
    // different pixels elsewhere.
    let mut b = random_image(&mut rng, w, h);
    for y in 0..h as u32 {
        for x in 22..74u32 {
            b.put_pixel(x, y, *a.get_pixel(x, y));
        }
    }
    let spec = PlanSpec {
        width: w,
        height: h,
        batch: 2,
        protocol: Protocol::Hopformer {
            intrinsics: None,
            hand_box_scale: 1.0,
        },
    };
    let plan = model.plan_with(g, &spec).unwrap();
    let outputs = |hands: [Option<HandBox>; 2]| {
        let frames = [Frame { image: &a, hands }, Frame { image: &b, hands }];
        plan.set_frames(g, &frames).unwrap();
        plan.plan.run(g).unwrap();
        let v = plan.read(g, plan.values.head.tokens[0]).unwrap();
        let n = v.len() / 2;
        (v[..n].to_vec(), v[n..].to_vec())
    };
    let (x, y) = outputs([None, None]);
    assert_eq!(
        x, y,
        "no hand boxes: pixels outside the object square must not matter"
    );
    // A left-hand box outside the centre square sees the difference.
    let (x, y) = outputs([None, Some([2.0, 5.0, 20.0, 30.0])]);
    assert!(
        rel_err(&x, &y) > 1e-4,
        "a hand crop outside the square must change the output"
    );
}

#[test]
fn translation_depth_follows_the_focal_length_of_k() {
    let s = setup();
    let g = gpu();
    let model = Hopformer::load(g, &s.store, None, [&s.hands[0], &s.hands[1]], &s.pool).unwrap();
    let (w, h) = (64usize, 64usize);
    let img = random_image(&mut Rng::new(183), w, h);
    let depth = |f: f32| {
        let k = Intrinsics {
            fx: f,
            fy: f,
            cx: 32.0,
            cy: 32.0,
        };
        let spec = PlanSpec {
            width: w,
            height: h,
            batch: 1,
            protocol: Protocol::Hopformer {
                intrinsics: Some(k),
                hand_box_scale: 1.0,
            },
        };
        let plan = model.plan_with(g, &spec).unwrap();
        let f = Frame {
            image: &img,
            hands: [Some([10.0, 10.0, 40.0, 30.0]), None],
        };
        plan.set_frames(g, &[f]).unwrap();
        plan.plan.run(g).unwrap();
        plan.read(g, plan.values.object_translation).unwrap()
    };
    let (t1, t2) = (depth(100.0), depth(300.0));
    assert_close("tx, ty do not depend on f", &t2[..2], &t1[..2], 1e-6);
    assert_close("tz ∝ f", &[t2[2]], &[3.0 * t1[2]], 1e-5);
}

#[test]
fn bad_protocol_inputs_are_errors_naming_what_is_wrong() {
    let s = setup();
    let g = gpu();
    let model = Hopformer::load(g, &s.store, None, [&s.hands[0], &s.hands[1]], &s.pool).unwrap();
    let hop = |intrinsics, hand_box_scale| PlanSpec {
        width: 32,
        height: 32,
        batch: 1,
        protocol: Protocol::Hopformer {
            intrinsics,
            hand_box_scale,
        },
    };
    let bad_k = Intrinsics {
        fx: -1.0,
        fy: 1.0,
        cx: 0.0,
        cy: 0.0,
    };
    let e = model
        .plan_with(g, &hop(Some(bad_k), 1.0))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("intrinsics"), "{e}");
    let e = model
        .plan_with(g, &hop(None, f32::NAN))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("hand box scale"), "{e}");
    let plan = model.plan_with(g, &hop(None, 1.0)).unwrap();
    let img = image::RgbImage::new(32, 32);
    let flipped = Frame {
        image: &img,
        hands: [None, Some([20.0, 5.0, 10.0, 9.0])],
    };
    let e = plan.set_frames(g, &[flipped]).unwrap_err().to_string();
    assert!(e.contains("frame 0: left hand box"), "{e}");
    let e = plan.set_frames(g, &[]).unwrap_err().to_string();
    assert!(e.contains("frames") && e.contains("batch"), "{e}");
    let small = image::RgbImage::new(16, 32);
    let e = plan
        .set_frames(
            g,
            &[Frame {
                image: &small,
                hands: [None, None],
            }],
        )
        .unwrap_err();
    assert!(e.to_string().contains("frame 0"), "{e}");
}
