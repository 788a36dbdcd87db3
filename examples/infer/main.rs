//! `infer`: an RGB image → both hands' MANO meshes and keypoints, the object's class, rotation,
//! translation and articulation, with HOPformer — one GPU submit per forward.
//!
//! One image: DIR/prediction.json (schema: examples/infer/OUTPUT.md), DIR/{right_hand,
//! left_hand,object}.obj and DIR/overlay.png. A folder of frames (`--frames`):
//! DIR/predictions.safetensors (the sequence as `examples/eval` reads it), DIR/frames.jsonl and
//! DIR/sequence.json. Progress and timings go to stderr.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use hopgpu::gpu::DType;
use hopgpu::hand::{model_or_synthetic, ManoModel, Side};
use hopgpu::hopformer::model::{Hopformer, HopformerConfig, InferencePlan};
use hopgpu::hopformer::output::hopformer_terms;
use hopgpu::hopformer::protocol::{centre_square, Frame, HandBox, Intrinsics, PlanSpec, Protocol};
use hopgpu::hopformer::video::{
    list_frames, majority_class, parse_hand_boxes, parse_inline_boxes, parse_intrinsics,
    protocol_for, to_prediction, SequenceRunner,
};
use hopgpu::hopformer::weights::random_checkpoint;
use hopgpu::hopformer::weights::tensor_specs;
use hopgpu::io::image::{load_rgb, BBox};
use hopgpu::io::obj::write_obj;
use hopgpu::io::overlay::{draw_meshes, save_png, Intrinsics as DrawIntrinsics, MeshDraw};
use hopgpu::io::read_text;
use hopgpu::io::torch::open_weights;
use hopgpu::metrics::format::write_prediction;
use hopgpu::nn::{NameMap, WeightStore};
use hopgpu::object::TemplatePool;
use hopgpu::Gpu;

const USAGE: &str = "\
usage: infer [--image IMAGE | --frames DIR] [--weights FILE [--map MAP]] [--config tiny|full]
             [--bbox x0,y0,x1,y1] [--hand-boxes FILE.json|right:x0,y0,x1,y1;left:x0,y0,x1,y1]
             [--intrinsics fx,fy,cx,cy|FILE.json] [--hand-box-scale S] [--batch N]
             [--object-class NAME] [--mano-right FILE] [--mano-left FILE] [--out DIR] [--help]

