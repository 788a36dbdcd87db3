//! The golden-case runner: every `*.safetensors` case in `kernels-tests/golden/` (or
//! `HOPGPU_GOLDEN_DIR`) of a supported kind must reproduce the reference framework within the
//! case's tolerance; unsupported kinds are listed as skipped. One line per case:
//! `file  kind  pass|skip|FAIL  errors…` (see them with `cargo test --release golden -- --nocapture`).

use std::path::PathBuf;

use crate::common::{golden_dir, gpu, rel_err};
use hopgpu::nn::{DecoderConfig, Loader, TransformerDecoder, WeightStore};
use hopgpu::PlanBuilder;

/// Measured errors of one case, `(what, relative error)`; `None` when the kind is unsupported.
type Outcome = Option<Result<Vec<(String, f64)>, String>>;

fn run_case(kind: &str, store: &WeightStore) -> Outcome {
    match kind {
        "torch_transformer_decoder" => Some(decoder_case(store).map_err(|e| e.to_string())),
        "mano" => Some(mano_case(store).map_err(|e| e.to_string())),
        "pytorch3d_rotations" => Some(rotations_case(store).map_err(|e| e.to_string())),
        "subdivide" => Some(subdivide_case(store).map_err(|e| e.to_string())),
        "dinov2" => Some(dinov2_case(store).map_err(|e| e.to_string())),
        "pytorch3d_soft_silhouette" => Some(soft_silhouette_case(store).map_err(|e| e.to_string())),
        "wilor" => Some(wilor_case(store).map_err(|e| e.to_string())),
        _ => None,
    }
}

fn input(store: &WeightStore, name: &str) -> hopgpu::Result<(Vec<f32>, Vec<usize>)> {
    let full = format!("input.{name}");
    let shape = store
        .get(&full)
        .map(|t| t.shape.clone())
        .unwrap_or_default();
    Ok((store.f32(&full, None)?, shape))
}

fn decoder_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    let config: DecoderConfig = serde_json::from_str(store.metadata("config").unwrap_or("{}"))
        .map_err(|e| hopgpu::Error::format(store.source(), format!("config: {e}")))?;
    let (tgt, ts) = input(store, "tgt")?;
    let (mem, ms) = input(store, "memory")?;
    let expected = store.f32("expected.output", None)?;
    let g = gpu();
    let mut loader = Loader::new(g, store, "weights.");
    let decoder = TransformerDecoder::load(&mut loader, "", &config)?;
    loader.finish("")?;
    let t_in = g.upload("tgt", &ts, &tgt)?;
    let m_in = g.upload("memory", &ms, &mem)?;
    let mut plan = PlanBuilder::new(g);
    let (tv, mv) = (plan.external(&t_in), plan.external(&m_in));
    let y = decoder.forward(&mut plan, tv, mv)?;
    plan.keep(y);
    let plan = plan.build()?;
    plan.run(g)?;
    let gpu_out = g.download(plan.output(y).expect("kept output"))?;
    let cpu_out = hopgpu::nn::decoder::cpu::forward(
        store, "weights.", &config, &tgt, &mem, ts[0], ts[1], ms[1],
    )?;
    Ok(vec![
        ("gpu".into(), rel_err(&gpu_out, &expected)),
        ("cpu".into(), rel_err(&cpu_out, &expected)),
    ])
}

#[derive(serde::Deserialize)]
struct ManoCaseConfig {
    flat_hand_mean: bool,
    use_pca: bool,
    num_pca_comps: usize,
    is_rhand: bool,
}

