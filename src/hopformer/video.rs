//! Sequences: a folder of frames (or a video's frames), per-frame hand boxes, the camera, and
//! the per-frame predictions as one `examples/eval` prediction file, so that MDev and ACC can
//! be computed on predicted sequences. One plan serves every frame; frames run in batches.

use std::path::{Path, PathBuf};

use serde_json::Value as Json;

use super::model::{Hopformer, InferencePlan};
use super::output::FramePrediction;
use super::protocol::{Frame, HandBox, Intrinsics, PlanSpec, Protocol};
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::metrics::data::{HandFrames, Prediction};
use crate::metrics::frames::Frames;

/// Most frames one sequence may hold (a 30 fps hour).
pub const MAX_FRAMES: usize = 108_000;

/// The image files of `dir` (`.png`, `.jpg`, `.jpeg`, any case), sorted by name, as a video's
/// extracted frames are numbered. An empty folder is an error.
pub fn list_frames(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut v = Vec::new();
    for e in rd {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let ext = p
            .extension()
            .and_then(|x| x.to_str())
            .map(str::to_ascii_lowercase);
        if p.is_file() && matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) {
            v.push(p);
        }
    }
    v.sort();
    if v.is_empty() {
        return Err(Error::format(
            dir.display().to_string(),
            "no .png / .jpg frames in the folder",
        ));
    }
    if v.len() > MAX_FRAMES {
        return Err(Error::format(
            dir.display().to_string(),
            format!("{} frames exceed the limit of {MAX_FRAMES}", v.len()),
        ));
    }
    Ok(v)
}

fn parse_box(v: &Json, what: &str) -> Result<Option<HandBox>> {
    if v.is_null() {
        return Ok(None);
    }
    let a = v
        .as_array()
        .filter(|a| a.len() == 4)
        .ok_or_else(|| Error::Invalid(format!("{what}: expected [x0, y0, x1, y1] or null")))?;
    let mut b = [0f32; 4];
    for (i, x) in a.iter().enumerate() {
        let f = x
            .as_f64()
            .filter(|f| f.is_finite() && f.abs() < 1e7)
            .ok_or_else(|| Error::Invalid(format!("{what}[{i}] = {x} is not a finite pixel")))?;
        b[i] = f as f32;
    }
    if b[2] <= b[0] || b[3] <= b[1] {
        return Err(Error::Invalid(format!(
            "{what} = {b:?}: need x1 > x0 and y1 > y0"
        )));
    }
    Ok(Some(b))
}

fn parse_pair(v: &Json, what: &str) -> Result<[Option<HandBox>; 2]> {
    let o = v
        .as_object()
        .ok_or_else(|| Error::Invalid(format!("{what}: expected {{\"right\": …, \"left\": …}}")))?;
    for k in o.keys() {
        if k != "right" && k != "left" {
            return Err(Error::Invalid(format!(
                "{what}: unknown key `{k}` (right, left)"
            )));
        }
    }
    let get = |k: &str| parse_box(o.get(k).unwrap_or(&Json::Null), &format!("{what}.{k}"));
    Ok([get("right")?, get("left")?])
}

/// Hand boxes for `frames`, from JSON text (`source` names it in errors). Three forms:
/// `{"right": [x0, y0, x1, y1] | null, "left": …}` — the same boxes for every frame;
/// `[{"right": …, "left": …}, …]` — one entry per frame in order;
/// `{"frames": {"<file name>": {"right": …, "left": …}, …}}` — by frame file name (a frame
/// missing from it has no hands). Pixels, x right, y down.
pub fn parse_hand_boxes(
    text: &str,
    source: &str,
    frames: &[PathBuf],
) -> Result<Vec<[Option<HandBox>; 2]>> {
    let j: Json = serde_json::from_str(text)
        .map_err(|e| Error::Invalid(format!("{source}: not JSON: {e}")))?;
    if let Some(a) = j.as_array() {
        if a.len() != frames.len() {
            return Err(Error::Invalid(format!(
                "{source}: {} box entries for {} frames",
                a.len(),
                frames.len()
            )));
        }
        return a
            .iter()
            .enumerate()
            .map(|(i, v)| parse_pair(v, &format!("{source}[{i}]")))
            .collect();
    }
    if let Some(map) = j.get("frames").and_then(Json::as_object) {
        let names: Vec<String> = frames
            .iter()
            .map(|p| {
                p.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default()
            })
            .collect();
        for k in map.keys() {
            if !names.contains(k) {
                return Err(Error::Invalid(format!(
                    "{source}: boxes for `{k}`, which is not one of the frames"
                )));
            }
        }
        return names
            .iter()
            .map(|n| match map.get(n) {
                Some(v) => parse_pair(v, &format!("{source}: frames.{n}")),
                None => Ok([None, None]),
            })
            .collect();
    }
    let pair = parse_pair(&j, source)?;
    Ok(vec![pair; frames.len()])
}

