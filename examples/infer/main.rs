//! `infer`: an RGB image → both hands' MANO meshes and keypoints, the object's class, rotation,
//! translation and articulation, with HOPformer — one GPU submit per forward.
//!
//! Writes DIR/prediction.json (schema: examples/infer/OUTPUT.md), DIR/{right_hand,left_hand,
//! object}.obj and DIR/overlay.png. Progress and timings go to stderr.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::gpu::DType;
use hopgpu::hand::{model_or_synthetic, Side};
use hopgpu::hopformer::head::TOKEN_HEADS;
use hopgpu::hopformer::model::{Hopformer, HopformerConfig};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::io::image::{load_rgb, BBox};
use hopgpu::io::obj::write_obj;
use hopgpu::io::overlay::{draw_meshes, save_png, Intrinsics, MeshDraw};
use hopgpu::nn::WeightStore;
use hopgpu::object::TemplatePool;
use hopgpu::Gpu;

const USAGE: &str = "\
usage: infer [--image IMAGE] [--weights FILE.safetensors | --config tiny|full] [--bbox x0,y0,x1,y1]
             [--mano-right FILE] [--mano-left FILE] [--out DIR] [--help]

HOPformer inference on one image. With no arguments: the sample image shipped in
examples/infer/sample.png, the `tiny` config with RANDOM weights (a smoke test of the whole
pipeline, not a trained model), the synthetic stand-in hands, output in out/infer.

  --image      PNG or JPEG
  --weights    a HOPformer checkpoint (weights-format/SPEC.md); without it the weights are
               random, generated for --config (default tiny)
  --bbox       the hand-object box in pixels; the crop is the square of 1.2 × its longer side
               around its centre (default: the largest centred square of the image)
  --mano-right, --mano-left   MANO files (weights-format/MANO.md); default: synthetic hands
  --out        output directory (default out/infer)

environment: WGPU_BACKEND, HOPGPU_ADAPTER (choose the GPU), HOPGPU_PROFILE=1 (GPU time per kernel)";

struct Args {
    image: PathBuf,
    weights: Option<PathBuf>,
    config: String,
    bbox: Option<String>,
    mano: [Option<PathBuf>; 2],
    out: PathBuf,
}

fn parse() -> Result<Option<Args>, String> {
    let mut a = Args {
        image: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/infer/sample.png"),
        weights: None,
        config: "tiny".into(),
        bbox: None,
        mano: [None, None],
        out: PathBuf::from("out/infer"),
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |n: &str| it.next().ok_or_else(|| format!("{n} needs a value"));
        match arg.as_str() {
            "--help" | "-h" => return Ok(None),
            "--image" => a.image = PathBuf::from(value("--image")?),
            "--weights" => a.weights = Some(PathBuf::from(value("--weights")?)),
            "--config" => a.config = value("--config")?,
            "--bbox" => a.bbox = Some(value("--bbox")?),
            "--mano-right" => a.mano[0] = Some(PathBuf::from(value("--mano-right")?)),
            "--mano-left" => a.mano[1] = Some(PathBuf::from(value("--mano-left")?)),
            "--out" => a.out = PathBuf::from(value("--out")?),
            other => return Err(format!("unknown argument `{other}` (see --help)")),
        }
    }
    Ok(Some(a))
}

/// A mesh to draw in the overlay: camera-frame vertices, faces, colour.
type Drawn = (Vec<f32>, Vec<[u32; 3]>, [u8; 3]);

fn v3(v: &[f32], i: usize) -> [f32; 3] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