fn mano_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    use hopgpu::hand::{forward_cpu, HandPose, ManoInputs, ManoLayer, ManoModel, Side};
    let c: ManoCaseConfig = serde_json::from_str(store.metadata("config").unwrap_or("{}"))
        .map_err(|e| hopgpu::Error::format(store.source(), format!("config: {e}")))?;
    let side = if c.is_rhand { Side::Right } else { Side::Left };
    let model = ManoModel::from_store(store, "weights.", side)?;
    let pose = if c.use_pca {
        HandPose::Pca(c.num_pca_comps)
    } else {
        HandPose::AxisAngle
    };
    let (betas, bs) = input(store, "betas")?;
    let (go, gs) = input(store, "global_orient")?;
    let (hp, hs) = input(store, "hand_pose")?;
    let (tr, trs) = input(store, "transl")?;
    let batch = bs[0];
    let g = gpu();
    let layer = ManoLayer::new(g, &model)?;
    let tensors = [
        g.upload("betas", &bs, &betas)?,
        g.upload("global_orient", &gs, &go)?,
        g.upload("hand_pose", &hs, &hp)?,
        g.upload("transl", &trs, &tr)?,
    ];
    let mut plan = PlanBuilder::new(g);
    let v: Vec<_> = tensors.iter().map(|t| plan.external(t)).collect();
    let inputs = ManoInputs {
        betas: v[0],
        global_orient: v[1],
        hand_pose: v[2],
        transl: v[3],
    };
    let out = layer.forward(&mut plan, pose, c.flat_hand_mean, batch, &inputs)?;
    plan.keep(out.vertices);
    plan.keep(out.joints);
    let plan = plan.build()?;
    plan.run(g)?;
    let verts = g.download(plan.output(out.vertices).expect("kept"))?;
    let joints = g.download(plan.output(out.joints).expect("kept"))?;
    let (mut cv, mut cj) = (Vec::new(), Vec::new());
    let (ng, nh) = (gs[1], hs[1]);
    for b in 0..batch {
        let h = forward_cpu(
            &model,
            pose,
            c.flat_hand_mean,
            &betas[b * 10..b * 10 + 10],
            &go[b * ng..b * ng + ng],
            &hp[b * nh..b * nh + nh],
            [tr[b * 3], tr[b * 3 + 1], tr[b * 3 + 2]],
        );
        cv.extend(h.vertices.iter().map(|&x| x as f32));
        cj.extend(h.joints.iter().map(|&x| x as f32));
    }
    let ev = store.f32("expected.vertices", None)?;
    let ej = store.f32("expected.joints", None)?;
    Ok(vec![
        ("gpu vertices".into(), rel_err(&verts, &ev)),
        ("gpu joints".into(), rel_err(&joints, &ej)),
        ("cpu vertices".into(), rel_err(&cv, &ev)),
        ("cpu joints".into(), rel_err(&cj, &ej)),
    ])
}

fn rotations_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    use hopgpu::kernels::rotations::{self, cpu};
    let (d6, ds) = input(store, "d6")?;
    let (aa, as_) = input(store, "axis_angle")?;
    let n = ds[0];
    let g = gpu();
    let (t6, ta) = (
        g.upload("d6", &ds, &d6)?,
        g.upload("axis_angle", &as_, &aa)?,
    );
    let mut plan = PlanBuilder::new(g);
    let (v6, va) = (plan.external(&t6), plan.external(&ta));
    let (m6, ma, r6) = (
        plan.temp("rot6d_matrix", &[n, 3, 3])?,
        plan.temp("axis_angle_matrix", &[n, 3, 3])?,
        plan.temp("matrix_6d", &[n, 6])?,
    );
    rotations::rot6d_to_matrix(&mut plan, v6, m6)?;
    rotations::axis_angle_to_matrix(&mut plan, va, ma)?;
    rotations::matrix_to_rot6d(&mut plan, ma, r6)?;
    for v in [m6, ma, r6] {
        plan.keep(v);
    }
    let plan = plan.build()?;
    plan.run(g)?;
    let get = |v| g.download(plan.output(v).expect("kept"));
    let (gm6, gma, gr6) = (get(m6)?, get(ma)?, get(r6)?);
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let (d6f, aaf) = (f(&d6), f(&aa));
    let cm6: Vec<f32> = (0..n)
        .flat_map(|i| cpu::rot6d_to_matrix(d6f[i * 6..i * 6 + 6].try_into().unwrap()))
        .map(|x| x as f32)
        .collect();
    let cma: Vec<[f64; 9]> = (0..n)
        .map(|i| cpu::axis_angle_to_matrix(aaf[i * 3..i * 3 + 3].try_into().unwrap()))
        .collect();
    let cr6: Vec<f32> = cma
        .iter()
        .flat_map(|m| cpu::matrix_to_rot6d(*m))
        .map(|x| x as f32)
        .collect();
    let cma: Vec<f32> = cma.iter().flatten().map(|&x| x as f32).collect();
    let e = |k: &str| store.f32(&format!("expected.{k}"), None);
    let (em6, ema, er6) = (e("rot6d_matrix")?, e("axis_angle_matrix")?, e("matrix_6d")?);
    Ok(vec![
        ("gpu rot6d".into(), rel_err(&gm6, &em6)),
        ("gpu axis-angle".into(), rel_err(&gma, &ema)),
        ("gpu matrix→6d".into(), rel_err(&gr6, &er6)),
        ("cpu rot6d".into(), rel_err(&cm6, &em6)),
        ("cpu axis-angle".into(), rel_err(&cma, &ema)),
        ("cpu matrix→6d".into(), rel_err(&cr6, &er6)),
    ])
}