/// Hand boxes from the command line's inline form `right:x0,y0,x1,y1;left:x0,y0,x1,y1`
/// (either part may be left out: that hand is missing).
pub fn parse_inline_boxes(text: &str) -> Result<[Option<HandBox>; 2]> {
    let mut out = [None, None];
    for part in text.split(';').map(str::trim).filter(|p| !p.is_empty()) {
        let (side, nums) = part.split_once(':').ok_or_else(|| {
            Error::Invalid(format!("hand box `{part}`: expected right:x0,y0,x1,y1"))
        })?;
        let i = match side.trim() {
            "right" => 0,
            "left" => 1,
            s => return Err(Error::Invalid(format!("hand box side `{s}` (right, left)"))),
        };
        let v: Vec<Json> = nums
            .split(',')
            .map(|x| {
                x.trim().parse::<f64>().map(Json::from).map_err(|_| {
                    Error::Invalid(format!("hand box `{part}`: `{x}` is not a number"))
                })
            })
            .collect::<Result<_>>()?;
        out[i] = parse_box(&Json::Array(v), &format!("{side} hand box"))?;
    }
    Ok(out)
}

/// Intrinsics from `fx,fy,cx,cy`, or JSON text: `{"fx":…, "fy":…, "cx":…, "cy":…}`, a 3 × 3
/// matrix `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`, or `{"K": <that matrix>}`.
pub fn parse_intrinsics(text: &str, source: &str) -> Result<Intrinsics> {
    let bad = |m: String| Error::Invalid(format!("{source}: {m}"));
    let k = if let Ok(j) = serde_json::from_str::<Json>(text) {
        let num = |v: Option<&Json>, n: &str| {
            v.and_then(Json::as_f64)
                .map(|x| x as f32)
                .ok_or_else(|| bad(format!("`{n}` missing or not a number")))
        };
        let m = j.get("K").unwrap_or(&j);
        if let Some(rows) = m.as_array() {
            let r: Vec<&Vec<Json>> = rows.iter().filter_map(Json::as_array).collect();
            if r.len() != 3 || r.iter().any(|x| x.len() != 3) {
                return Err(bad("K must be a 3 × 3 matrix".into()));
            }
            let e = |i: usize, k: usize| num(r[i].get(k), &format!("K[{i}][{k}]"));
            let (s, z) = (e(0, 1)?, [e(1, 0)?, e(2, 0)?, e(2, 1)?]);
            if s != 0.0 || z.iter().any(|&v| v != 0.0) || e(2, 2)? != 1.0 {
                return Err(bad(
                    "K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)".into(),
                ));
            }
            Intrinsics {
                fx: e(0, 0)?,
                fy: e(1, 1)?,
                cx: e(0, 2)?,
                cy: e(1, 2)?,
            }
        } else {
            Intrinsics {
                fx: num(j.get("fx"), "fx")?,
                fy: num(j.get("fy"), "fy")?,
                cx: num(j.get("cx"), "cx")?,
                cy: num(j.get("cy"), "cy")?,
            }
        }
    } else {
        let v: Vec<f32> = text
            .split(',')
            .map(|x| x.trim().parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| bad(format!("`{text}` is neither fx,fy,cx,cy nor JSON")))?;
        if v.len() != 4 {
            return Err(bad(format!("{} numbers, expected fx,fy,cx,cy", v.len())));
        }
        Intrinsics {
            fx: v[0],
            fy: v[1],
            cx: v[2],
            cy: v[3],
        }
    };
    k.check(source)?;
    Ok(k)
}

