//! EC-fit: the sample format's checks, the GPU loss and gradient against the f64 twin, the
//! twin against central differences, and a short end-to-end fit of a synthetic sample.

use std::sync::OnceLock;

use crate::common::*;
use hopgpu::fit::object_stage::{build_grid, ObjectStage, ObjectTerms, SLOTS};
use hopgpu::fit::synthetic::{self, SyntheticOptions, SyntheticSample};
use hopgpu::fit::twin::{object_loss, GridRef};
use hopgpu::fit::{self, FitConfig, Problem, Sample};
use hopgpu::hand::{synthetic_hand, ManoModel, Side};
use hopgpu::object::Category;

fn model() -> &'static ManoModel {
    static M: OnceLock<ManoModel> = OnceLock::new();
    M.get_or_init(|| synthetic_hand(Side::Right))
}

fn sample() -> &'static SyntheticSample {
    static S: OnceLock<SyntheticSample> = OnceLock::new();
    S.get_or_init(|| {
        let o = SyntheticOptions {
            category: Category::Can,
            seed: 7,
            hand_noise: false,
            contact_noise_m: 0.0,
        };
        synthetic::generate(gpu(), model(), &o).expect("synthetic sample")
    })
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hopgpu-fit-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn synthetic_sample_is_a_grasp_with_contacts_and_occlusion() {
    let s = &sample().sample;
    assert!(s.contacts.len() >= 10, "{} contacts", s.contacts.len());
    assert!(s.object_mask.area() > 200 && s.hand_mask.area() > 200);
    // The occluder hides part of the object: some occlusion pixels are neither hand nor object.
    let hidden = (0..s.occlusion_mask.data.len())
        .filter(|&i| s.occlusion_mask.data[i] > 0.5 && s.hand_mask.data[i] < 0.5)
        .count();
    assert!(hidden > 20, "occluder covers {hidden} pixels");
}

