//! `wilor`: an image and a hand box → WiLoR's MANO hand (rolpotamias/WiLoR's model and demo
//! conventions) → what `examples/fit` reads as the hand initialisation, and WiLoR's raw outputs.
//!
//! Writes DIR/wilor.json (WiLoR's outputs per crop and in the frame), DIR/hand.obj (the posed
//! mesh in the frame's camera) and DIR/hand_init.json (the `camera` and `hand` blocks of a
//! `sample.json`: the mesh with the MANO parameters it was made from, flat hand mean).

use std::path::PathBuf;
use std::process::ExitCode;

use hopgpu::hand::{model_or_synthetic, Side};
use hopgpu::hopformer::wilor_model::{
    estimate, random_store, HandCrop, WilorModel, WilorModelConfig, DEMO_RESCALE,
};
use hopgpu::io::image::load_rgb;
use hopgpu::io::obj::write_obj;
use hopgpu::Gpu;

const USAGE: &str = "\
usage: wilor --image IMAGE --box x0,y0,x1,y1 [--side right|left] [--weights FILE]
             [--config tiny|full|FILE.json] [--mano FILE|DIR] [--rescale F] [--out DIR] [--help]

WiLoR (rolpotamias/WiLoR) on one hand of one image: the demo's crop (box centre, side
rescale × its longer side, a left hand mirrored), the model, the outputs mirrored back and
placed in the frame's camera (focal 5000/256 · max(W, H), principal point at the centre).

  --image    PNG or JPEG
  --box      the hand's box in pixels (a detector's)
  --side     right (default) or left
  --weights  wilor_final.ckpt (its state_dict) or a safetensors file of the same names
             (backbone.*, refine_net.*); without it the weights are RANDOM, generated for
             --config (default tiny): a pipeline check, not a hand estimate
  --map      the name map the weights are read through (a built-in name or a JSON file,
             weights-format/NAMEMAP.md; default `wilor`); unplaced tensors are reported
  --config   tiny, full (default with --weights: the file's `config` metadata, else full), or a
             JSON WilorModelConfig
  --mano     the right MANO model (file, or MANO's models/ folder; weights-format/MANO.md);
             default: the synthetic stand-in hand (named as such in the outputs)
  --rescale  box rescale factor (demo.py's default 2.0)
  --out      output directory (default out/wilor)
  --into-sample DIR  also make DIR/sample.json (hopgpu's fit sample) take this hand: its
             `camera` and `hand` entries are replaced by WiLoR's (the mesh copied to
             DIR/wilor_hand.obj, the MANO parameters with it; the file before as
             sample.json.before-wilor), so that `fit --sample DIR` starts from WiLoR";

struct Args {
    image: PathBuf,
    bbox: [f64; 4],
    side: Side,
    weights: Option<PathBuf>,
    map: Option<String>,
    config: Option<String>,
    mano: Option<PathBuf>,
    rescale: f64,
    out: PathBuf,
    into_sample: Option<PathBuf>,
}

fn parse() -> Result<Option<Args>, String> {
    let mut it = std::env::args().skip(1);
    let (mut image, mut bbox) = (None, None);
    let mut a = Args {
        image: PathBuf::new(),
        bbox: [0.0; 4],
        side: Side::Right,
        weights: None,
        map: None,
        into_sample: None,
        config: None,
        mano: None,
        rescale: DEMO_RESCALE,
        out: PathBuf::from("out/wilor"),
    };
    while let Some(k) = it.next() {
        let mut value = || {
            it.next()
                .ok_or_else(|| format!("{k} needs a value (see --help)"))
        };
        match k.as_str() {
            "--help" | "-h" => return Ok(None),
            "--image" => image = Some(PathBuf::from(value()?)),
            "--box" => {
                let v = value()?;
                let n: Vec<f64> = v
                    .split(',')
                    .map(|x| x.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| format!("--box {v}: {e}"))?;
                bbox = Some(
                    <[f64; 4]>::try_from(n)
                        .map_err(|_| format!("--box {v}: needs four numbers x0,y0,x1,y1"))?,
                );
            }
            "--side" => {
                a.side = match value()?.as_str() {
                    "right" => Side::Right,
                    "left" => Side::Left,
                    s => return Err(format!("--side {s}: right or left")),
                }
            }
            "--weights" => a.weights = Some(PathBuf::from(value()?)),
            "--map" => a.map = Some(value()?),
            "--config" => a.config = Some(value()?),
            "--mano" => a.mano = Some(PathBuf::from(value()?)),
            "--rescale" => {
                let v = value()?;
                a.rescale = v.parse().map_err(|e| format!("--rescale {v}: {e}"))?;
            }
            "--out" => a.out = PathBuf::from(value()?),
            "--into-sample" => a.into_sample = Some(PathBuf::from(value()?)),
            other => return Err(format!("unknown argument `{other}` (see --help)")),
        }
    }
    a.image = image.ok_or("--image is required (see --help)")?;
    a.bbox = bbox.ok_or("--box is required (see --help)")?;
    Ok(Some(a))
}

fn config(name: Option<&str>, default: WilorModelConfig) -> hopgpu::Result<WilorModelConfig> {
    match name {
        None => Ok(default),
        Some("tiny") => Ok(WilorModelConfig::tiny()),
        Some("full") => Ok(WilorModelConfig::full()),
        Some(path) => {
            let text =
                hopgpu::io::read_text(std::path::Path::new(path), hopgpu::io::MAX_JSON_FILE_BYTES)?;
            serde_json::from_str(&text).map_err(|e| hopgpu::Error::format(path, e.to_string()))
        }
    }
}

/// A safetensors file or a torch checkpoint (WiLoR's `wilor_final.ckpt`: Lightning's
/// `state_dict`), through the name map `map` (default `wilor`: `backbone.*` and `refine_net.*`
/// kept; BatchNorm's step counters, the discriminator, MANO's buffers and `initialized`
/// dropped). Every tensor the map does not place is reported at once.
fn open_weights(p: &std::path::Path, map: &str) -> hopgpu::Result<hopgpu::nn::WeightStore> {
    let map = hopgpu::nn::NameMap::resolve(map)?;
    map.map_file(p)?.into_store()
}

/// Replaces the `camera` and `hand` entries of `dir/sample.json` with WiLoR's (`init`), the
/// mesh copied beside it; the previous file is kept as `sample.json.before-wilor`. The result
/// is checked by loading it as `fit` does.
fn into_sample(
    dir: &std::path::Path,
    mesh: &std::path::Path,
    init: &serde_json::Value,
) -> hopgpu::Result<()> {
    let path = dir.join("sample.json");
    let text = hopgpu::io::read_text(&path, hopgpu::io::MAX_JSON_FILE_BYTES)?;
    let mut j: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        hopgpu::Error::format(path.display().to_string(), format!("sample JSON: {e}"))
    })?;
    let obj = j.as_object_mut().ok_or_else(|| {
        hopgpu::Error::format(path.display().to_string(), "sample JSON is not an object")
    })?;
    obj.insert("camera".into(), init["camera"].clone());
    let mut hand = init["hand"].clone();
    hand["mesh"] = "wilor_hand.obj".into();
    obj.insert("hand".into(), hand);
    let copy = dir.join("wilor_hand.obj");
    std::fs::copy(mesh, &copy).map_err(|e| hopgpu::Error::io(&copy, e))?;
    let backup = dir.join("sample.json.before-wilor");
    std::fs::write(&backup, &text).map_err(|e| hopgpu::Error::io(&backup, e))?;
    let out =
        serde_json::to_string_pretty(&j).map_err(|e| hopgpu::Error::Invalid(e.to_string()))?;
    std::fs::write(&path, out).map_err(|e| hopgpu::Error::io(&path, e))?;
    if let Err(e) = hopgpu::fit::Sample::load(dir) {
        // Leave the sample as it was: the user's file is not left broken.
        std::fs::write(&path, &text).map_err(|e| hopgpu::Error::io(&path, e))?;
        return Err(e);
    }
    Ok(())
}

fn run(a: &Args) -> hopgpu::Result<()> {
    let gpu = Gpu::new()?;
    let (store, random) =
        match &a.weights {
            Some(p) => (open_weights(p, a.map.as_deref().unwrap_or("wilor"))?, false),
            None => {
                let c = config(a.config.as_deref(), WilorModelConfig::tiny())?;
                eprintln!(
                "[wilor] no --weights: RANDOM weights of a {} config (outputs are meaningless; \
                 this checks the pipeline)",
                if c == WilorModelConfig::tiny() { "tiny" } else { "given" }
            );
                (random_store(&c, 0)?, true)
            }
        };
    let cfg = match (&a.config, random) {
        (_, true) | (Some(_), false) => {
            config(a.config.as_deref(), WilorModelConfig::from_store(&store)?)?
        }
        (None, false) => WilorModelConfig::from_store(&store)?,
    };
    let mano = model_or_synthetic(a.mano.as_deref(), Side::Right)?;
    let model = WilorModel::load(&gpu, &store, "", &cfg, &mano)?;
    let image = load_rgb(&a.image)?;
    let crop = HandCrop::from_box(a.bbox, a.side == Side::Right, a.rescale)?;
    let plan = model.plan_frame(&gpu, image.width() as usize, image.height() as usize, 1)?;
    let (out, frames) = estimate(&gpu, &model, &plan, &image, &[crop])?;
    let f = &frames[0];
    if let Some(s) = f.antialias_sigma {
        eprintln!(
            "[wilor] a large crop: the frame is blurred first (σ = {s:.2} px), as WiLoR does"
        );
    }
    std::fs::create_dir_all(&a.out).map_err(|e| hopgpu::Error::io(&a.out, e))?;
    // WiLoR's demo draws a left hand with the right hand's triangles reversed.
    let faces: Vec<[u32; 3]> = mano
        .faces
        .iter()
        .map(|&[x, y, z]| if crop.right { [x, y, z] } else { [x, z, y] })
        .collect();
    write_obj(
        a.out.join("hand.obj"),
        &format!(
            "WiLoR hand ({}), frame camera, metres{}",
            if crop.right { "right" } else { "left" },
            if random { "; RANDOM weights" } else { "" }
        ),
        &f.posed_vertices(),
        &faces,
    )?;
    let side = if crop.right { "right" } else { "left" };
    let init = serde_json::json!({
        "camera": f.camera(),
        "hand": {"side": side, "mesh": "hand.obj", "mano": f.mano},
    });
    let j = serde_json::json!({
        "model": {
            "weights": a.weights.as_ref().map_or("random (generated)".into(), |p| p.display().to_string()),
            "random_weights": random,
            "config": cfg,
        },
        "mano": {"source": mano.source, "synthetic": mano.synthetic},
        "image": {"path": a.image.display().to_string(), "width": image.width(), "height": image.height()},
        "box": a.bbox,
        "crop": {"center": crop.center, "size": crop.size, "right": crop.right, "rescale": a.rescale},
        "crop_outputs": {
            "pred_cam": out.pred_cam,
            "pred_cam_t": out.pred_cam_t,
            "global_orient": &out.rotations[..9],
            "hand_pose": &out.rotations[9..],
            "betas": out.betas,
            "pred_vertices": out.vertices,
            "pred_keypoints_3d": out.keypoints_3d,
            "pred_keypoints_2d": out.keypoints_2d,
            "note": "the crop's frame: a left hand's are those of its mirrored (right-hand) crop"
        },
        "frame": {
            "pred_cam": f.pred_cam,
            "cam_t_full": f.cam_t_full,
            "focal_length": f.focal,
            "img_size": f.img_size,
            "vertices": f.vertices,
            "keypoints_3d": f.keypoints_3d,
            "keypoints_2d": f.keypoints_2d,
            "mano": f.mano,
            "antialias_sigma_px": f.antialias_sigma,
        },
    });
    for (name, v) in [("wilor.json", &j), ("hand_init.json", &init)] {
        let p = a.out.join(name);
        let text =
            serde_json::to_string_pretty(v).map_err(|e| hopgpu::Error::Invalid(e.to_string()))?;
        std::fs::write(&p, text).map_err(|e| hopgpu::Error::io(&p, e))?;
    }
    if let Some(dir) = &a.into_sample {
        into_sample(dir, &a.out.join("hand.obj"), &init)?;
        eprintln!(
            "[wilor] {}/sample.json now starts from this hand (camera and hand replaced; the old file is sample.json.before-wilor)",
            dir.display()
        );
    }
    eprintln!(
        "[wilor] {side} hand: cam_t_full {:?}, outputs in {}",
        f.cam_t_full,
        a.out.display()
    );
    if random || mano.synthetic {
        eprintln!("[wilor] NOTE: random weights and/or the synthetic MANO: the hand is not a real estimate");
    }
    Ok(())
}

fn main() -> ExitCode {
    match parse() {
        Ok(None) => {
            println!("{USAGE}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("wilor: {e}");
            ExitCode::from(2)
        }
        Ok(Some(a)) => match run(&a) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("wilor: {e}");
                ExitCode::FAILURE
            }
        },
    }
}