/// A sequence run: one plan of `batch` frames, reused for every batch (a short last batch is
/// padded with its last frame, whose extra outputs are dropped).
pub struct SequenceRunner {
    plan: InferencePlan,
}

impl SequenceRunner {
    /// Compiles the plan for `spec` (its batch is the batch size).
    pub fn new(gpu: &Gpu, model: &Hopformer, spec: &PlanSpec) -> Result<SequenceRunner> {
        Ok(SequenceRunner {
            plan: model.plan_with(gpu, spec)?,
        })
    }

    /// The compiled plan.
    pub fn plan(&self) -> &InferencePlan {
        &self.plan
    }

    /// Runs `frames` (at most the batch) and returns their predictions.
    pub fn run(&self, gpu: &Gpu, frames: &[Frame]) -> Result<Vec<FramePrediction>> {
        let b = self.plan.spec.batch;
        let last = frames
            .last()
            .ok_or_else(|| Error::Invalid("no frames to run".into()))?;
        if frames.len() > b {
            return Err(Error::Invalid(format!(
                "{} frames for a batch of {b}",
                frames.len()
            )));
        }
        let mut padded = frames.to_vec();
        padded.resize(b, *last);
        self.plan.set_frames(gpu, &padded)?;
        self.plan.plan.run(gpu)?;
        self.plan.check_finite(gpu)?;
        self.plan.read_frames(gpu, frames.len())
    }
}

/// The class most frames predict (ties: the lower index).
pub fn majority_class(preds: &[FramePrediction]) -> usize {
    let n = preds.first().map_or(0, |p| p.class_probs.len());
    let mut votes = vec![0usize; n.max(1)];
    for p in preds {
        if let Some(v) = votes.get_mut(p.class()) {
            *v += 1;
        }
    }
    let best = votes.iter().copied().max().unwrap_or(0);
    votes.iter().position(|&v| v == best).unwrap_or(0)
}

/// The sequence as an `examples/eval` prediction: both hands' vertices and keypoints, the
/// object posed with the template of `class` in every frame (its vertex order is the
/// template's), the articulation, and each frame's own predicted class.
pub fn to_prediction(preds: &[FramePrediction], class: usize) -> Result<Prediction> {
    let t = preds.len();
    let flat = |f: &dyn Fn(&FramePrediction) -> &Vec<f32>| -> Vec<f32> {
        preds.iter().flat_map(|p| f(p).iter().copied()).collect()
    };
    let hand = |i: usize, name: &str| -> Result<HandFrames> {
        Ok(HandFrames {
            verts: Frames::from_flat(
                &format!("{name} vertices"),
                t,
                778,
                &flat(&|p| &p.hands[i].vertices),
            )?,
            joints: Frames::from_flat(
                &format!("{name} keypoints"),
                t,
                21,
                &flat(&|p| &p.hands[i].keypoints),
            )?,
        })
    };
    let first = preds
        .first()
        .ok_or_else(|| Error::Invalid("an empty sequence".into()))?;
    let v = first
        .object_vertices
        .get(class)
        .ok_or_else(|| Error::Invalid(format!("class {class} is not one of the model's")))?
        .len()
        / 3;
    let obj: Vec<f32> = preds
        .iter()
        .flat_map(|p| p.object_vertices[class].iter().copied())
        .collect();
    Ok(Prediction {
        right: hand(0, "right hand")?,
        left: hand(1, "left hand")?,
        object: Frames::from_flat("object vertices", t, v, &obj)?,
        radian: Some(preds.iter().map(|p| p.articulation).collect()),
        class: Some(preds.iter().map(|p| p.class() as i64).collect()),
    })
}

/// The protocol a sequence runs under: HOPformer's with the camera, or the shared crop.
pub fn protocol_for(
    hand_boxes: bool,
    intrinsics: Option<Intrinsics>,
    hand_box_scale: f32,
    crop: (f32, f32, f32),
) -> Protocol {
    if hand_boxes || intrinsics.is_some() {
        Protocol::Hopformer {
            intrinsics,
            hand_box_scale,
        }
    } else {
        Protocol::SharedCrop { crop }
    }
}