#[test]
fn sample_round_trips_and_bad_fields_are_named() {
    let dir = tmp("roundtrip");
    let s = &sample().sample;
    s.save(&dir).unwrap();
    let back = Sample::load(&dir).unwrap();
    assert_eq!(back.contacts, s.contacts);
    assert_eq!(back.hand_mask, s.hand_mask);
    assert_eq!(back.object.mesh.faces.len(), s.object.mesh.faces.len());
    let text = std::fs::read_to_string(dir.join("sample.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let check = |j: &serde_json::Value, want: &str| {
        std::fs::write(dir.join("sample.json"), j.to_string()).unwrap();
        let e = Sample::load(&dir).unwrap_err().to_string();
        assert!(e.contains(want), "error `{e}` should name `{want}`");
    };
    let mut j = json.clone();
    j["contacts"][2]["hand_vertex"] = 3106.into();
    check(&j, "contacts[2].hand_vertex");
    let mut j = json.clone();
    j["contacts"][0]["face"] = 1_000_000.into();
    check(&j, "contacts[0].face");
    let mut j = json.clone();
    j["contacts"][1]["bary"] = serde_json::json!([0.9, 0.9]);
    check(&j, "contacts[1].bary");
    let mut j = json.clone();
    j["contacts"] = serde_json::json!([]);
    check(&j, "contacts is empty");
    let mut j = json.clone();
    j["hand"]["mano"]["hand_pose"] = serde_json::json!([0.0, 1.0]);
    check(&j, "hand.mano.hand_pose");
    let mut j = json.clone();
    j["masks"]["object"] = "missing.png".into();
    check(&j, "missing.png");
    // A mask of another size.
    hopgpu::fit::sample::Mask::zeros(10, 10)
        .save(&dir.join("small.png"))
        .unwrap();
    let mut j = json.clone();
    j["masks"]["occlusion"] = "small.png".into();
    check(&j, "masks.occlusion is 10×10");
    // Finite but implausible numbers are refused by field (they became infinite crops and
    // scales, or a fit of nothing, before).
    let mut j = json.clone();
    j["camera"]["fx"] = 1e30.into();
    check(&j, "camera.fx");
    let mut j = json.clone();
    j["hand"]["mano"]["transl"] = serde_json::json!([0.0, 0.0, 1e30]);
    check(&j, "hand.mano.transl");
    let mut j = json.clone();
    j["pose_priors"] = serde_json::json!([[-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]]);
    check(&j, "pose_priors[0]: a reflection");
    let mut j = json.clone();
    j["masks"]["hand"] = "empty.png".into();
    let (w, h) = (s.hand_mask.width, s.hand_mask.height);
    hopgpu::fit::sample::Mask::zeros(w, h)
        .save(&dir.join("empty.png"))
        .unwrap();
    check(&j, "masks.hand is empty");
    image::RgbImage::new(10, 10)
        .save(dir.join("tiny.png"))
        .unwrap();
    let mut j = json.clone();
    j["image"] = "tiny.png".into();
    check(&j, "image tiny.png is 10×10");
    let bad = FitConfig {
        adam_betas: [1.0, 1.0],
        sigma: f32::NAN,
        ..FitConfig::hopgpu_tuned()
    };
    let e = bad.validate().unwrap_err().to_string();
    for f in ["adam_betas[0]", "adam_betas[1]", "sigma"] {
        assert!(e.contains(f), "`{e}` should name {f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A small problem: 4 hypotheses, a 20-pixel window.
fn small() -> (FitConfig, Problem) {
    let cfg = FitConfig {
        initialisations: 4,
        render_size: 20,
        sdf_pitch: 0.006,
        ..FitConfig::hopgpu_tuned()
    };
    let p = Problem::new(&sample().sample, model(), &cfg).unwrap();
    (cfg, p)
}

fn perturbed(p: &Problem, b: usize) -> [f64; 10] {
    let mut x: [f64; 10] = std::array::from_fn(|i| p.init_params[b * 10 + i] as f64);
    // Off the initialisation, with a non-zero scale so every term is active, and off the
    // axis-aligned initial rotations: faces seen exactly edge-on make the rasteriser's
    // perspective depth degenerate, where no derivative exists.
    x[1] += 0.11;
    x[2] -= 0.07;
    x[4] += 0.05;
    x[6] += 0.004 * b as f64;
    x[9] = 0.05;
    x
}

#[test]
fn gpu_object_loss_and_gradient_match_the_f64_twin() {
    let (cfg, p) = small();
    let stage = ObjectStage::new(gpu(), &p, &cfg).unwrap();
    let (spec, grid) = build_grid(
        gpu(),
        &p.hand_vertices,
        &p.hand_faces,
        cfg.sdf_pitch,
        "hand",
    )
    .unwrap();
    let grid_values = gpu().download(&grid).unwrap();
    let b = p.batch();
    let params: Vec<f32> = (0..b)
        .flat_map(|i| perturbed(&p, i).map(|x| x as f32))
        .collect();
    gpu().write(&stage.params, &params).unwrap();
    for terms in [ObjectTerms::Contact, ObjectTerms::Full] {
        let (plan, gv) = stage.gradient_plan(gpu(), &cfg, terms).unwrap();
        plan.run(gpu()).unwrap();
        let got = gpu().download(plan.output(gv).unwrap()).unwrap();
        let rows = stage.read_row(gpu()).unwrap();
        for i in 0..b {
            let x: [f64; 10] = std::array::from_fn(|k| params[i * 10 + k] as f64);
            let g = GridRef {
                spec: &spec,
                values: &grid_values,
            };
            let (row, _, grad) = object_loss(&p, &cfg, terms, &g, &x);
            let want: Vec<f32> = grad.iter().map(|&v| v as f32).collect();
            assert_close(
                &format!("{terms:?} gradient, hypothesis {i}"),
                &got[i * 10..i * 10 + 10],
                &want,
                2e-3,
            );
            let n = if terms == ObjectTerms::Contact { 1 } else { 5 };
            let want_row: Vec<f32> = row[..n].iter().map(|&v| v as f32).collect();
            assert_close(
                &format!("{terms:?} losses, hypothesis {i}"),
                &rows[i * SLOTS..i * SLOTS + n],
                &want_row,
                1e-3,
            );
        }
    }
}

#[test]
fn twin_gradient_matches_central_differences() {
    let (cfg, _) = small();
    // PyTorch3D's candidacy cut at the blur radius makes α jump by sigmoid(−blur/σ) (1e-4 at
    // EC-fit's setting) where a face enters a pixel's list; a 3× radius makes the jump ~1e-12,
    // so the differences see only the smooth part, which is what the gradient describes.
    // PyTorch3D's distance to a triangle's boundary has a kink on the triangle's medial axis,
    // which matters where triangles are small against σ; the box's large faces keep the
    // differences on the smooth part.
    let boxed = synthetic::generate(
        gpu(),
        model(),
        &SyntheticOptions {
            category: Category::Box,
            seed: 3,
            hand_noise: false,
            contact_noise_m: 0.0,
        },
    )
    .unwrap();
    let mut p = Problem::new(&boxed.sample, model(), &cfg).unwrap();
    p.soft.blur_radius_ndc *= 3.0;
    let (spec, grid) = build_grid(
        gpu(),
        &p.hand_vertices,
        &p.hand_faces,
        cfg.sdf_pitch,
        "hand",
    )
    .unwrap();
    let values = gpu().download(&grid).unwrap();
    let g = GridRef {
        spec: &spec,
        values: &values,
    };
    let x = perturbed(&p, 1);
    let (_, _, grad) = object_loss(&p, &cfg, ObjectTerms::Full, &g, &x);
    // The silhouette twin takes f32 vertices (≈ 6e-8 m resolution at 0.6 m): steps must be
    // well above that rounding.
    let eps = 3e-5;
    let num: Vec<f32> = (0..10)
        .map(|k| {
            let (mut a, mut b) = (x, x);
            a[k] += eps;
            b[k] -= eps;
            let fa = object_loss(&p, &cfg, ObjectTerms::Full, &g, &a).1;
            let fb = object_loss(&p, &cfg, ObjectTerms::Full, &g, &b).1;
            ((fa - fb) / (2.0 * eps)) as f32
        })
        .collect();
    let ana: Vec<f32> = grad.iter().map(|&v| v as f32).collect();
    assert_close(
        "full object loss: twin gradient vs central differences",
        &ana,
        &num,
        1e-3,
    );
}

#[test]
fn short_fit_aligns_the_object_and_writes_its_outputs() {
    let s = sample();
    let mut cfg = FitConfig {
        initialisations: 4,
        render_size: 48,
        steps_per_submit: 20,
        ..FitConfig::hopgpu_tuned()
    };
    cfg.stage1.steps = 120;
    cfg.stage2.steps = 20;
    cfg.stage3.steps = 10;
    // A device of its own: the submit counter is per device and other tests run meanwhile.
    let own = hopgpu::Gpu::new().unwrap();
    let before = own.submit_count();
    let r = fit::fit(&own, &s.sample, model(), &cfg, &mut |_| {}).unwrap();
    // 8 submits of steps, each with one loss readback, plus one-off uploads, grids and
    // parameter readbacks: far from a submit per step (150).
    let submits = own.submit_count() - before;
    assert!(submits <= 30, "{submits} submits for 150 steps");
    let e = synthetic::evaluate(gpu(), s, &r, model()).unwrap();
    let init_err = {
        let n = s.true_object.len() / 3;
        (0..n)
            .map(|i| {
                (0..3)
                    .map(|k| (r.object_initial[i * 3 + k] - s.true_object[i * 3 + k]).powi(2))
                    .sum::<f32>()
                    .sqrt()
            })
            .sum::<f32>() as f64
            / n as f64
            * 1e3
    };
    assert!(
        e.object_error_stage1_mm < 10.0 && e.object_error_stage1_mm < 0.5 * init_err,
        "object error {:.2} mm after stage 1 (initial {init_err:.2} mm)",
        e.object_error_stage1_mm
    );
    // Stage 1's best contact loss decreases.
    let c = &r.curves[0].total;
    let min = |t: &Vec<f64>| t.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(min(c.last().unwrap()) < 0.5 * min(&c[0]));
    let dir = tmp("outputs");
    let faces = model().closed_faces();
    let figures = fit::figures::compute(&s.sample, &r, &faces);
    fit::output::write(&dir, &s.sample, &r, &faces, &figures).unwrap();
    for f in [
        "params.json",
        "curves.json",
        "hand.obj",
        "object.obj",
        "object_initial.obj",
        "overlay_before.png",
        "overlay_after.png",
        "comparison.png",
        "transform_phase1.json",
        "transform_phase2.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    // EC-fit's transform takes the template to the written object.
    let t: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("transform_phase2.json")).unwrap())
            .unwrap();
    let m = |i: usize, k: usize| t["transform"][i][k].as_f64().unwrap();
    let v = s.sample.object.mesh.vertices[5];
    for i in 0..3 {
        let want = (0..3).map(|k| m(i, k) * v[k] as f64).sum::<f64>() + m(i, 3);
        let got = r.object_final[5 * 3 + i] as f64;
        assert!(
            (want - got).abs() < 1e-5,
            "transform row {i}: {want} vs {got}"
        );
    }
    let curves: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("curves.json")).unwrap()).unwrap();
    assert_eq!(curves["stage1"]["total"].as_array().unwrap().len(), 120);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Stage-3 fixtures: the problem, the true object as the fitted one, and a perturbed hand.
fn hand_fixture() -> (
    FitConfig,
    Problem,
    Vec<f32>,
    Vec<f32>,
    hopgpu::fit::ManoParams,
) {
    let (cfg, p) = small();
    let s = sample();
    let object: &[f32] = &s.true_object;
    // Contact points on the posed object: the template points moved like the vertices.
    let oc = {
        let c = &s.sample.contacts;
        let faces = &s.sample.object.mesh.faces;
        c.iter()
            .flat_map(|c| {
                let f = faces[c.face as usize];
                let w = [c.bary[0], c.bary[1], 1.0 - c.bary[0] - c.bary[1]];
                (0..3).map(move |k| {
                    (0..3)
                        .map(|i| w[i] * object[f[i] as usize * 3 + k])
                        .sum::<f32>()
                })
            })
            .collect::<Vec<f32>>()
    };
    let mut init = s.true_hand_params.clone();
    init.transl[0] += 0.006;
    init.global_orient[1] += 0.05;
    for (i, v) in init.hand_pose.iter_mut().enumerate() {
        *v += 0.02 * ((i % 5) as f32 - 2.0);
    }
    (cfg, p, s.true_object.clone(), oc, init)
}

#[test]
fn gpu_hand_loss_and_gradient_match_the_f64_twin_and_differences() {
    use hopgpu::fit::hand_stage::{HandStage, SLOTS as HAND_SLOTS};
    use hopgpu::fit::twin::{hand_loss, HandFixed};
    let (cfg, p, object, oc, init) = hand_fixture();
    let layer = hopgpu::hand::ManoLayer::new(gpu(), model()).unwrap();
    let hs = HandStage::new(gpu(), &p, &cfg, &init, &object, &oc, &Category::Mug).unwrap();
    let (plan, g) = hs.gradient_plan(gpu(), &layer, &cfg).unwrap();
    plan.run(gpu()).unwrap();
    let mut got = Vec::new();
    for v in g {
        got.extend(gpu().download(plan.output(v).unwrap()).unwrap());
    }
    let row = hs.read_row(gpu()).unwrap();
    let (spec, grid) =
        build_grid(gpu(), &object, &p.object_faces, cfg.sdf_pitch, "object").unwrap();
    let values = gpu().download(&grid).unwrap();
    // A Θ₀ away from the current pose so the regulariser is active.
    let mut pose0 = init.hand_pose.clone();
    pose0[4] += 0.1;
    let fixed = HandFixed {
        object_contacts: &oc,
        grid: GridRef {
            spec: &spec,
            values: &values,
        },
        pose_init: &init.hand_pose,
        betas: &init.betas,
        flat_hand_mean: init.flat_hand_mean,
        collision: None,
    };
    let x: [f64; 51] = std::array::from_fn(|i| match i {
        0..=2 => init.global_orient[i] as f64,
        3..=47 => init.hand_pose[i - 3] as f64,
        _ => init.transl[i - 48] as f64,
    });
    let (want_row, _, want) = hand_loss(&p, &cfg, model(), &fixed, &x).unwrap();
    let want32: Vec<f32> = want.iter().map(|&v| v as f32).collect();
    assert_close("stage-3 gradient, GPU vs twin", &got, &want32, 2e-3);
    let idx = [0usize, 1, 2, 3];
    let wr: Vec<f32> = idx.iter().map(|&i| want_row[i] as f32).collect();
    let gr: Vec<f32> = idx.iter().map(|&i| row[i]).collect();
    assert_close("stage-3 losses, GPU vs twin", &gr, &wr, 1e-3);
    assert_eq!(row.len(), HAND_SLOTS);
    // The twin against central differences, with the regulariser's reference moved, the
    // blur radius tripled (no jumps where faces enter a pixel's list, see the object test)
    // and steps well above the f32 rounding of the silhouette twin's vertices.
    let fixed = HandFixed {
        pose_init: &pose0,
        ..fixed
    };
    // A 40-pixel window and 128 faces per pixel keep the cut to the nearest k from binding.
    let cfg = FitConfig {
        render_size: 40,
        faces_per_pixel: 128,
        ..cfg
    };
    let mut p = Problem::new(&sample().sample, model(), &cfg).unwrap();
    p.soft.blur_radius_ndc *= 3.0;
    let (_, _, ana) = hand_loss(&p, &cfg, model(), &fixed, &x).unwrap();
    let eps = 3e-5;
    let coords = [0usize, 2, 5, 17, 30, 47, 48, 50];
    let num: Vec<f32> = coords
        .iter()
        .map(|&k| {
            let (mut a, mut b) = (x, x);
            a[k] += eps;
            b[k] -= eps;
            let fa = hand_loss(&p, &cfg, model(), &fixed, &a).unwrap().1;
            let fb = hand_loss(&p, &cfg, model(), &fixed, &b).unwrap().1;
            ((fa - fb) / (2.0 * eps)) as f32
        })
        .collect();
    let ana: Vec<f32> = coords.iter().map(|&k| ana[k] as f32).collect();
    assert_close("stage-3 twin vs central differences", &ana, &num, 1e-3);
}

#[test]
fn fit_is_bit_identical_run_to_run() {
    // The tile lists are filled with atomics, in an order the scheduler picks; soft_bin_sort
    // puts them in face order so the silhouette's products (and all that follows) are the same
    // every run. Three runs, one of them on a device of its own.
    let s = sample();
    let mut cfg = FitConfig {
        initialisations: 3,
        render_size: 40,
        steps_per_submit: 10,
        ..FitConfig::hopgpu_tuned()
    };
    cfg.stage1.steps = 20;
    cfg.stage2.steps = 20;
    cfg.stage3.steps = 10;
    let own = hopgpu::Gpu::new().unwrap();
    let runs: Vec<fit::FitResult> = [gpu(), gpu(), &own]
        .iter()
        .map(|g| fit::fit(g, &s.sample, model(), &cfg, &mut |_| {}).unwrap())
        .collect();
    let bits = |r: &fit::FitResult| -> Vec<u32> {
        let curves = r
            .curves
            .iter()
            .flat_map(|c| c.rows.iter().flatten().flatten());
        [
            &r.stage1_params,
            &r.stage2_params,
            &r.object_final,
            &r.hand_final,
        ]
        .into_iter()
        .flatten()
        .chain(curves)
        .map(|x| x.to_bits())
        .collect()
    };
    let first = bits(&runs[0]);
    assert!(first.len() > 3000, "{} values compared", first.len());
    for (i, r) in runs.iter().enumerate().skip(1) {
        let b = bits(r);
        let differ = first.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert!(
            b.len() == first.len() && differ == 0,
            "run {i}: {differ} values differ from run 0"
        );
        assert_eq!(r.best, runs[0].best);
    }
}

#[test]
fn a_hand_given_as_a_binary_ply_keeps_its_own_faces() {
    // WiLoR writes `{side}_hand_posed_mesh.ply` in trimesh's binary layout: float x y z, then
    // `list uchar int vertex_indices`.
    let s = sample();
    let dir = tmp("ply-hand");
    s.sample.save(&dir).unwrap();
    let faces: Vec<[u32; 3]> = model().faces.clone();
    let mut ply = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\n\
         property float y\nproperty float z\nelement face {}\n\
         property list uchar int vertex_indices\nend_header\n",
        s.true_hand.len() / 3,
        faces.len()
    )
    .into_bytes();
    for x in &s.true_hand {
        ply.extend(x.to_le_bytes());
    }
    for f in &faces {
        ply.push(3);
        for &i in f {
            ply.extend((i as i32).to_le_bytes());
        }
    }
    std::fs::write(dir.join("right_hand_posed_mesh.ply"), ply).unwrap();
    let text = std::fs::read_to_string(dir.join("sample.json")).unwrap();
    let mut j: serde_json::Value = serde_json::from_str(&text).unwrap();
    j["hand"] = serde_json::json!({"side": "right", "mesh": "right_hand_posed_mesh.ply"});
    std::fs::write(dir.join("sample.json"), j.to_string()).unwrap();
    let back = Sample::load(&dir).unwrap();
    match &back.hand {
        hopgpu::fit::HandInit::Mesh(m) => {
            assert_eq!(m.vertices, s.true_hand);
            assert_eq!(m.faces, faces);
        }
        other => panic!("not a mesh hand: {other:?}"),
    }
    assert_eq!(back.hand_faces(), Some(&faces[..]));
    let _ = std::fs::remove_dir_all(&dir);
}

/// EC-fit's preset on a small window (the twin renders on the CPU): 3 hypotheses.
fn small_ecfit() -> (FitConfig, Problem) {
    let cfg = FitConfig {
        initialisations: 3,
        full_resolution: false,
        render_size: 24,
        ..FitConfig::ecfit_epic()
    };
    let p = Problem::new(&sample().sample, model(), &cfg).unwrap();
    (cfg, p)
}

/// EC-fit's stage parameters off its start: rotated, moved and scaled, so every term acts.
fn ecfit_perturbed(p: &Problem, b: usize) -> [f64; 10] {
    let mut x = [0.0f64; 10];
    for (k, v) in hopgpu::fit::rebase::ECFIT_START_6D.iter().enumerate() {
        x[k] = *v as f64;
    }
    x[6..9].copy_from_slice(&p.hand_centroid);
    x[1] += 0.09;
    x[5] -= 0.06;
    x[6] += 0.003 * b as f64;
    x[8] -= 0.002;
    x[9] = 1.04;
    x
}

#[test]
fn gpu_ecfit_object_loss_and_gradient_match_the_f64_twin() {
    use hopgpu::fit::twin::{object_loss_ecfit, CollisionRef};
    use hopgpu::kernels::collision;
    let (cfg, p) = small_ecfit();
    let stage = ObjectStage::new(gpu(), &p, &cfg).unwrap();
    let spec = collision::CollisionGrid::new(&p.hand_vertices, 0.2).unwrap();
    let grid = collision::build(gpu(), &spec, &p.hand_vertices, &p.hand_faces, "hand").unwrap();
    let values = gpu().download(&grid).unwrap();
    let (templates, contacts) = stage.templates(&p.init_poses, p.hand_centroid);
    let (nv, nc) = (p.object_vertices.len() / 3, p.object_contacts.len() / 3);
    let b = p.batch();
    let params: Vec<f32> = (0..b)
        .flat_map(|i| ecfit_perturbed(&p, i).map(|x| x as f32))
        .collect();
    gpu().write(&stage.params, &params).unwrap();
    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    let mut active = [false; SLOTS];
    for terms in [ObjectTerms::Contact, ObjectTerms::Full] {
        let (plan, gv) = stage.gradient_plan(gpu(), &cfg, terms).unwrap();
        plan.run(gpu()).unwrap();
        let got = gpu().download(plan.output(gv).unwrap()).unwrap();
        let rows = stage.read_row(gpu()).unwrap();
        for i in 0..b {
            let x: [f64; 10] = std::array::from_fn(|k| params[i * 10 + k] as f64);
            let g = CollisionRef {
                spec: &spec,
                values: &values,
            };
            let (row, _, grad) = object_loss_ecfit(
                &p,
                &cfg,
                terms,
                &g,
                &f64s(&templates[i * nv * 3..(i + 1) * nv * 3]),
                &f64s(&contacts[i * nc * 3..(i + 1) * nc * 3]),
                &x,
            );
            let want: Vec<f32> = grad.iter().map(|&v| v as f32).collect();
            assert_close(
                &format!("EC-fit {terms:?} gradient, hypothesis {i}"),
                &got[i * 10..i * 10 + 10],
                &want,
                2e-3,
            );
            let n = if terms == ObjectTerms::Contact { 1 } else { 5 };
            for (k, r) in row[..n].iter().enumerate() {
                active[k] |= *r > 0.0;
                let gpu_v = rows[i * SLOTS + k] as f64;
                assert!(
                    (gpu_v - r).abs() <= 1e-3 * r.abs().max(1e-6),
                    "EC-fit {terms:?} loss slot {k}, hypothesis {i}: GPU {gpu_v} vs twin {r}"
                );
            }
        }
    }
    assert!(
        active[0] && active[1] && active[4],
        "contact, mask and scale terms must all be active: {active:?}"
    );
}

#[test]
fn ecfit_twin_gradient_matches_central_differences() {
    use hopgpu::fit::twin::{object_loss_ecfit, CollisionRef};
    use hopgpu::kernels::collision;
    let (cfg, p) = small_ecfit();
    let stage = ObjectStage::new(gpu(), &p, &cfg).unwrap();
    let spec = collision::CollisionGrid::new(&p.hand_vertices, 0.2).unwrap();
    let grid = collision::build(gpu(), &spec, &p.hand_vertices, &p.hand_faces, "hand").unwrap();
    let values = gpu().download(&grid).unwrap();
    let (templates, contacts) = stage.templates(&p.init_poses, p.hand_centroid);
    let (nv, nc) = (p.object_vertices.len() / 3, p.object_contacts.len() / 3);
    let f64s = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    let (t, c) = (
        f64s(&templates[nv * 3..2 * nv * 3]),
        f64s(&contacts[nc * 3..2 * nc * 3]),
    );
    let g = CollisionRef {
        spec: &spec,
        values: &values,
    };
    // Only the smooth terms: the silhouette's candidacy cut makes α jump where a face enters
    // a pixel's list (see `twin_gradient_matches_central_differences`), so the mask weights
    // are zero here; the mask form has its own difference test in `mask_loss`.
    let mut cfg = cfg;
    cfg.weights.object_mask = 0.0;
    cfg.weights.object_centroid = 0.0;
    cfg.weights.object_penetration = 50.0;
    let x = ecfit_perturbed(&p, 1);
    let (_, _, grad) = object_loss_ecfit(&p, &cfg, ObjectTerms::Full, &g, &t, &c, &x);
    let eps = 1e-5;
    let num: Vec<f32> = (0..10)
        .map(|k| {
            let (mut a, mut b) = (x, x);
            a[k] += eps;
            b[k] -= eps;
            let fa = object_loss_ecfit(&p, &cfg, ObjectTerms::Full, &g, &t, &c, &a).1;
            let fb = object_loss_ecfit(&p, &cfg, ObjectTerms::Full, &g, &t, &c, &b).1;
            ((fa - fb) / (2.0 * eps)) as f32
        })
        .collect();
    let ana: Vec<f32> = grad.iter().map(|&v| v as f32).collect();
    assert_close(
        "EC-fit object loss: twin vs central differences",
        &ana,
        &num,
        1e-3,
    );
}

#[test]
fn the_full_resolution_window_gives_the_whole_frames_loss_and_gradient() {
    let cfg = FitConfig {
        initialisations: 2,
        ..FitConfig::ecfit_epic()
    };
    let s = &sample().sample;
    let windowed = Problem::new(s, model(), &cfg).unwrap();
    let (w, h) = (s.camera.width, s.camera.height);
    assert!(
        windowed.window.width * windowed.window.height < w * h / 2,
        "the window ({}×{}) should be much smaller than the frame ({w}×{h})",
        windowed.window.width,
        windowed.window.height
    );
    let mut whole = windowed.clone();
    whole
        .set_window(s, &cfg, &[[0.0, 0.0, w as f32, h as f32]])
        .unwrap();
    assert_eq!((whole.window.width, whole.window.height), (w, h));
    let mut results = Vec::new();
    for p in [&windowed, &whole] {
        let stage = ObjectStage::new(gpu(), p, &cfg).unwrap();
        let params: Vec<f32> = (0..p.batch())
            .flat_map(|i| ecfit_perturbed(p, i).map(|x| x as f32))
            .collect();
        gpu().write(&stage.params, &params).unwrap();
        let (plan, gv) = stage.gradient_plan(gpu(), &cfg, ObjectTerms::Full).unwrap();
        plan.run(gpu()).unwrap();
        let grad = gpu().download(plan.output(gv).unwrap()).unwrap();
        results.push((stage.read_row(gpu()).unwrap(), grad));
    }
    let ((rw, gw), (rf, gf)) = (&results[0], &results[1]);
    assert!(
        rw[1] > 0.0 && rw[1] < 1.0,
        "the mask term must see the object: {rw:?}"
    );
    assert_close("rows: window vs whole frame", rw, rf, 1e-4);
    assert_close("gradient: window vs whole frame", gw, gf, 1e-4);
}

#[test]
fn gpu_ecfit_hand_loss_and_gradient_match_the_f64_twin() {
    use hopgpu::fit::hand_stage::HandStage;
    use hopgpu::fit::twin::{hand_loss, CollisionRef, HandFixed};
    use hopgpu::kernels::collision;
    let (_, _, object, oc, init) = hand_fixture();
    let (cfg, p) = small_ecfit();
    let layer = hopgpu::hand::ManoLayer::new(gpu(), model()).unwrap();
    // A bowl: EC-fit's stage-3 collision weight × 10.
    let hs = HandStage::new(gpu(), &p, &cfg, &init, &object, &oc, &Category::Bowl).unwrap();
    let (plan, g) = hs.gradient_plan(gpu(), &layer, &cfg).unwrap();
    plan.run(gpu()).unwrap();
    let mut got = Vec::new();
    for v in g {
        got.extend(gpu().download(plan.output(v).unwrap()).unwrap());
    }
    let row = hs.read_row(gpu()).unwrap();
    let spec = collision::CollisionGrid::new(&object, 0.01).unwrap();
    let grid = collision::build(gpu(), &spec, &object, &p.object_faces, "object").unwrap();
    let values = gpu().download(&grid).unwrap();
    let (gspec, ggrid) =
        build_grid(gpu(), &object, &p.object_faces, cfg.sdf_pitch, "object").unwrap();
    let gvalues = gpu().download(&ggrid).unwrap();
    let mut pose0 = init.hand_pose.clone();
    pose0[7] -= 0.08;
    let fixed = HandFixed {
        object_contacts: &oc,
        grid: GridRef {
            spec: &gspec,
            values: &gvalues,
        },
        pose_init: &init.hand_pose,
        betas: &init.betas,
        flat_hand_mean: init.flat_hand_mean,
        collision: Some((
            CollisionRef {
                spec: &spec,
                values: &values,
            },
            10.0 * cfg.weights.hand_penetration as f64,
        )),
    };
    let x: [f64; 51] = std::array::from_fn(|i| match i {
        0..=2 => init.global_orient[i] as f64,
        3..=47 => init.hand_pose[i - 3] as f64,
        _ => init.transl[i - 48] as f64,
    });
    let (want_row, _, want) = hand_loss(&p, &cfg, model(), &fixed, &x).unwrap();
    let want32: Vec<f32> = want.iter().map(|&v| v as f32).collect();
    assert_close("EC-fit stage-3 gradient, GPU vs twin", &got, &want32, 2e-3);
    for k in [0usize, 1, 3, 4, 5] {
        let (a, b) = (row[k] as f64, want_row[k]);
        assert!(
            (a - b).abs() <= 1e-3 * b.abs().max(1e-6),
            "EC-fit stage-3 loss slot {k}: GPU {a} vs twin {b}"
        );
    }
    assert!(
        row[0] > 0.0 && row[1] > 0.0,
        "contact and mask terms active: {row:?}"
    );
    assert_eq!(
        row[5], 0.0,
        "EC-fit's regulariser is the MSE (slot 4), not the norm"
    );
    // Θ₀ moved: the MSE regulariser's gradient is w·2(Θ − Θ₀)/45 on the moved angle.
    let fixed = HandFixed {
        pose_init: &pose0,
        ..fixed
    };
    let (r2, _, g2) = hand_loss(&p, &cfg, model(), &fixed, &x).unwrap();
    let w = cfg.weights.hand_regulariser as f64;
    assert!(
        (r2[4] - w * 0.08f64.powi(2) / 45.0).abs() < 1e-9,
        "{}",
        r2[4]
    );
    assert!((g2[3 + 7] - want[3 + 7] - w * 2.0 * 0.08 / 45.0).abs() < 1e-6);
}