fn subdivide_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    use hopgpu::kernels::subdivide::{self, cpu};
    let (v, vs) = input(store, "vertices")?;
    let (f, _) = input(store, "faces")?;
    let faces: Vec<[u32; 3]> = f
        .chunks_exact(3)
        .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
        .collect();
    let (new_faces, edges) = cpu::subdivide(vs[0], &faces);
    let cpu_verts = cpu::midpoints(&v, &edges);
    let g = gpu();
    let (tb, te) = (
        g.upload("base", &vs, &v)?,
        g.upload("edges", &[edges.len(), 2], &subdivide::edge_words(&edges))?,
    );
    let mut plan = PlanBuilder::new(g);
    let (bv, ev) = (plan.external(&tb), plan.external(&te));
    let out = plan.temp("dense", &[vs[0] + edges.len(), 3])?;
    subdivide::midpoints(&mut plan, 1, vs[0], ev, bv, out)?;
    plan.keep(out);
    let plan = plan.build()?;
    plan.run(g)?;
    let gpu_verts = g.download(plan.output(out).expect("kept"))?;
    let ev = store.f32("expected.vertices", None)?;
    let ef = store.f32("expected.faces", None)?;
    let got_f: Vec<f32> = new_faces.iter().flatten().map(|&i| i as f32).collect();
    // Faces are integers: any difference is a failure, so report it as an infinite error.
    let face_err = if got_f == ef { 0.0 } else { f64::INFINITY };
    Ok(vec![
        ("gpu vertices".into(), rel_err(&gpu_verts, &ev)),
        ("cpu vertices".into(), rel_err(&cpu_verts, &ev)),
        ("faces (exact)".into(), face_err),
    ])
}

fn dinov2_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    use hopgpu::hopformer::dinov2::{Dinov2, Dinov2Config};
    let config: Dinov2Config = serde_json::from_str(store.metadata("config").unwrap_or("{}"))
        .map_err(|e| hopgpu::Error::format(store.source(), format!("config: {e}")))?;
    let (px, ps) = input(store, "pixel_values")?;
    let g = gpu();
    let mut loader = Loader::new(g, store, "weights.");
    let model = Dinov2::load(&mut loader, "", &config)?;
    loader.finish("")?;
    let t = g.upload("pixel_values", &ps, &px)?;
    let mut plan = PlanBuilder::new(g);
    let pv = plan.external(&t);
    let y = model.forward(&mut plan, pv)?;
    plan.keep(y);
    let plan = plan.build()?;
    plan.run(g)?;
    let got = g.download(plan.output(y).expect("kept"))?;
    let want = store.f32("expected.last_hidden_state", None)?;
    let mut errs = vec![("gpu".into(), rel_err(&got, &want))];
    // The CPU twin reads the model hub's names (the v5-named case is GPU-only).
    if store
        .get("weights.encoder.layer.0.attention.attention.query.weight")
        .is_some()
    {
        let cpu = hopgpu::hopformer::dinov2::cpu_forward(
            store, "weights.", &config, &px, ps[0], ps[2], ps[3],
        )?;
        errs.push(("cpu".into(), rel_err(&cpu, &want)));
    }
    Ok(errs)
}

#[derive(serde::Deserialize)]
struct SoftCaseConfig {
    image_width: usize,
    image_height: usize,
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    sigma_ndc2: f32,
    blur_radius_ndc: f32,
    faces_per_pixel: usize,
}

