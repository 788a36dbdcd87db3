//! Training samples from finished EC-fit runs: reads what `examples/fit --dataset DIR --out
//! OUT` wrote (OUT/<name>/`params.json`, `hand.obj`, `object.obj`, `done.json`) together with
//! the input sample folder (DIR/<name>, either format, for the image and camera) into the
//! same [`Labels`] the synthetic generator makes. The mapping is documented in
//! `src/data/DATA.md` ("Labels from EC-fit results").
//!
//! Samples without a parsing `done.json` (unfinished or failed), whose hand has no MANO
//! parameters, whose category is not in the model's class list, or whose meshes disagree
//! with the parameters, are returned in [`FitResults::skipped`] with the reason; corrupt
//! files are errors naming the file and the field.

use std::path::{Path, PathBuf};

use image::RgbImage;
use serde::Deserialize;

use super::synthetic::{HandLabel, Labels, ObjectLabel, FORMAT};
use crate::error::{Error, Result};
use crate::fit::dataset::{self, Dataset, SampleEntry, SampleKind, DONE_FILE, ERROR_FILE};
use crate::fit::sample::{HandInit, ManoParams};
use crate::fit::{ecfit, Sample};
use crate::hand::model::{NUM_BETAS, NUM_VERTS};
use crate::hand::{forward_cpu, HandPose, ManoModel, Side};
use crate::hopformer::protocol::Intrinsics;
use crate::kernels::rotations::cpu as rot;
use crate::object::Category;

/// Default largest distance, metres, between a mesh the fit wrote and the same mesh rebuilt
/// from the parameters it wrote.
pub const DEFAULT_TOLERANCE_M: f32 = 1e-4;

/// How fit results are read.
#[derive(Clone, Debug)]
pub struct ReadOptions<'a> {
    /// The model's class names, by class index (e.g. [`super::DatasetIndex::classes`]); a
    /// sample's category is looked up here by name (case-insensitive).
    pub classes: Vec<String>,
    /// The right hand's MANO model (the one the fit used).
    pub mano_right: &'a ManoModel,
    /// The left hand's MANO model.
    pub mano_left: &'a ManoModel,
    /// Largest distance, metres, between `hand.obj` / `object.obj` and the meshes rebuilt from
    /// `params.json` (a larger one skips the sample): [`DEFAULT_TOLERANCE_M`].
    pub tolerance_m: f32,
}

/// Which labels a fit cannot give (beyond [`HandLabel::present`]: EC-fit fits one hand, the
/// other is absent).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Presence {
    /// Always false: EC-fit fits a rigid object, so `object.articulation` is 0 (the
    /// template's own state), not a measured angle.
    pub articulation: bool,
    /// Whether the MANO parameters were refined by stage 3 (false: they are the input
    /// sample's initialisation, which `hand.obj` then equals).
    pub hand_refined: bool,
}

/// One training sample made from a fit.
#[derive(Clone, Debug)]
pub struct FitSample {
    /// The sample's name (its input and output folder's).
    pub name: String,
    /// The input sample's image.
    pub image: RgbImage,
    /// The labels (image size, K for that size).
    pub labels: Labels,
    /// The fitted object's uniform scale over the sample's template:
    /// `vertices = scale · R · template + t`.
    pub object_scale: f32,
    /// The faces of `labels.object.vertices` (the sample's template, not the pool's).
    pub object_faces: Vec<[u32; 3]>,
    /// What the fit could not know.
    pub presence: Presence,
}

/// What [`read_fit_results`] found.
#[derive(Clone, Debug, Default)]
pub struct FitResults {
    /// The samples read, in dataset order.
    pub samples: Vec<FitSample>,
    /// (name, reason) of every sample left out, in dataset order.
    pub skipped: Vec<(String, String)>,
}

/// One sample's outcome.
#[derive(Clone, Debug)]
pub enum Read {
    /// A training sample.
    Sample(Box<FitSample>),
    /// Left out, and why.
    Skipped(String),
}

#[derive(Deserialize)]
struct ObjectJson {
    category: String,
    rotation: [f32; 9],
    translation_m: [f32; 3],
    scale: f32,
}

#[derive(Deserialize)]
struct ParamsJson {
    object: ObjectJson,
    hand: Option<ManoParams>,
}