HOPformer inference on one image or a sequence of frames. With no arguments: the sample image
shipped in examples/infer/sample.png (a held-out synthetic render) with its hand boxes
(examples/infer/sample.hand_boxes.json, HOPformer's protocol), the embedded default model
(examples/infer/default.safetensors: the `tiny-synthetic` config TRAINED BY THIS PROJECT on
synthetic renders with examples/train under HOPformer's protocol, so give it --hand-boxes — not
the paper's checkpoint, and not meant for real photos), the synthetic stand-in hands, output in
out/infer.

  --image      PNG or JPEG
  --frames     a folder of frames (.png/.jpg, sorted by name, all one size; e.g. a video's
               frames from `ffmpeg -i clip.mp4 DIR/%06d.png`) → DIR/predictions.safetensors, the
               sequence as examples/eval reads it (MDev, ACC), and frames.jsonl
  --weights    a HOPformer checkpoint: safetensors (weights-format/SPEC.md) or a PyTorch
               .ckpt/.pth (read in Rust; Lightning's state_dict is found); without it the
               embedded default, or with --config random weights generated for that config.
               A file without a `config` entry (any torch file) runs with --config
  --map        a name map (a built-in name or a JSON file, weights-format/NAMEMAP.md) from
               the file's upstream tensor names to hopgpu's; every unmapped or missing
               tensor is reported at once
  --bbox       hopgpu's shared-crop protocol: the hand-object box in pixels; both views are
               the square of 1.2 × its longer side around its centre (default: the largest
               centred square of the image)
  --hand-boxes HOPformer's protocol: one crop per hand from its own box (the left mirrored, a
               missing hand an all-zero crop), the object view the frame's centre square.
               Inline, or a JSON file: {\"right\": [x0,y0,x1,y1] | null, \"left\": …} (every
               frame), a list of those (one per frame), or {\"frames\": {\"<file>\": {…}}}
  --intrinsics the frame's camera (fx,fy,cx,cy, or JSON {fx,fy,cx,cy} / a 3×3 K / {\"K\": …}):
               translations then come from K rescaled to the object view (HOPformer's
               protocol); without it the config's focal length at the object view
  --hand-box-scale  hand crop side / the box's longer side (default 1: the box letterboxed)
  --batch      frames per forward with --frames (default: the largest of 8, 4, 2, 1 whose
               tensors fit the adapter's limits; the last batch is padded)
  --object-class  the template the sequence's object is posed with (default: the class most
               frames predict)
  --mano-right, --mano-left   MANO files (weights-format/MANO.md); default: synthetic hands
  --out        output directory (default out/infer)

environment: WGPU_BACKEND, HOPGPU_ADAPTER (choose the GPU), HOPGPU_PROFILE=1 (GPU time per kernel)";

struct Args {
    image: PathBuf,
    frames: Option<PathBuf>,
    weights: Option<PathBuf>,
    map: Option<String>,
    config: String,
    /// Whether `--config` was given (without `--weights`: random weights for it).
    config_given: bool,
    bbox: Option<String>,
    hand_boxes: Option<String>,
    intrinsics: Option<String>,
    hand_box_scale: f32,
    batch: Option<usize>,
    object_class: Option<String>,
    mano: [Option<PathBuf>; 2],
    out: PathBuf,
}

fn parse() -> Result<Option<Args>, String> {
    let mut a = Args {
        image: PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("examples/infer/sample.png"),
        frames: None,
        weights: None,
        map: None,
        config: "tiny".into(),
        config_given: false,
        bbox: None,
        hand_boxes: None,
        intrinsics: None,
        hand_box_scale: 1.0,
        batch: None,
        object_class: None,
        mano: [None, None],
        out: PathBuf::from("out/infer"),
    };
    let mut image_given = false;
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |n: &str| it.next().ok_or_else(|| format!("{n} needs a value"));
        match arg.as_str() {
            "--help" | "-h" => return Ok(None),
            "--image" => {
                a.image = PathBuf::from(value("--image")?);
                image_given = true;
            }
            "--frames" => a.frames = Some(PathBuf::from(value("--frames")?)),
            "--weights" => a.weights = Some(PathBuf::from(value("--weights")?)),
            "--config" => {
                a.config = value("--config")?;
                a.config_given = true;
            }
            "--map" => a.map = Some(value("--map")?),
            "--bbox" => a.bbox = Some(value("--bbox")?),
            "--hand-boxes" => a.hand_boxes = Some(value("--hand-boxes")?),
            "--intrinsics" => a.intrinsics = Some(value("--intrinsics")?),
            "--hand-box-scale" => {
                let v = value("--hand-box-scale")?;
                a.hand_box_scale = v
                    .parse()
                    .ok()
                    .filter(|x: &f32| x.is_finite() && *x > 0.0)
                    .ok_or(format!("--hand-box-scale: `{v}` is not a positive number"))?;
            }
            "--batch" => {
                let v = value("--batch")?;
                a.batch = Some(
                    v.parse()
                        .ok()
                        .filter(|&n: &usize| (1..=256).contains(&n))
                        .ok_or(format!("--batch: `{v}` is not a count in 1..=256"))?,
                );
            }
            "--object-class" => a.object_class = Some(value("--object-class")?),
            "--mano-right" => a.mano[0] = Some(PathBuf::from(value("--mano-right")?)),
            "--mano-left" => a.mano[1] = Some(PathBuf::from(value("--mano-left")?)),
            "--out" => a.out = PathBuf::from(value("--out")?),
            other => return Err(format!("unknown argument `{other}` (see --help)")),
        }
    }
    if a.bbox.is_some() && a.hand_boxes.is_some() {
        return Err(
            "--bbox (shared crop) and --hand-boxes (HOPformer's protocol) exclude each other"
                .into(),
        );
    }
    if !image_given && a.frames.is_none() && a.bbox.is_none() && a.hand_boxes.is_none() {
        // The sample's hand boxes (its labels'), under which the default model was trained.
        let boxes =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/infer/sample.hand_boxes.json");
        a.hand_boxes = Some(boxes.display().to_string());
    }
    Ok(Some(a))
}

/// A mesh to draw in the overlay: camera-frame vertices, faces, colour.
type Drawn = (Vec<f32>, Vec<[u32; 3]>, [u8; 3]);

fn v3(v: &[f32], i: usize) -> [f32; 3] {
    [v[3 * i], v[3 * i + 1], v[3 * i + 2]]
}

/// `--hand-boxes` for `frames`: a JSON file, or the inline form.
fn hand_boxes(a: &Args, frames: &[PathBuf]) -> hopgpu::Result<Option<Vec<[Option<HandBox>; 2]>>> {
    let Some(text) = &a.hand_boxes else {
        return Ok(None);
    };
    let path = Path::new(text);
    if path.is_file() {
        let json = read_text(path, 64 << 20)?;
        return parse_hand_boxes(&json, &path.display().to_string(), frames).map(Some);
    }
    let pair = parse_inline_boxes(text)?;
    Ok(Some(vec![pair; frames.len()]))
}

fn intrinsics(a: &Args) -> hopgpu::Result<Option<Intrinsics>> {
    let Some(text) = &a.intrinsics else {
        return Ok(None);
    };
    let path = Path::new(text);
    if path.is_file() {
        let json = read_text(path, 1 << 20)?;
        return parse_intrinsics(&json, &path.display().to_string()).map(Some);
    }
    parse_intrinsics(text, "--intrinsics").map(Some)
}

/// The shared crop: `--bbox`'s square, or the largest centred square.
fn shared_crop(a: &Args, w: u32, h: u32) -> hopgpu::Result<(f32, f32, f32)> {
    Ok(match &a.bbox {
        Some(text) => {
            let b = BBox::parse(text)?;
            b.validate(w, h)?;
            b.square_crop(1.2)
        }
        None => centre_square(w as usize, h as usize),
    })
}

struct Loaded {
    gpu: Gpu,
    model: Hopformer,
    hands: [ManoModel; 2],
    pool: TemplatePool,
    random: bool,
    /// What the weights are, for the outputs.
    weights: String,
    load_ms: f64,
}

/// The embedded default: `tiny-synthetic` trained by `examples/train` (see the README).
const DEFAULT_WEIGHTS: &[u8] = include_bytes!("default.safetensors");

fn load(a: &Args) -> hopgpu::Result<Loaded> {
    let (store, random, config) = match &a.weights {
        Some(p) => {
            // safetensors or a PyTorch .ckpt/.pth (read in Rust, no code run), through a
            // name map when the file holds upstream names.
            let s = match &a.map {
                Some(m) => {
                    let map = NameMap::resolve(m)?;
                    let c = HopformerConfig::named(&a.config)?;
                    let mut mapping = map.map_file(p)?;
                    mapping.expect(&tensor_specs(&c));
                    mapping.into_store()?
                }
                None => open_weights(p)?,
            };
            let config = match s.metadata("config") {
                Some(_) if a.map.is_none() => {
                    HopformerConfig::from_store(&s)?;
                    None
                }
                _ => {
                    eprintln!(
                        "[infer] {}: no config in the file; using --config {}",
                        p.display(),
                        a.config
                    );
                    Some(HopformerConfig::named(&a.config)?)
                }
            };
            let random = matches!(s.metadata("random_init"), Some("true") | Some("partial"));
            if s.metadata("random_init") == Some("partial") {
                eprintln!(
                    "[infer] the checkpoint is PARTLY random (real: {}); outputs are meaningless",
                    s.metadata("weights_from").unwrap_or("?")
                );
            }
            (s, random, config)
        }
        None if !a.config_given => {
            let s = WeightStore::from_bytes(
                "embedded default (examples/infer/default.safetensors)",
                DEFAULT_WEIGHTS,
            )?;
            HopformerConfig::from_store(&s)?;
            eprintln!(
                "[infer] no --weights: the embedded default — {}",
                s.metadata("trained")
                    .unwrap_or("a trained tiny-synthetic model")
            );
            (s, false, None)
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
    let weights = match (&a.weights, store.metadata("trained")) {
        (Some(p), _) => p.display().to_string(),
        (None, Some(t)) => format!("embedded default (examples/infer/default.safetensors): {t}"),
        (None, None) => format!("random (generated for --config {})", a.config),
    };
    let right = model_or_synthetic(a.mano[0].as_deref(), Side::Right)?;
    let left = model_or_synthetic(a.mano[1].as_deref(), Side::Left)?;
    eprintln!("[infer] hands: {} / {}", right.source, left.source);
    let pool = TemplatePool::procedural()?;
    let gpu = Gpu::new()?;
    eprintln!("[infer] adapter: {}", gpu.adapter_name());
    let t_load = Instant::now();
    let model = Hopformer::load(&gpu, &store, config.as_ref(), [&right, &left], &pool)?;
    Ok(Loaded {
        gpu,
        model,
        hands: [right, left],
        pool,
        random,
        weights,
        load_ms: t_load.elapsed().as_secs_f64() * 1e3,
    })
}

fn protocol_json(plan: &InferencePlan) -> serde_json::Value {
    let (x0, y0, side) = plan.crop;
    let name = match plan.spec.protocol {
        Protocol::SharedCrop { .. } => "shared-crop",
        Protocol::Hopformer { .. } => "hopformer",
    };
    serde_json::json!({
        "name": name,
        "object_square": { "x0": x0, "y0": y0, "side": side },
        "frame_intrinsics": plan.frame_intrinsics.matrix(),
        "object_view_intrinsics": plan.view_intrinsics.matrix(),
    })
}

fn run(a: &Args) -> hopgpu::Result<()> {
    // Everything a user can get wrong is checked before the GPU is touched.
    if a.out.exists() && !a.out.is_dir() {
        return Err(hopgpu::Error::Invalid(format!(
            "--out {} exists and is not a directory",
            a.out.display()
        )));
    }
    if a.frames.is_some() {
        return run_frames(a);
    }
    let t0 = Instant::now();
    let image = load_rgb(&a.image)?;
    let (w, h) = image.dimensions();
    let boxes = hand_boxes(a, std::slice::from_ref(&a.image))?;
    let k = intrinsics(a)?;
    let protocol = protocol_for(boxes.is_some(), k, a.hand_box_scale, shared_crop(a, w, h)?);
    let hands_in = boxes.map_or([None, None], |b| b[0]);
    let spec = PlanSpec {
        width: w as usize,
        height: h as usize,
        batch: 1,
        protocol,
    };
    spec.check()?;
    let crop = spec.object_square();
    eprintln!(
        "[infer] image {} ({w}×{h}), object square x0 {:.1} y0 {:.1} side {:.1}",
        a.image.display(),
        crop.0,
        crop.1,
        crop.2
    );
    let l = load(a)?;
    let (gpu, cfg) = (&l.gpu, &l.model.config);
    let t_plan = Instant::now();
    let plan = l.model.plan_with(gpu, &spec)?;
    let load_ms = l.load_ms + t_plan.elapsed().as_secs_f64() * 1e3;
    eprintln!("[infer] model `{}` loaded and planned in {load_ms:.0} ms: {} dispatches, {:.1} MiB of plan memory", cfg.name, plan.plan.dispatch_count(), plan.plan.peak_bytes() as f64 / 1048576.0);
    plan.set_frames(
        gpu,
        &[Frame {
            image: &image,
            hands: hands_in,
        }],
    )?;
    let t_run = Instant::now();
    plan.plan.run(gpu)?;
    let forward_ms = t_run.elapsed().as_secs_f64() * 1e3;
    eprintln!("[infer] forward (one submit): {forward_ms:.1} ms");
    plan.check_finite(gpu)?;
    if let Some(p) = plan.plan.last_profile() {
        eprintln!("{}", p.table());
    }
    let f = plan.read_frames(gpu, 1)?.remove(0);
    let class = f.class();
    std::fs::create_dir_all(&a.out).map_err(|e| hopgpu::Error::io(&a.out, e))?;
    let mut hands = serde_json::Map::new();
    let mut draws: Vec<Drawn> = Vec::new();
    for (i, name) in ["right", "left"].iter().enumerate() {
        let (hp, model_hand) = (&f.hands[i], &l.hands[i]);
        let file = format!("{name}_hand.obj");
        let faces = model_hand.closed_faces();
        write_obj(
            a.out.join(&file),
            &format!("{name} hand, camera frame (metres); {}", model_hand.source),
            &hp.vertices,
            &faces,
        )?;
        let colour = if i == 0 {
            [230, 180, 150]
        } else {
            [150, 200, 230]
        };
        draws.push((hp.vertices.clone(), faces, colour));
        hands.insert(
            name.to_string(),
            serde_json::json!({
                "box": hands_in[i],
                "pose_6d": hp.pose_6d.chunks(6).map(|c| c.to_vec()).collect::<Vec<_>>(),
                "betas": hp.betas,
                "weak_perspective_camera": hp.weak_camera,
                "translation_m": hp.translation,
                "keypoints_3d_m": (0..21).map(|k| v3(&hp.keypoints, k)).collect::<Vec<_>>(),
                "keypoints_2d_px": hp.keypoints_2d.chunks(2).map(|c| c.to_vec()).collect::<Vec<_>>(),
                "mesh": file,
                "model": model_hand.source,
            }),
        );
    }
    let template = l
        .pool
        .by_category(&hopgpu::object::Category::from_name(&cfg.classes[class]))
        .ok_or_else(|| {
            hopgpu::Error::Invalid(format!("class `{}` has no template", cfg.classes[class]))
        })?;
    let obj_verts = &f.object_vertices[class];
    write_obj(
        a.out.join("object.obj"),
        &format!(
            "{} (predicted class), camera frame (metres)",
            cfg.classes[class]
        ),
        obj_verts,
        &template.mesh.faces,
    )?;
    draws.push((
        obj_verts.clone(),
        template.mesh.faces.clone(),
        [170, 200, 170],
    ));
    let fk = plan.frame_intrinsics;
    let k = DrawIntrinsics {
        fx: fk.fx,
        fy: fk.fy,
        cx: fk.cx,
        cy: fk.cy,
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
        "schema": "hopgpu prediction v2 (examples/infer/OUTPUT.md)",
        "model": { "config": cfg.name, "weights": l.weights, "random_weights": l.random },
        "adapter": gpu.adapter_name(),
        "image": { "path": a.image.display().to_string(), "width": w, "height": h },
        "protocol": protocol_json(&plan),
        "crop": { "x0": crop.0, "y0": crop.1, "side": crop.2, "input_px": cfg.object_input },
        "camera": { "focal_px_at_input": (plan.view_intrinsics.fx + plan.view_intrinsics.fy) / 2.0, "intrinsics_in_image_px": fk.array(), "convention": "OpenCV: x right, y down, z forward; metres" },
        "timings_ms": { "load_and_plan": load_ms, "forward": forward_ms },
        "class": { "index": class, "name": cfg.classes[class], "probabilities": cfg.classes.iter().zip(&f.class_probs).map(|(n, p)| (n.clone(), serde_json::json!(p))).collect::<serde_json::Map<_, _>>() },
        "object": {
            "rotation_6d": f.object_rotation_6d,
            "weak_perspective_camera": f.object_weak_camera,
            "translation_m": f.object_translation,
            "articulation_rad": f.articulation,
            "mesh": "object.obj",
        },
        "hands": hands,
        "hopformer": hopformer_terms(&f),
    });
    let path = a.out.join("prediction.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&json).unwrap_or_default(),
    )
    .map_err(|e| hopgpu::Error::io(&path, e))?;
    if l.random {
        eprintln!("[infer] NOTE: the weights are random, so the poses, classes and depths are meaningless");
    }
    eprintln!("[infer] wrote {}/prediction.json, right_hand.obj, left_hand.obj, object.obj, overlay.png ({:.1} s in all)", a.out.display(), t0.elapsed().as_secs_f64());
    Ok(())
}

/// `--frames DIR`: every frame through one plan, in batches → predictions.safetensors
/// (examples/eval's sequence format) and frames.jsonl (each frame in both terms).
fn run_frames(a: &Args) -> hopgpu::Result<()> {
    let t0 = Instant::now();
    let dir = a.frames.as_deref().unwrap_or(Path::new("."));
    let files = list_frames(dir)?;
    let first = load_rgb(&files[0])?;
    let (w, h) = first.dimensions();
    let boxes = hand_boxes(a, &files)?;
    let k = intrinsics(a)?;
    let protocol = protocol_for(boxes.is_some(), k, a.hand_box_scale, shared_crop(a, w, h)?);
    let boxes = boxes.unwrap_or_else(|| vec![[None, None]; files.len()]);
    let batch = a.batch.unwrap_or(8).min(files.len());
    let spec = PlanSpec {
        width: w as usize,
        height: h as usize,
        batch,
        protocol,
    };
    spec.check()?;
    eprintln!(
        "[infer] {} frames of {w}×{h} in {}, batch {batch}",
        files.len(),
        dir.display()
    );
    let l = load(a)?;
    let (gpu, cfg) = (&l.gpu, &l.model.config);
    let class_override = match &a.object_class {
        Some(n) => Some(cfg.classes.iter().position(|c| c == n).ok_or_else(|| {
            hopgpu::Error::Invalid(format!(
                "--object-class `{n}` is not one of {:?}",
                cfg.classes
            ))
        })?),
        None => None,
    };
    let runner = match a.batch {
        Some(_) => SequenceRunner::new(gpu, &l.model, &spec)?,
        None => SequenceRunner::largest_fitting(gpu, &l.model, &spec)?,
    };
    let batch = runner.plan().spec.batch;
    eprintln!(
        "[infer] model `{}` loaded and planned: {} dispatches, {:.1} MiB of plan memory",
        cfg.name,
        runner.plan().plan.dispatch_count(),
        runner.plan().plan.peak_bytes() as f64 / 1048576.0
    );
    let mut preds = Vec::with_capacity(files.len());
    let t_run = Instant::now();
    let mut gpu_s = 0.0;
    for (chunk, box_chunk) in files.chunks(batch).zip(boxes.chunks(batch)) {
        let images: Vec<image::RgbImage> = chunk
            .iter()
            .map(|p| {
                let img = load_rgb(p)?;
                if img.dimensions() != (w, h) {
                    return Err(hopgpu::Error::Invalid(format!(
                        "{}: {}×{} pixels, but the sequence's frames are {w}×{h}",
                        p.display(),
                        img.width(),
                        img.height()
                    )));
                }
                Ok(img)
            })
            .collect::<hopgpu::Result<_>>()?;
        let frames: Vec<Frame> = images
            .iter()
            .zip(box_chunk)
            .map(|(image, hands)| Frame {
                image,
                hands: *hands,
            })
            .collect();
        let t = Instant::now();
        preds.extend(runner.run(gpu, &frames)?);
        gpu_s += t.elapsed().as_secs_f64();
        let done = preds.len();
        eprintln!(
            "[infer] frames {done}/{} ({:.2} frames/s)",
            files.len(),
            done as f64 / t_run.elapsed().as_secs_f64()
        );
    }
    if let Some(p) = runner.plan().plan.last_profile() {
        eprintln!("{}", p.table());
    }
    let class = class_override.unwrap_or_else(|| majority_class(&preds));
    std::fs::create_dir_all(&a.out).map_err(|e| hopgpu::Error::io(&a.out, e))?;
    let seq = a.out.join("predictions.safetensors");
    write_prediction(&seq, &to_prediction(&preds, class)?)?;
    let mut lines = String::new();
    for (i, (p, f)) in preds.iter().zip(&files).enumerate() {
        let c = p.class();
        let line = serde_json::json!({
            "frame": i,
            "file": f.file_name().map(|n| n.to_string_lossy().into_owned()),
            "hand_boxes": { "right": boxes[i][0], "left": boxes[i][1] },
            "class": { "index": c, "name": cfg.classes[c], "probability": p.class_probs[c] },
            "hopformer": hopformer_terms(p),
        });
        lines.push_str(&line.to_string());
        lines.push('\n');
    }
    let jl = a.out.join("frames.jsonl");
    std::fs::write(&jl, lines).map_err(|e| hopgpu::Error::io(&jl, e))?;
    let meta = serde_json::json!({
        "schema": "hopgpu sequence v1 (examples/infer/OUTPUT.md)",
        "frames": files.len(),
        "batch": batch,
        "model": { "config": cfg.name, "weights": l.weights, "random_weights": l.random },
        "adapter": gpu.adapter_name(),
        "protocol": protocol_json(runner.plan()),
        "object_class": { "index": class, "name": cfg.classes[class], "chosen": if class_override.is_some() { "--object-class" } else { "majority of frames" } },
        "timings_s": { "forwards_and_reads": gpu_s, "frames_per_s": files.len() as f64 / gpu_s.max(1e-9), "total": t0.elapsed().as_secs_f64() },
    });
    let mp = a.out.join("sequence.json");
    std::fs::write(&mp, serde_json::to_string_pretty(&meta).unwrap_or_default())
        .map_err(|e| hopgpu::Error::io(&mp, e))?;
    if l.random {
        eprintln!("[infer] NOTE: the weights are random, so the poses, classes and depths are meaningless");
    }
    eprintln!(
        "[infer] wrote {0}/predictions.safetensors (object: {1}), frames.jsonl, sequence.json; evaluate with: cargo run --release --example eval -- --pred {0}/predictions.safetensors --gt GT.safetensors",
        a.out.display(),
        cfg.classes[class]
    );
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