fn soft_silhouette_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    use hopgpu::render::soft::{cpu, SoftSettings};
    let c: SoftCaseConfig = serde_json::from_str(store.metadata("config").unwrap_or("{}"))
        .map_err(|e| hopgpu::Error::format(store.source(), format!("config: {e}")))?;
    let s = SoftSettings {
        width: c.image_width,
        height: c.image_height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        sigma_ndc2: c.sigma_ndc2,
        blur_radius_ndc: c.blur_radius_ndc,
        faces_per_pixel: c.faces_per_pixel,
        ndc_side: None,
    };
    s.validate()?;
    let (v, _) = input(store, "vertices")?;
    let (f, _) = input(store, "faces")?;
    let (w, _) = input(store, "weights")?;
    let faces: Vec<[u32; 3]> = f
        .chunks_exact(3)
        .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
        .collect();
    let (alpha, grad) = cpu::soft_silhouette(&s, &v, &faces, Some(&w));
    let alpha: Vec<f32> = alpha.iter().map(|&x| x as f32).collect();
    let grad: Vec<f32> = grad.iter().map(|&x| x as f32).collect();
    let ea = store.f32("expected.alpha", None)?;
    let eg = store.f32("expected.grad_vertices", None)?;
    let g = gpu();
    let (tv, tf) = (
        g.upload("vertices", &[v.len() / 3, 3], &v)?,
        g.upload(
            "faces",
            &[faces.len(), 3],
            &hopgpu::kernels::sdf::face_words(&faces, v.len() / 3)?,
        )?,
    );
    let mut plan = PlanBuilder::new(g);
    let (vv, fv) = (plan.external(&tv), plan.external(&tf));
    let a = plan.temp("alpha", &[s.height, s.width])?;
    hopgpu::kernels::soft::soft_silhouette(&mut plan, &s.kernel_params(), vv, fv, a)?;
    plan.keep(a);
    let plan = plan.build()?;
    plan.run(g)?;
    let gpu_alpha = g.download(plan.output(a).expect("kept"))?;
    let gpu_grad = crate::soft::gpu_backward(&s, &v, &faces, &w);
    Ok(vec![
        ("gpu alpha".into(), rel_err(&gpu_alpha, &ea)),
        ("gpu grad".into(), rel_err(&gpu_grad, &eg)),
        ("cpu alpha".into(), rel_err(&alpha, &ea)),
        ("cpu grad".into(), rel_err(&grad, &eg)),
    ])
}

/// WiLoR's crops of `image` [H, W, 3] (RGB values as float32) for `boxes` [B, 4] and `right`
/// [B], as the `wilor` example makes them: the demo's box → crop, one batched
/// `crop_boxes_antialias` (left hands mirrored by the kernel, large crops blurred first);
/// and the same by the kernel's CPU twin.
pub fn wilor_crops_gpu(
    image: &[f32],
    shape: &[usize],
    boxes: &[f32],
    right: &[f32],
    side: usize,
) -> hopgpu::Result<(Vec<f32>, Vec<f32>)> {
    use hopgpu::hopformer::wilor_model::{HandCrop, DEMO_RESCALE};
    use hopgpu::kernels::preprocess::{self, BoxCropDesc};
    let (h, w) = (shape[0], shape[1]);
    let rgb: Vec<u8> = image.iter().map(|&v| v as u8).collect();
    let items = boxes
        .chunks_exact(4)
        .zip(right)
        .map(|(b, r)| {
            let crop = HandCrop::from_box(
                [b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64],
                *r > 0.5,
                DEMO_RESCALE,
            )?;
            Ok(crop.box_crop(0, side))
        })
        .collect::<hopgpu::Result<Vec<_>>>()?;
    let d = BoxCropDesc::imagenet(w, h, 1, items.len(), side, side);
    let g = gpu();
    let t = g.upload("image", &[h, w], &preprocess::pack_rgb8(&rgb))?;
    let tb = g.upload(
        "boxes",
        &[items.len(), preprocess::BOX_WORDS],
        &preprocess::pack_boxes(&d, &items)?,
    )?;
    let o = g.zeros("crops", &[items.len(), 3, side, side])?;
    let mut plan = PlanBuilder::new(g);
    let (tv, bv, ov) = (plan.external(&t), plan.external(&tb), plan.external(&o));
    preprocess::crop_boxes_antialias(&mut plan, &d, tv, bv, ov)?;
    plan.build()?.run(g)?;
    let twin = preprocess::cpu::crop_boxes_antialias(&d, &rgb, &items);
    Ok((g.download(&o)?, twin))
}

