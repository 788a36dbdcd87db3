//! Published EC-fit's input folders: our own folder in its layout (masks and what OpenCV makes
//! of them from `ecfit/make_fixture.py`, the `wilor_output.pkl` fixture of `pickles/`), read
//! by `fit::ecfit::load` as EC-fit reads it.

use std::path::{Path, PathBuf};

use hopgpu::fit::ecfit;
use hopgpu::fit::sample::Mask;
use hopgpu::fit::HandInit;
use hopgpu::hand::{forward_cpu, synthetic_hand, HandPose, Side};
use hopgpu::object::{Category, Template};

fn here(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("kernels-tests")
        .join(name)
}

/// WiLoR's binary PLY (the fuzz target's writer).
fn write_ply(path: &Path, v: &[f32], f: &[[u32; 3]]) {
    std::fs::write(path, crate::fuzz::ecfit::ply(v, f)).unwrap();
}

/// An EC-fit folder named like EPIC-Contact's (left hand, mug) in a fresh temporary directory.
fn folder(tag: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("hopgpu-ecfit-{tag}-{}", std::process::id()));
    let dir = root.join("P00_00_100_200_left_mug");
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&dir).unwrap();
    for f in [
        "frame_0000000042.jpg",
        "hand_mask.png",
        "object_mask.png",
        "occ_obj_mask.png",
    ] {
        std::fs::copy(here("ecfit").join(f), dir.join(f)).unwrap();
    }
    std::fs::copy(
        here("pickles").join("wilor_output.pkl"),
        dir.join("wilor_output.pkl"),
    )
    .unwrap();
    let w = hopgpu::fit::wilor_output::WilorOutput::load(&dir.join("wilor_output.pkl")).unwrap();
    let m = w.left.as_ref().unwrap().mano_params(Side::Left);
    let model = synthetic_hand(Side::Left);
    let t = [m.transl[0], m.transl[1], m.transl[2]];
    let hand = forward_cpu(
        &model,
        HandPose::AxisAngle,
        true,
        &m.betas,
        &m.global_orient,
        &m.hand_pose,
        t,
    );
    let hv: Vec<f32> = hand.vertices.iter().map(|&x| x as f32).collect();
    write_ply(&dir.join("left_hand_posed_mesh.ply"), &hv, &model.faces);
    let mug = Template::procedural(&Category::Mug).unwrap();
    let ov: Vec<f32> = mug.mesh.vertices.iter().flatten().copied().collect();
    hopgpu::io::obj::write_obj(dir.join("object.obj"), "mug", &ov, &mug.mesh.faces).unwrap();
    let contacts = serde_json::json!({"data": [
        {"name": "humanShapeThumb", "contactPoints": ["v 744", "v 2973"]},
        {"name": "objShapeThumb", "contactPoints": ["f 10 0.2 0.3 0.5", "f 11 0.1 0.1 0.8"]},
        {"name": "humanShapeIndex", "contactPoints": ["v 320"]},
        {"name": "objShapeIndex", "contactPoints": ["f 40 0.5 0.5 0.0"]},
        {"name": "humanShapePalm", "contactPoints": ["v 100"]}
    ]});
    std::fs::write(
        dir.join("corresponding_contacts.json"),
        contacts.to_string(),
    )
    .unwrap();
    dir
}

/// A 16-bit PNG of values in [0, 1] (value × 65535).
fn expected(name: &str) -> Mask {
    let img = image::open(here("ecfit").join(name)).unwrap().to_luma16();
    Mask {
        width: img.width() as usize,
        height: img.height() as usize,
        data: img.pixels().map(|p| p.0[0] as f32 / 65535.0).collect(),
    }
}