fn bad(path: &Path, msg: String) -> Error {
    Error::format(path.display().to_string(), msg)
}

/// The `v` lines of an OBJ file; errors name the file and line.
fn read_obj_vertices(path: &Path) -> Result<Vec<[f32; 3]>> {
    let text = crate::io::read_text(path, crate::io::MAX_MESH_FILE_BYTES)?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        if it.next() != Some("v") {
            continue;
        }
        let nums: Vec<f32> = it
            .take(3)
            .map(|s| s.parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| bad(path, format!("line {}: vertex: {e}", n + 1)))?;
        if nums.len() != 3 || nums.iter().any(|x| !x.is_finite()) {
            return Err(bad(
                path,
                format!("line {}: a vertex needs three finite numbers", n + 1),
            ));
        }
        out.push([nums[0], nums[1], nums[2]]);
    }
    Ok(out)
}

fn max_dist(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(p, q)| {
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
        })
        .fold(0.0, f32::max)
}

fn check_mano(m: &ManoParams, path: &Path, field: &str) -> Result<()> {
    for (n, v, want) in [
        ("global_orient", &m.global_orient, 3),
        ("hand_pose", &m.hand_pose, 45),
        ("betas", &m.betas, NUM_BETAS),
        ("transl", &m.transl, 3),
    ] {
        if v.len() != want {
            return Err(bad(
                path,
                format!("{field}.{n}: {} numbers, expected {want}", v.len()),
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad(path, format!("{field}.{n}: holds a non-finite number")));
        }
    }
    Ok(())
}

/// Why a sample without a parsing `done.json` is left out.
fn unfinished(odir: &Path) -> String {
    let err = odir.join(ERROR_FILE);
    if odir.join(DONE_FILE).is_file() {
        "done.json does not parse (the dataset runner counts it as unfinished)".into()
    } else if let Ok(text) = std::fs::read_to_string(&err) {
        let first = text.lines().next().unwrap_or("").trim();
        format!("no done.json: the fit failed ({ERROR_FILE}: {first})")
    } else if odir.is_dir() {
        "no done.json: the fit did not finish".into()
    } else {
        "no output folder: the sample was not run".into()
    }
}

/// Reads one sample: its output folder `out_dir/<entry.name>` and its input `entry.dir`.
pub fn read_fit_sample(entry: &SampleEntry, out_dir: &Path, opts: &ReadOptions) -> Result<Read> {
    if !(opts.tolerance_m.is_finite() && opts.tolerance_m >= 0.0) {
        return Err(Error::Invalid(format!(
            "fit results: tolerance_m = {} must be a finite distance ≥ 0",
            opts.tolerance_m
        )));
    }
    let odir: PathBuf = out_dir.join(&entry.name);
    if dataset::read_done(&odir).is_none() {
        return Ok(Read::Skipped(unfinished(&odir)));
    }
    let pp = odir.join("params.json");
    let text = crate::io::read_text(&pp, crate::io::MAX_JSON_FILE_BYTES)?;
    let params: ParamsJson =
        serde_json::from_str(&text).map_err(|e| bad(&pp, format!("params.json: {e}")))?;
    let o = &params.object;
    if !(o.scale.is_finite() && o.scale > 0.0) {
        return Err(bad(
            &pp,
            format!("object.scale = {} must be positive", o.scale),
        ));
    }
    if o.rotation
        .iter()
        .chain(&o.translation_m)
        .any(|x| !x.is_finite())
    {
        return Err(bad(
            &pp,
            "object.rotation / object.translation_m hold a non-finite number".into(),
        ));
    }
    if let Some(h) = &params.hand {
        check_mano(h, &pp, "hand")?;
    }
    let category = Category::from_name(&o.category);
    let sample: Sample = match entry.kind {
        SampleKind::Hopgpu => Sample::load(&entry.dir)?,
        SampleKind::EcFit => ecfit::load(&entry.dir, Some(category.clone()))?.sample,
    };
    if sample.object.category.name() != category.name() {
        return Err(bad(
            &pp,
            format!(
                "object.category `{}` is not the input sample's `{}` ({}): is OUT from another \
                 dataset?",
                o.category,
                sample.object.category.name(),
                entry.dir.display()
            ),
        ));
    }
    let Some(class) = opts
        .classes
        .iter()
        .position(|c| c.eq_ignore_ascii_case(category.name()))
    else {
        return Ok(Read::Skipped(format!(
            "category `{}` is not among the model's classes {:?}",
            category.name(),
            opts.classes
        )));
    };
    // MANO parameters: stage 3's, else the input's (then hand.obj is the initialisation).
    let hand_refined = params.hand.is_some();
    let mano =
        match (params.hand, &sample.hand) {
            (Some(m), _) => m,
            (None, HandInit::Mano(m))
            | (None, HandInit::Mesh(crate::fit::sample::HandMesh { mano: Some(m), .. })) => {
                check_mano(m, &entry.dir, "hand.mano")?;
                m.clone()
            }
            (None, HandInit::Mesh(_)) => return Ok(Read::Skipped(
                "no MANO parameters: params.json's hand is null and the input's hand is a mesh \
                 without them"
                    .into(),
            )),
        };
    let model = match sample.side {
        Side::Right => opts.mano_right,
        Side::Left => opts.mano_left,
    };
    if model.side != sample.side {
        return Err(Error::Invalid(format!(
            "fit results: the {:?} MANO model given is a {:?} hand",
            sample.side, model.side
        )));
    }
    let hand_pose: Vec<f32> = if mano.flat_hand_mean {
        mano.hand_pose.clone()
    } else {
        if model.hands_mean.len() != 45 {
            return Err(Error::Invalid(format!(
                "{}: hand.flat_hand_mean is false but the MANO model ({}) has no 45-number \
                 hands_mean",
                pp.display(),
                model.source
            )));
        }
        mano.hand_pose
            .iter()
            .zip(&model.hands_mean)
            .map(|(a, b)| a + b)
            .collect()
    };
    let transl = [mano.transl[0], mano.transl[1], mano.transl[2]];
    let fwd = forward_cpu(
        model,
        HandPose::AxisAngle,
        true,
        &mano.betas,
        &mano.global_orient,
        &hand_pose,
        transl,
    );
    let to3 = |v: &[f64]| -> Vec<[f32; 3]> {
        v.chunks_exact(3)
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect()
    };
    let hand_v = to3(&fwd.vertices);
    let hand_kp = to3(&fwd.keypoints);
    let hp = odir.join("hand.obj");
    let hand_obj = read_obj_vertices(&hp)?;
    if hand_obj.len() != NUM_VERTS {
        return Err(bad(
            &hp,
            format!("{} vertices, expected {NUM_VERTS}", hand_obj.len()),
        ));
    }
    let dh = max_dist(&hand_v, &hand_obj);
    if dh.is_nan() || dh > opts.tolerance_m {
        return Ok(Read::Skipped(format!(
            "hand.obj is {:.3} mm from the MANO hand of the parameters (is the MANO model the \
             fit's?)",
            dh * 1e3
        )));
    }
    // Object: v = s · R · template + t.
    let r = o.rotation;
    let s = o.scale;
    let t = o.translation_m;
    let object_v: Vec<[f32; 3]> = sample
        .object
        .mesh
        .vertices
        .iter()
        .map(|p| {
            std::array::from_fn(|i| {
                s * (r[i * 3] * p[0] + r[i * 3 + 1] * p[1] + r[i * 3 + 2] * p[2]) + t[i]
            })
        })
        .collect();
    let op = odir.join("object.obj");
    let object_obj = read_obj_vertices(&op)?;
    if object_obj.len() != object_v.len() {
        return Err(bad(
            &op,
            format!(
                "{} vertices, the input sample's template has {}",
                object_obj.len(),
                object_v.len()
            ),
        ));
    }
    let dobj = max_dist(&object_v, &object_obj);
    if dobj.is_nan() || dobj > opts.tolerance_m {
        return Ok(Read::Skipped(format!(
            "object.obj is {:.3} mm from the template posed by params.json's object pose",
            dobj * 1e3
        )));
    }
    // Camera: the sample's (at the masks' size) scaled to the image.
    let image = sample.image.clone().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: the input sample has no image",
            entry.dir.display()
        ))
    })?;
    let (w, h) = (image.width() as usize, image.height() as usize);
    let cam = sample
        .camera
        .resized(w, h)
        .map_err(|e| Error::Invalid(format!("{}: camera: {e}", entry.dir.display())))?;
    let k = Intrinsics {
        fx: cam.fx,
        fy: cam.fy,
        cx: cam.cx,
        cy: cam.cy,
    };
    let proj = |p: &[f32; 3]| -> [f32; 2] {
        let z = p[2] as f64;
        [
            (k.fx as f64 * p[0] as f64 / z + k.cx as f64) as f32,
            (k.fy as f64 * p[1] as f64 / z + k.cy as f64) as f32,
        ]
    };
    let bbox_of = |v: &[[f32; 3]]| -> [f32; 4] {
        v.iter().map(proj).fold(
            [
                f32::INFINITY,
                f32::INFINITY,
                f32::NEG_INFINITY,
                f32::NEG_INFINITY,
            ],
            |b, q| {
                [
                    b[0].min(q[0]),
                    b[1].min(q[1]),
                    b[2].max(q[0]),
                    b[3].max(q[1]),
                ]
            },
        )
    };
    if let Some(p) = hand_v
        .iter()
        .chain(&object_v)
        .find(|p| p[2].is_nan() || p[2] <= 0.0)
    {
        return Ok(Read::Skipped(format!(
            "a fitted vertex {p:?} is not in front of the camera"
        )));
    }
    let side_name = |s: Side| match s {
        Side::Right => "right",
        Side::Left => "left",
    };
    let absent = |side: Side| HandLabel {
        side: side_name(side).into(),
        present: false,
        global_orient: vec![],
        hand_pose: vec![],
        betas: vec![],
        transl: vec![],
        flat_hand_mean: true,
        vertices: vec![],
        keypoints_3d: vec![],
        keypoints_2d: vec![],
        bbox: None,
    };
    let fitted = HandLabel {
        side: side_name(sample.side).into(),
        present: true,
        global_orient: mano.global_orient.clone(),
        hand_pose,
        betas: mano.betas.clone(),
        transl: transl.to_vec(),
        flat_hand_mean: true,
        keypoints_2d: hand_kp.iter().map(proj).collect(),
        keypoints_3d: hand_kp,
        bbox: Some(bbox_of(&hand_v)),
        vertices: hand_v,
    };
    let (right, left) = match sample.side {
        Side::Right => (fitted, absent(Side::Left)),
        Side::Left => (absent(Side::Right), fitted),
    };
    let rd: [f64; 9] = r.map(|x| x as f64);
    let object = ObjectLabel {
        class,
        name: opts.classes[class].clone(),
        rotation: std::array::from_fn(|i| std::array::from_fn(|j| r[i * 3 + j])),
        rot6d: rot::matrix_to_rot6d(rd).map(|x| x as f32),
        translation: t,
        articulation: 0.0,
        articulated: sample.object.articulation.is_some(),
        bbox: bbox_of(&object_v),
        vertices: object_v,
    };
    let labels = Labels {
        format: FORMAT.into(),
        seed: entry.index as u64,
        width: w,
        height: h,
        intrinsics: [k.fx, k.fy, k.cx, k.cy],
        k: k.matrix(),
        right,
        left,
        object,
    };
    labels.check(&pp.display().to_string())?;
    Ok(Read::Sample(Box::new(FitSample {
        name: entry.name.clone(),
        image,
        labels,
        object_scale: s,
        object_faces: sample.object.mesh.faces.clone(),
        presence: Presence {
            articulation: false,
            hand_refined,
        },
    })))
}

/// Reads every sample of `data` (the input dataset `fit --dataset` ran on, or a shard of it)
/// from `out_dir`: the training samples, and (name, reason) of those left out.
pub fn read_fit_results(data: &Dataset, out_dir: &Path, opts: &ReadOptions) -> Result<FitResults> {
    let mut out = FitResults::default();
    for e in &data.samples {
        match read_fit_sample(e, out_dir, opts)? {
            Read::Sample(s) => out.samples.push(*s),
            Read::Skipped(why) => out.skipped.push((e.name.clone(), why)),
        }
    }
    Ok(out)
}

/// [`read_fit_results`] of every sample folder under `input_dir` ([`Dataset::discover`]).
pub fn read_fit_dir(input_dir: &Path, out_dir: &Path, opts: &ReadOptions) -> Result<FitResults> {
    read_fit_results(&Dataset::discover(input_dir)?, out_dir, opts)
}