fn wilor_case(store: &WeightStore) -> hopgpu::Result<Vec<(String, f64)>> {
    use hopgpu::hand::{ManoModel, Side};
    use hopgpu::hopformer::wilor_model::{
        cpu_forward, to_frame, HandCrop, WilorModel, WilorModelConfig, WilorOutputs, DEMO_RESCALE,
    };
    let config: WilorModelConfig =
        serde_json::from_str(store.metadata("config").unwrap_or("{}"))
            .map_err(|e| hopgpu::Error::format(store.source(), format!("config: {e}")))?;
    let mano = ManoModel::from_store(store, "mano.", Side::Right)?;
    let e = |k: &str| store.f32(&format!("expected.{k}"), None);
    let mut errs = Vec::new();
    let (crops, batch) = if store.get("input.crops").is_some() {
        let (c, s) = input(store, "crops")?;
        (c, s[0])
    } else {
        let want = e("crops")?;
        let (img, shape) = input(store, "image")?;
        let (boxes, _) = input(store, "boxes")?;
        let (right, _) = input(store, "right")?;
        let (got, twin) = wilor_crops_gpu(&img, &shape, &boxes, &right, config.image_size)?;
        errs.push(("gpu crops".into(), rel_err(&got, &want)));
        errs.push(("cpu crops".into(), rel_err(&twin, &want)));
        (want, right.len())
    };
    let g = gpu();
    let model = WilorModel::load(g, store, "weights.", &config, &mano)?;
    let plan = model.plan(g, batch)?;
    plan.set_input(g, &crops)?;
    plan.run(g)?;
    let gpu_out = plan.outputs(g)?;
    let cpu_out = cpu_forward(store, "weights.", &config, &mano, &crops, batch)?;
    let fields = |o: &WilorOutputs| -> Vec<(&'static str, Vec<f32>)> {
        vec![
            ("pred_cam", o.pred_cam.clone()),
            ("pred_cam_t", o.pred_cam_t.clone()),
            ("rotations", o.rotations.clone()),
            ("betas", o.betas.clone()),
            ("pred_vertices", o.vertices.clone()),
            ("pred_keypoints_3d", o.keypoints_3d.clone()),
            ("pred_keypoints_2d", o.keypoints_2d.clone()),
            ("first_hand_pose", o.first[0].clone()),
            ("first_betas", o.first[1].clone()),
            ("first_cam", o.first[2].clone()),
        ]
    };
    for (who, o) in [("gpu", &gpu_out), ("cpu", &cpu_out)] {
        for (k, v) in fields(o) {
            errs.push((format!("{who} {k}"), rel_err(&v, &e(k)?)));
        }
    }
    if store.get("expected.frame_cam_t").is_some() {
        let (img, shape) = input(store, "image")?;
        let (boxes, _) = input(store, "boxes")?;
        let (right, _) = input(store, "right")?;
        let _ = img;
        for (who, o) in [("gpu", &gpu_out), ("cpu", &cpu_out)] {
            let (mut t, mut v, mut k) = (Vec::new(), Vec::new(), Vec::new());
            for (i, (b, r)) in boxes.chunks_exact(4).zip(&right).enumerate() {
                let crop = HandCrop::from_box(
                    [b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64],
                    *r > 0.5,
                    DEMO_RESCALE,
                )?;
                let f = to_frame(o, i, &crop, shape[1], shape[0], &config)?;
                t.extend(f.cam_t_full);
                v.extend(f.vertices);
                k.extend(f.keypoints_3d);
            }
            errs.push((
                format!("{who} frame_cam_t"),
                rel_err(&t, &e("frame_cam_t")?),
            ));
            errs.push((
                format!("{who} frame_vertices"),
                rel_err(&v, &e("frame_vertices")?),
            ));
            errs.push((
                format!("{who} frame_keypoints_3d"),
                rel_err(&k, &e("frame_keypoints_3d")?),
            ));
        }
    }
    Ok(errs)
}

#[test]
fn golden_cases() {
    let dir = golden_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| {
            panic!(
                "golden directory {} (set HOPGPU_GOLDEN_DIR): {e}",
                dir.display()
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no golden cases in {}", dir.display());
    let mut failures = Vec::new();
    let mut passed = 0;
    for path in &files {
        let file = path.file_name().unwrap().to_string_lossy().to_string();
        let store = match WeightStore::open(path) {
            Ok(s) => s,
            Err(e) => {
                println!("{file:<48} {:<28} FAIL  {e}", "?");
                failures.push(file);
                continue;
            }
        };
        let kind = store.metadata("kind").unwrap_or("?").to_string();
        let tol: f64 = store
            .metadata("tolerance")
            .and_then(|t| t.parse().ok())
            .unwrap_or(1e-4);
        match run_case(&kind, &store) {
            None => println!("{file:<48} {kind:<28} skip  (kind not supported yet)"),
            Some(Err(e)) => {
                println!("{file:<48} {kind:<28} FAIL  {e}");
                failures.push(file);
            }
            Some(Ok(errs)) => {
                let ok = errs.iter().all(|(_, e)| *e <= tol);
                let detail: Vec<String> =
                    errs.iter().map(|(w, e)| format!("{w} {e:.2e}")).collect();
                println!(
                    "{file:<48} {kind:<28} {}  {} (tolerance {tol:.0e})",
                    if ok { "pass" } else { "FAIL" },
                    detail.join(", ")
                );
                if ok {
                    passed += 1;
                } else {
                    failures.push(file);
                }
            }
        }
    }
    println!(
        "golden: {passed} passed, {} failed, {} skipped",
        failures.len(),
        files.len() - passed - failures.len()
    );
    assert!(failures.is_empty(), "golden cases failed: {failures:?}");
    assert!(
        passed > 0,
        "no golden case of a supported kind ran in {}",
        dir.display()
    );
}