fn max_diff(a: &Mask, b: &Mask) -> f32 {
    assert_eq!((a.width, a.height), (b.width, b.height));
    a.data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn an_ecfit_folder_reads_as_published_ecfit_reads_it() {
    let dir = folder("read");
    let f = ecfit::load(&dir, None).unwrap();
    let s = &f.sample;
    assert_eq!(s.side, Side::Left);
    assert_eq!(s.object.category, Category::Mug);
    // EC-fit's camera: f = focal_length, principal point = img_size, 2 × img_size pixels.
    let c = s.camera;
    assert_eq!((c.fx, c.fy, c.cx, c.cy), (8906.25, 8906.25, 456.0, 256.0));
    assert_eq!((c.width, c.height), (912, 512));
    // The masks OpenCV makes (blue channel, resized; the hand's cropped to WiLoR's box).
    for (name, got) in [
        ("expected_hand_mask.png", &s.hand_mask),
        ("expected_object_mask.png", &s.object_mask),
        ("expected_occ_obj_mask.png", &s.occlusion_mask),
    ] {
        let d = max_diff(got, &expected(name));
        assert!(d < 2e-5, "{name}: differs from OpenCV's by {d}");
    }
    // The crop removed most of the hand blob, which reaches far outside the box.
    let area = |m: &Mask| m.data.iter().sum::<f32>();
    let whole = ecfit::load_soft_mask(&dir.join("hand_mask.png")).unwrap();
    assert!(area(&s.hand_mask) < 0.5 * area(&whole) * 4.0 * (456.0 * 256.0) / (854.0 * 480.0));
    // The mesh hand keeps its faces and carries WiLoR's MANO parameters for stage 3.
    match &s.hand {
        HandInit::Mesh(m) => {
            assert_eq!(m.vertices.len(), 778 * 3);
            assert_eq!(m.faces.len(), synthetic_hand(Side::Left).faces.len());
            let p = m.mano.as_ref().expect("WiLoR's MANO parameters");
            let want: serde_json::Value = serde_json::from_str(
                &std::fs::read_to_string(here("pickles").join("expected_wilor.json")).unwrap(),
            )
            .unwrap();
            for (k, x) in p.global_orient.iter().enumerate() {
                let e = want["left"]["global_orient"][k].as_f64().unwrap();
                assert!(
                    (*x as f64 - e).abs() < 1e-5,
                    "global_orient[{k}] {x} vs {e}"
                );
            }
        }
        other => panic!("expected a mesh hand, got {other:?}"),
    }
    // Contacts in EC-fit's pairing: the palm region has no partner and is dropped.
    assert_eq!(s.contacts.len(), 3);
    assert_eq!(s.contacts[0].hand_vertex, 744);
    assert_eq!(s.contacts[2].face, 40);
    assert!(f.warnings.iter().any(|w| w.contains("humanShapePalm")));
    let _ = std::fs::remove_dir_all(dir.parent().unwrap());
}

#[test]
fn a_broken_ecfit_folder_is_an_error_naming_the_file() {
    let mut made = Vec::new();
    let dir = folder("broken");
    made.push(dir.clone());
    std::fs::remove_file(dir.join("object.obj")).unwrap();
    let e = ecfit::load(&dir, None).unwrap_err().to_string();
    assert!(e.contains("object.obj"), "{e}");

    let dir = folder("broken-ply");
    made.push(dir.clone());
    let v = vec![0.1f32; 777 * 3];
    write_ply(&dir.join("left_hand_posed_mesh.ply"), &v, &[[0, 1, 2]]);
    let e = ecfit::load(&dir, None).unwrap_err().to_string();
    assert!(
        e.contains("left_hand_posed_mesh.ply") && e.contains("777"),
        "{e}"
    );

    let dir = folder("broken-contacts");
    made.push(dir.clone());
    std::fs::write(
        dir.join("corresponding_contacts.json"),
        r#"{"data": [{"name": "humanShapeA", "contactPoints": ["v 1"]},
                     {"name": "objShapeA", "contactPoints": ["e 1 2 0.5"]}]}"#,
    )
    .unwrap();
    let e = ecfit::load(&dir, None).unwrap_err().to_string();
    assert!(e.contains("corresponding_contacts.json"), "{e}");

    // No category in the name: an error that says how to give one; --category works.
    let dir = folder("no-category");
    made.push(dir.clone());
    let renamed = dir.parent().unwrap().join("left_hand_only");
    std::fs::rename(&dir, &renamed).unwrap();
    let e = ecfit::load(&renamed, None).unwrap_err().to_string();
    assert!(e.contains("category"), "{e}");
    let s = ecfit::load(&renamed, Some(Category::Mug)).unwrap().sample;
    assert_eq!(s.side, Side::Left);
    for d in made {
        let _ = std::fs::remove_dir_all(d.parent().unwrap());
    }
}