fn run(a: &Args) -> hopgpu::Result<()> {
    let t0 = Instant::now();
    // Everything a user can get wrong is checked before the GPU is touched.
    if a.out.exists() && !a.out.is_dir() {
        return Err(hopgpu::Error::Invalid(format!(
            "--out {} exists and is not a directory",
            a.out.display()
        )));
    }
    let image = load_rgb(&a.image)?;
    let (w, h) = image.dimensions();
    let crop = match &a.bbox {
        Some(text) => {
            let b = BBox::parse(text)?;
            b.validate(w, h)?;
            b.square_crop(1.2)
        }
        None => {
            let side = w.min(h) as f32;
            ((w as f32 - side) / 2.0, (h as f32 - side) / 2.0, side)
        }
    };
    eprintln!(
        "[infer] image {} ({w}×{h}), crop x0 {:.1} y0 {:.1} side {:.1}",
        a.image.display(),
        crop.0,
        crop.1,
        crop.2
    );
    let (store, random, config) = match &a.weights {
        Some(p) => {
            let s = WeightStore::open(p)?;
            HopformerConfig::from_store(&s)?;
            let random = matches!(s.metadata("random_init"), Some("true") | Some("partial"));
            if s.metadata("random_init") == Some("partial") {
                eprintln!(
                    "[infer] the checkpoint is PARTLY random (real: {}); outputs are meaningless",
                    s.metadata("weights_from").unwrap_or("?")
                );
            }
            (s, random, None)
        }
        None => {
            let c = HopformerConfig::named(&a.config)?;
            eprintln!("[infer] no --weights: generating RANDOM `{}` weights (outputs are meaningless; this checks the pipeline)", c.name);
            (
                WeightStore::from_bytes(
                    &format!("random {}", c.name),
                    &random_checkpoint(&c, DType::F16, 0)?,
                )?,
                true,
                Some(c),
            )
        }
    };
    let right = model_or_synthetic(a.mano[0].as_deref(), Side::Right)?;
    let left = model_or_synthetic(a.mano[1].as_deref(), Side::Left)?;
    eprintln!("[infer] hands: {} / {}", right.source, left.source);
    let pool = TemplatePool::procedural()?;
    let gpu = Gpu::new()?;
    eprintln!("[infer] adapter: {}", gpu.adapter_name());
    let t_load = Instant::now();
    let model = Hopformer::load(&gpu, &store, config.as_ref(), [&right, &left], &pool)?;
    let plan = model.plan(&gpu, w as usize, h as usize, crop)?;
    let load_ms = t_load.elapsed().as_secs_f64() * 1e3;
    eprintln!("[infer] model `{}` loaded and planned in {load_ms:.0} ms: {} dispatches, {:.1} MiB of plan memory", model.config.name, plan.plan.dispatch_count(), plan.plan.peak_bytes() as f64 / 1048576.0);
    plan.set_image(&gpu, &image)?;
    let t_run = Instant::now();
    plan.plan.run(&gpu)?;
    let forward_ms = t_run.elapsed().as_secs_f64() * 1e3;
    eprintln!("[infer] forward (one submit): {forward_ms:.1} ms");
    plan.check_finite(&gpu)?;
    if let Some(p) = plan.plan.last_profile() {
        eprintln!("{}", p.table());
    }
    let v = &plan.values;
    let read = |x| plan.read(&gpu, x);
    let probs = read(v.class_probs)?;
    let class = probs
        .iter()
        .enumerate()
        .max_by(|x, y| x.1.total_cmp(y.1))
        .map(|(i, _)| i)
        .unwrap_or(0);
    let cfg = &model.config;
    let head_of = |name: &str| {
        TOKEN_HEADS
            .iter()
            .position(|t| t.0 == name)
            .map(|i| v.head.tokens[i])
            .expect("head")
    };
    std::fs::create_dir_all(&a.out).map_err(|e| hopgpu::Error::io(&a.out, e))?;
    let mut hands = serde_json::Map::new();
    let mut draws: Vec<Drawn> = Vec::new();
    for (i, (name, model_hand)) in [("right", &right), ("left", &left)].iter().enumerate() {
        let verts = read(v.hand_vertices[i])?;
        let kp = read(v.hand_keypoints[i])?;
        let kp2 = read(v.hand_keypoints_2d[i])?;
        let file = format!("{name}_hand.obj");
        let faces = model_hand.closed_faces();
        write_obj(
            a.out.join(&file),
            &format!(
                "{name} hand, camera frame of the crop (metres); {}",
                model_hand.source
            ),
            &verts,
            &faces,
        )?;
        draws.push((
            verts,
            faces,
            if i == 0 {
                [230, 180, 150]
            } else {
                [150, 200, 230]
            },
        ));
        hands.insert(
            name.to_string(),
            serde_json::json!({
                "pose_6d": read(head_of(&format!("{name}_pose")))?.chunks(6).map(|c| c.to_vec()).collect::<Vec<_>>(),
                "betas": read(head_of(&format!("{name}_betas")))?,
                "weak_perspective_camera": read(head_of(&format!("{name}_cam")))?,
                "translation_m": read(v.hand_translation[i])?,
                "keypoints_3d_m": (0..21).map(|k| v3(&kp, k)).collect::<Vec<_>>(),
                "keypoints_2d_px": kp2.chunks(2).map(|c| c.to_vec()).collect::<Vec<_>>(),
                "mesh": file,
                "model": model_hand.source,
            }),
        );
    }
    let obj_verts = read(v.object_vertices[class])?;
    let template = pool
        .by_category(&hopgpu::object::Category::from_name(&cfg.classes[class]))
        .expect("class template");
    write_obj(
        a.out.join("object.obj"),
        &format!(
            "{} (predicted class), camera frame of the crop (metres)",
            cfg.classes[class]
        ),
        &obj_verts,
        &template.mesh.faces,
    )?;
    draws.push((obj_verts, template.mesh.faces.clone(), [170, 200, 170]));
    let side = crop.2;
    let s = side / cfg.object_input as f32;
    let k = Intrinsics {
        fx: cfg.focal_length * s,
        fy: cfg.focal_length * s,
        cx: crop.0 + side / 2.0,
        cy: crop.1 + side / 2.0,
    };
    let mut overlay = image.clone();
    let meshes: Vec<MeshDraw> = draws
        .iter()
        .map(|(vv, f, c)| MeshDraw {
            vertices: vv,
            faces: f,
            rgb: *c,
        })
        .collect();
    draw_meshes(&mut overlay, &k, &meshes, 0.8)?;
    save_png(&overlay, a.out.join("overlay.png"))?;
    let json = serde_json::json!({
        "schema": "hopgpu prediction v1 (examples/infer/OUTPUT.md)",
        "model": { "config": cfg.name, "weights": a.weights.as_ref().map_or("random (generated)".to_string(), |p| p.display().to_string()), "random_weights": random },
        "adapter": gpu.adapter_name(),
        "image": { "path": a.image.display().to_string(), "width": w, "height": h },
        "crop": { "x0": crop.0, "y0": crop.1, "side": crop.2, "input_px": cfg.object_input },
        "camera": { "focal_px_at_input": cfg.focal_length, "intrinsics_in_image_px": [k.fx, k.fy, k.cx, k.cy], "convention": "OpenCV: x right, y down, z forward; metres" },
        "timings_ms": { "load_and_plan": load_ms, "forward": forward_ms },
        "class": { "index": class, "name": cfg.classes[class], "probabilities": cfg.classes.iter().zip(&probs).map(|(n, p)| (n.clone(), serde_json::json!(p))).collect::<serde_json::Map<_, _>>() },
        "object": {
            "rotation_6d": read(head_of("object_rot"))?,
            "weak_perspective_camera": read(head_of("object_cam"))?,
            "translation_m": read(v.object_translation)?,
            "articulation_rad": read(head_of("object_articulation"))?[0],
            "mesh": "object.obj",
        },
        "hands": hands,
    });
    let path = a.out.join("prediction.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .map_err(|e| hopgpu::Error::io(&path, e))?;
    if random {
        eprintln!("[infer] NOTE: the weights are random, so the poses, classes and depths are meaningless");
    }
    eprintln!("[infer] wrote {}/prediction.json, right_hand.obj, left_hand.obj, object.obj, overlay.png ({:.1} s in all)", a.out.display(), t0.elapsed().as_secs_f64());
    Ok(())
}

fn main() -> ExitCode {
    match parse() {
        Ok(None) => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}\n\n{USAGE}");
            ExitCode::from(2)
        }
        Ok(Some(a)) => match run(&a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}
