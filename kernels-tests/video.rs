//! Sequences: a folder of frames through one batched plan (a padded last batch), per-frame hand
//! boxes by file name, and the predictions as an `examples/eval` file whose MDev and ACC can be
//! computed.

use crate::common::*;
use hopgpu::gpu::DType;
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::protocol::{Frame, PlanSpec, Protocol};
use hopgpu::hopformer::video::{
    list_frames, majority_class, parse_hand_boxes, parse_intrinsics, to_prediction, SequenceRunner,
};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::metrics::aggregate::keys;
use hopgpu::metrics::data::GroundTruth;
use hopgpu::metrics::evaluate::{evaluate_sequence, EvalConfig};
use hopgpu::metrics::format::{read_prediction, write_prediction};
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;

#[test]
fn a_folder_of_frames_runs_in_batches_and_evaluates_as_a_sequence() {
    let dir = std::env::temp_dir().join(format!("hopgpu_video_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (w, h) = (72u32, 56u32);
    let mut rng = Rng::new(190);
    // 16 frames: MDev's stable-contact windows need at least 15.
    for i in 0..16 {
        let rgb: Vec<u8> = (0..w * h * 3)
            .map(|_| (rng.next_u64() >> 56) as u8)
            .collect();
        let img = image::RgbImage::from_raw(w, h, rgb).unwrap();
        img.save(dir.join(format!("{i:06}.png"))).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
    let files = list_frames(&dir).unwrap();
    assert_eq!(files.len(), 16, "only the images, sorted");
    let boxes_json = r#"{"frames": {"000000.png": {"right": [5, 6, 30, 40], "left": null},
                                    "000003.png": {"right": null, "left": [40, 10, 70, 50]}}}"#;
    let boxes = parse_hand_boxes(boxes_json, "boxes.json", &files).unwrap();
    assert_eq!(
        boxes[1],
        [None, None],
        "a frame missing from the file has no hands"
    );
    let k = parse_intrinsics(r#"{"K": [[90, 0, 36], [0, 95, 28], [0, 0, 1]]}"#, "K").unwrap();

    let c = HopformerConfig::tiny();
    let store =
        WeightStore::from_bytes("tiny", &random_checkpoint(&c, DType::F32, 5).unwrap()).unwrap();
    let hands = [synthetic_hand(Side::Right), synthetic_hand(Side::Left)];
    let pool = TemplatePool::procedural().unwrap();
    let g = gpu();
    let model = Hopformer::load(g, &store, None, [&hands[0], &hands[1]], &pool).unwrap();
    let protocol = Protocol::Hopformer {
        intrinsics: Some(k),
        hand_box_scale: 1.5,
    };
    let spec = |batch| PlanSpec {
        width: w as usize,
        height: h as usize,
        batch,
        protocol,
    };
    let images: Vec<image::RgbImage> = files
        .iter()
        .map(|p| image::open(p).unwrap().to_rgb8())
        .collect();
    let frames: Vec<Frame> = images
        .iter()
        .zip(&boxes)
        .map(|(image, b)| Frame { image, hands: *b })
        .collect();
    // Batches of 3: five of 3 and a last one of 1 (padded).
    let runner = SequenceRunner::new(g, &model, &spec(3)).unwrap();
    let mut preds = Vec::new();
    for chunk in frames.chunks(3) {
        preds.extend(runner.run(g, chunk).unwrap());
    }
    assert_eq!(preds.len(), 16);
    // Frames (the first batch and the padded last one) equal batch-1 runs of them.
    let single = SequenceRunner::new(g, &model, &spec(1)).unwrap();
    for (t, f) in frames
        .iter()
        .enumerate()
        .filter(|(t, _)| *t < 4 || *t == 15)
    {
        let one = single.run(g, std::slice::from_ref(f)).unwrap().remove(0);
        assert_close(
            &format!("frame {t} right hand"),
            &preds[t].hands[0].vertices,
            &one.hands[0].vertices,
            1e-5,
        );
        assert_close(
            &format!("frame {t} object"),
            &preds[t].object_vertices[0],
            &one.object_vertices[0],
            1e-5,
        );
        assert_close(
            &format!("frame {t} logits"),
            &preds[t].class_logits,
            &one.class_logits,
            1e-5,
        );
    }
    // The sequence file round-trips and evaluates.
    let class = majority_class(&preds);
    let pred = to_prediction(&preds, class).unwrap();
    let path = dir.join("predictions.safetensors");
    write_prediction(&path, &pred).unwrap();
    let back = read_prediction(&path).unwrap();
    assert_eq!(back, pred);
    let gt_of = |p: &hopgpu::metrics::data::Prediction| GroundTruth {
        right: p.right.clone(),
        left: p.left.clone(),
        object: p.object.clone(),
        radian: p.radian.clone(),
        class: p.class.clone(),
        is_valid: vec![true; 16],
        right_valid: vec![true; 16],
        left_valid: vec![true; 16],
        part_ids: None,
        diameter: None,
        symmetric: false,
    };
    let cfg = EvalConfig::default();
    let same = evaluate_sequence("same", &back, &gt_of(&back), &cfg)
        .unwrap()
        .means();
    for key in [keys::ACC_H, keys::ACC_O] {
        let v = same[key];
        assert!(
            v.is_finite() && v.abs() < 1e-6,
            "{key} of a prediction against itself: {v}"
        );
    }
    // Ground truth in stable contact for frames 0..=14 (the object moved so that one of its
    // vertices sits on the right hand; ARCTIC's window search never closes a run that reaches
    // the last frame, so frame 15 is out of contact) with a right hand that moves differently: MDev has
    // windows, and ACC sees the motion (odd points only: the wrist, the root, stays).
    let mut gt = gt_of(&back);
    let obj = &gt.object;
    let anchor: Vec<glam::Vec3> = (0..16)
        .map(|t| gt.right.verts.get_frame(t).unwrap()[0] - obj.get_frame(t).unwrap()[0])
        .enumerate()
        .map(|(t, d)| {
            if t < 15 {
                d
            } else {
                d + glam::Vec3::splat(1.0)
            }
        })
        .collect();
    gt.object = hopgpu::metrics::frames::Frames::from_fn(16, obj.num_points(), |t, i| {
        obj.get_frame(t).unwrap()[i] + anchor[t]
    });
    let jitter = |f: &hopgpu::metrics::frames::Frames| {
        hopgpu::metrics::frames::Frames::from_fn(f.num_frames(), f.num_points(), |t, i| {
            f.get_frame(t).unwrap()[i]
                + glam::Vec3::new(0.0, 0.0, 0.002 * ((t % 2) * (i % 2)) as f32)
        })
    };
    gt.right.verts = jitter(&gt.right.verts);
    gt.right.joints = jitter(&gt.right.joints);
    let m = evaluate_sequence("contact", &back, &gt, &cfg)
        .unwrap()
        .means();
    assert!(m[keys::ACC_H] > 0.1, "ACC_h {}", m[keys::ACC_H]);
    assert!(
        m[keys::MDEV].is_finite() && m[keys::MDEV] > 0.0,
        "MDev {}",
        m[keys::MDEV]
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_sequence_inputs_are_errors_naming_the_source() {
    let frames: Vec<std::path::PathBuf> = ["a.png", "b.png"].iter().map(Into::into).collect();
    let e = parse_hand_boxes("[{\"right\": null}]", "boxes.json", &frames).unwrap_err();
    assert!(e.to_string().contains("1 box entries for 2 frames"), "{e}");
    let e = parse_hand_boxes("{\"frames\": {\"c.png\": {}}}", "boxes.json", &frames).unwrap_err();
    assert!(e.to_string().contains("`c.png`"), "{e}");
    let e = parse_hand_boxes("{\"right\": [1, 2, 0, 4]}", "boxes.json", &frames).unwrap_err();
    assert!(e.to_string().contains("boxes.json.right"), "{e}");
    let e = parse_hand_boxes("{\"middle\": null}", "b.json", &frames).unwrap_err();
    assert!(e.to_string().contains("unknown key `middle`"), "{e}");
    let e = parse_intrinsics("[[1, 0, 2], [0, 1, 2], [0, 1, 1]]", "K.json").unwrap_err();
    assert!(e.to_string().contains("K.json"), "{e}");
    let e = parse_intrinsics("100,100,50", "--intrinsics").unwrap_err();
    assert!(e.to_string().contains("3 numbers"), "{e}");
    let e = parse_intrinsics("{\"fx\": -5, \"fy\": 5, \"cx\": 1, \"cy\": 1}", "k").unwrap_err();
    assert!(e.to_string().contains("positive focal"), "{e}");
    let empty = std::env::temp_dir().join(format!("hopgpu_empty_{}", std::process::id()));
    std::fs::create_dir_all(&empty).unwrap();
    let e = list_frames(&empty).unwrap_err();
    assert!(e.to_string().contains("no .png"), "{e}");
    let _ = std::fs::remove_dir_all(&empty);
}