/// EC-fit folders through the dataset runner and the GPU fit: every figure lands in the
/// summary, a broken folder fails alone, and a second run skips what is done.
#[test]
fn ecfit_folders_run_as_a_dataset_with_figures_resume_and_failure_isolation() {
    use hopgpu::fit::dataset::{self, Dataset, RunOptions, Status};
    use hopgpu::fit::{self, FitConfig};
    let a = folder("dataset-a");
    let root = a.parent().unwrap().to_path_buf();
    // A second folder beside it, without its object mesh.
    let b = root.join("P00_00_300_400_left_mug");
    std::fs::create_dir_all(&b).unwrap();
    for e in std::fs::read_dir(&a).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, b.join(p.file_name().unwrap())).unwrap();
    }
    std::fs::remove_file(b.join("object.obj")).unwrap();
    let out = root.join("out");
    let mut cfg = FitConfig {
        initialisations: 2,
        render_size: 24,
        ..FitConfig::hopgpu_tuned()
    };
    cfg.stage1.steps = 4;
    cfg.stage2.steps = 4;
    cfg.stage3.steps = 0;
    cfg.steps_per_submit = 4;
    let model = synthetic_hand(Side::Left);
    let data = Dataset::discover(&root).unwrap();
    assert_eq!(data.len(), 2);
    let mut fitted = 0;
    let run = |rerun: bool, fitted: &mut usize| {
        data.run(
            &out,
            &RunOptions { rerun },
            |entry, dir| {
                *fitted += 1;
                let f = ecfit::load(&entry.dir, None)?;
                let r = fit::fit(crate::common::gpu(), &f.sample, &model, &cfg, &mut |_| {})?;
                let faces = f.sample.hand_faces().unwrap().to_vec();
                let figs = fit::figures::compute(&f.sample, &r, &faces);
                fit::output::write(dir, &f.sample, &r, &faces, &figs)?;
                Ok(dataset::Figures::new()
                    .with("object_iou", figs.object_iou)
                    .with("hand_iou", figs.hand_iou))
            },
            &mut |_| {},
        )
        .unwrap()
    };
    let s = run(false, &mut fitted);
    assert_eq!(fitted, 2);
    assert_eq!((s.count(Status::Done), s.count(Status::Failed)), (1, 1));
    let failed = s
        .samples
        .iter()
        .find(|r| r.status == Status::Failed)
        .unwrap();
    assert!(failed.error.as_deref().unwrap_or("").contains("object.obj"));
    assert!(out.join(&failed.name).join("error.txt").is_file());
    let csv = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert!(csv.lines().next().unwrap().contains("object_iou"), "{csv}");
    let done = s.samples.iter().find(|r| r.status == Status::Done).unwrap();
    let iou = done.figures.as_ref().unwrap().get("object_iou").unwrap();
    assert!((0.0..=1.0).contains(&iou), "{iou}");
    for f in [
        "params.json",
        "comparison.png",
        "object_initial.obj",
        "done.json",
    ] {
        assert!(out.join(&done.name).join(f).is_file(), "{f} missing");
    }
    // Again: the done folder is skipped, the broken one tried (and failing) again.
    let s = run(false, &mut fitted);
    assert_eq!(fitted, 3);
    assert_eq!((s.count(Status::Skipped), s.count(Status::Failed)), (1, 1));
    let _ = std::fs::remove_dir_all(&root);
}
