//! Training labels read back from a finished `fit::dataset` run (`data::fit_results`): a tiny
//! dataset of the synthetic EC-fit sample, fitted with few steps, then read; the labels are
//! checked against the files the fit wrote, read here independently.

use std::path::Path;

use hopgpu::data::fit_results::{read_fit_dir, ReadOptions, DEFAULT_TOLERANCE_M};
use hopgpu::fit::dataset::{self, Dataset, RunOptions, Status};
use hopgpu::fit::synthetic::{self, SyntheticOptions};
use hopgpu::fit::{self, FitConfig};
use hopgpu::hand::{synthetic_hand, Side};
use hopgpu::object::Category;

fn obj_vertices(p: &Path) -> Vec<[f32; 3]> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("v "))
        .map(|l| {
            let v: Vec<f32> = l[2..]
                .split_whitespace()
                .map(|x| x.parse().unwrap())
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f32> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap() as f32)
        .collect()
}

#[test]
fn fit_results_read_back_as_training_labels() {
    let root = std::env::temp_dir().join(format!("hopgpu-fit-results-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (data_dir, out) = (root.join("data"), root.join("out"));
    let right = synthetic_hand(Side::Right);
    let left = synthetic_hand(Side::Left);
    let s = synthetic::generate(
        crate::common::gpu(),
        &right,
        &SyntheticOptions {
            category: Category::Can,
            seed: 11,
            hand_noise: true,
            contact_noise_m: 0.0,
        },
    )
    .unwrap();
    for name in ["a", "b"] {
        s.sample.save(data_dir.join(name)).unwrap();
    }
    let mut cfg = FitConfig {
        initialisations: 2,
        render_size: 24,
        ..FitConfig::hopgpu_tuned()
    };
    cfg.stage1.steps = 3;
    cfg.stage2.steps = 3;
    cfg.stage3.steps = 3;
    cfg.steps_per_submit = 3;
    let data = Dataset::discover(&data_dir).unwrap();
    let summary = data
        .run(
            &out,
            &RunOptions { rerun: false },
            |entry, dir| {
                if entry.name == "b" {
                    return Err(hopgpu::Error::Invalid("deliberate failure".into()));
                }
                let sample = fit::Sample::load(&entry.dir)?;
                let r = fit::fit(crate::common::gpu(), &sample, &right, &cfg, &mut |_| {})?;
                let faces = right.closed_faces();
                let figs = fit::figures::compute(&sample, &r, &faces);
                fit::output::write(dir, &sample, &r, &faces, &figs)?;
                Ok(dataset::Figures::new())
            },
            &mut |_| {},
        )
        .unwrap();
    assert_eq!(
        (summary.count(Status::Done), summary.count(Status::Failed)),
        (1, 1)
    );
    let classes: Vec<String> = ["mug", "can", "box"].map(String::from).to_vec();
    let opts = ReadOptions {
        classes: classes.clone(),
        mano_right: &right,
        mano_left: &left,
        tolerance_m: DEFAULT_TOLERANCE_M,
    };
    let res = read_fit_dir(&data_dir, &out, &opts).unwrap();
    assert_eq!(res.samples.len(), 1);
    assert_eq!(res.skipped.len(), 1);
    assert_eq!(res.skipped[0].0, "b");
    assert!(
        res.skipped[0].1.contains("deliberate failure"),
        "{:?}",
        res.skipped
    );
    let fs = &res.samples[0];
    let l = &fs.labels;
    assert_eq!(fs.name, "a");
    l.check("test").unwrap();
    assert!(fs.presence.hand_refined);
    // The hand: the right one, equal to the fitted hand.obj.
    assert!(l.right.present && !l.left.present);
    let hand_obj = obj_vertices(&out.join("a").join("hand.obj"));
    assert_eq!(hand_obj.len(), l.right.vertices.len());
    let d = hand_obj
        .iter()
        .zip(&l.right.vertices)
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0.0f32, f32::max);
    assert!(d < 2e-5, "hand vertices differ from hand.obj by {d} m");
    // The fit's refined MANO parameters, as params.json has them.
    let params = json(&out.join("a").join("params.json"));
    assert_eq!(floats(&params["hand"]["betas"]), l.right.betas);
    assert_eq!(
        floats(&params["hand"]["global_orient"]),
        l.right.global_orient
    );
    assert_eq!(floats(&params["hand"]["transl"]), l.right.transl);
    // Fingertips are MANO vertices 744, 320, 443, 554, 671 (keypoints 4, 8, 12, 16, 20).
    for (kp, v) in [(4, 744), (8, 320), (12, 443), (16, 554), (20, 671)] {
        let e = (0..3)
            .map(|k| (l.right.keypoints_3d[kp][k] - hand_obj[v][k]).abs())
            .fold(0.0f32, f32::max);
        assert!(e < 2e-5, "keypoint {kp} is {e} m from vertex {v}");
    }
    // K from sample.json's camera; keypoints projected with it lie in the image.
    let cam = &json(&data_dir.join("a").join("sample.json"))["camera"];
    let c = |n: &str| cam[n].as_f64().unwrap() as f32;
    assert_eq!(l.intrinsics, [c("fx"), c("fy"), c("cx"), c("cy")]);
    assert_eq!(
        (l.width, l.height),
        (fs.image.width() as usize, fs.image.height() as usize)
    );
    for (p, q) in l.right.keypoints_3d.iter().zip(&l.right.keypoints_2d) {
        let u = c("fx") * p[0] / p[2] + c("cx");
        let v = c("fy") * p[1] / p[2] + c("cy");
        assert!(
            (u - q[0]).abs() < 1e-2 && (v - q[1]).abs() < 1e-2,
            "{q:?} vs {u},{v}"
        );
        assert!((0.0..l.width as f32).contains(&u) && (0.0..l.height as f32).contains(&v));
    }
    let b = l.right.bbox.unwrap();
    assert!(l
        .right
        .keypoints_2d
        .iter()
        .all(|q| q[0] >= b[0] && q[0] <= b[2] && q[1] >= b[1] && q[1] <= b[3]));
    // The object: the sample's category in the model's class list, the fitted pose and mesh.
    assert_eq!(classes[l.object.class], "can");
    assert_eq!(l.object.name, "can");
    let object_obj = obj_vertices(&out.join("a").join("object.obj"));
    assert_eq!(object_obj.len(), l.object.vertices.len());
    let d = object_obj
        .iter()
        .zip(&l.object.vertices)
        .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
        .fold(0.0f32, f32::max);
    assert!(d < 2e-5, "object vertices differ from object.obj by {d} m");
    assert_eq!(
        floats(&params["object"]["translation_m"]),
        l.object.translation
    );
    let rot = floats(&params["object"]["rotation"]);
    assert_eq!(rot, l.object.rotation.concat());
    assert_eq!(fs.object_faces.len(), s.sample.object.mesh.faces.len());

    // A category outside the class list is skipped with the reason.
    let only_mug = ReadOptions {
        classes: vec!["mug".into()],
        ..opts.clone()
    };
    let r = read_fit_dir(&data_dir, &out, &only_mug).unwrap();
    assert!(r.samples.is_empty());
    assert!(
        r.skipped
            .iter()
            .any(|(n, why)| n == "a" && why.contains("can")),
        "{:?}",
        r.skipped
    );
    // A hand mesh that is not the parameters' hand (another model) is skipped, not read.
    let p = out.join("a").join("hand.obj");
    let good = std::fs::read_to_string(&p).unwrap();
    let moved = good.replacen("\nv ", "\nv 0.5 ", 1);
    std::fs::write(&p, &moved).unwrap();
    let r = read_fit_dir(&data_dir, &out, &opts).unwrap();
    assert!(
        r.samples.is_empty()
            && r.skipped
                .iter()
                .any(|(n, why)| n == "a" && why.contains("hand.obj")),
        "{:?}",
        r.skipped
    );
    // Corrupt files: errors naming them.
    std::fs::write(&p, good.replacen("\nv ", "\nv x", 1)).unwrap();
    let e = read_fit_dir(&data_dir, &out, &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hand.obj"), "{e}");
    std::fs::write(&p, &good).unwrap();
    let pp = out.join("a").join("params.json");
    let text = std::fs::read_to_string(&pp).unwrap();
    std::fs::write(&pp, &text[..text.len() / 2]).unwrap();
    let e = read_fit_dir(&data_dir, &out, &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("params.json"), "{e}");
    std::fs::write(&pp, text.replace("\"scale\"", "\"scale_\"")).unwrap();
    let e = read_fit_dir(&data_dir, &out, &opts)
        .unwrap_err()
        .to_string();
    assert!(e.contains("params.json") && e.contains("scale"), "{e}");
    std::fs::write(&pp, &text).unwrap();
    assert_eq!(
        read_fit_dir(&data_dir, &out, &opts).unwrap().samples.len(),
        1
    );
    // Without done.json the sample is unfinished: skipped, with the reason.
    std::fs::remove_file(out.join("a").join("done.json")).unwrap();
    let r = read_fit_dir(&data_dir, &out, &opts).unwrap();
    assert!(r.samples.is_empty());
    assert!(
        r.skipped
            .iter()
            .any(|(n, why)| n == "a" && why.contains("done.json")),
        "{:?}",
        r.skipped
    );
    let _ = std::fs::remove_dir_all(&root);
}
