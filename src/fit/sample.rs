//! The EC-fit sample format: one directory per sample holding `sample.json` and the files it
//! names (paths relative to the directory).
//!
//! ```json
//! {
//!   "image": "frame.jpg",
//!   "camera": {"fx": 500, "fy": 500, "cx": 228, "cy": 128, "width": 456, "height": 256},
//!   "masks": {"hand": "hand_mask.png", "object": "object_mask.png",
//!             "occlusion": "occlusion_mask.png"},
//!   "hand": {"side": "right",
//!            "mano": {"global_orient": [3], "hand_pose": [45], "betas": [10],
//!                     "transl": [3], "flat_hand_mean": true}},
//!   "object": {"category": "mug", "degrees_of_scale": "scale.json"},
//!   "contacts": [{"hand_vertex": 1204, "face": 77, "bary": [0.2, 0.3]}],
//!   "pose_priors": [[1, 0, 0, 0, 1, 0, 0, 0, 1]]
//! }
//! ```
//!
//! * `camera`: OpenCV pinhole intrinsics in pixels of an image `width` × `height`. Masks may be
//!   stored at another resolution of the same aspect ratio (EPIC masks are 854×480 for
//!   456×256 frames): the intrinsics are scaled to the masks.
//! * `masks`: PNGs (any channel layout; a pixel is set when its luma is ≥ 128), all the same
//!   size; `occlusion` is optional (pixels excluded from the object's mask loss).
//! * `hand`: MANO axis-angle parameters (e.g. WiLoR's, converted), or `"mesh": "hand.obj"` /
//!   `.ply` — a posed 778-vertex hand in the camera frame, with its own faces — or both: the
//!   mesh for stages 1 and 2, the parameters (the ones the mesh was made from) for stage 3,
//!   as published EC-fit uses WiLoR's outputs. A mesh alone skips stage 3 (it optimises MANO
//!   parameters). Published EC-fit's own folder layout is read by [`super::ecfit`].
//! * `object`: a `category` and either `degrees_of_scale` (a JSON file, see
//!   `object::scale`) applied to the procedural template, `template` (an OBJ in metres,
//!   object frame), or neither (the procedural template as is).
//! * `contacts`: bijective pairs — a vertex of the 3106-vertex dense hand and an object surface
//!   point, face index and barycentrics (b0, b1, 1 − b0 − b1) on that face's corners.
//! * `pose_priors`: optional category pose priors, row-major rotation matrices (object → camera).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, Result};
use crate::hand::dense::NUM_DENSE_VERTS;
use crate::hand::model::NUM_VERTS;
use crate::hand::Side;
use crate::object::scale::{scale_to, DegreesOfScale};
use crate::object::{Category, Template};

/// Pinhole intrinsics (pixels) of an image `width` × `height`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, serde::Serialize)]
pub struct Camera {
    /// Focal length along x, pixels.
    pub fx: f32,
    /// Focal length along y, pixels.
    pub fy: f32,
    /// Principal point x, pixels.
    pub cx: f32,
    /// Principal point y, pixels.
    pub cy: f32,
    /// Image width in pixels the intrinsics refer to.
    pub width: usize,
    /// Image height in pixels the intrinsics refer to.
    pub height: usize,
}

impl Camera {
    /// The same camera for an image of `width` × `height` (the aspect ratio must agree to 1 %).
    pub fn resized(&self, width: usize, height: usize) -> Result<Camera> {
        let (sx, sy) = (
            width as f32 / self.width as f32,
            height as f32 / self.height as f32,
        );
        if (sx / sy - 1.0).abs() > 0.01 {
            return Err(Error::Invalid(format!(
                "masks are {width}×{height} but camera.width/height are {}×{}: not the same aspect ratio",
                self.width, self.height
            )));
        }
        Ok(Camera {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            width,
            height,
        })
    }
}

/// A binary mask, row-major [height × width], 0 or 1.
#[derive(Clone, Debug, PartialEq)]
pub struct Mask {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixels [height × width], row-major, 0 or 1.
    pub data: Vec<f32>,
}

impl Mask {
    /// An empty mask.
    pub fn zeros(width: usize, height: usize) -> Mask {
        Mask {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// Reads a PNG (luma ≥ 128 is set; any channel layout, the format recognised from the
    /// content). Errors name the file: unreadable, not a picture, corrupt, or too large
    /// (see [`crate::io::image::load_image`]).
    pub fn load(path: &Path) -> Result<Mask> {
        let img = crate::io::image::load_image(path)?.to_luma8();
        let (w, h) = img.dimensions();
        Ok(Mask {
            width: w as usize,
            height: h as usize,
            data: img.pixels().map(|p| (p.0[0] >= 128) as u8 as f32).collect(),
        })
    }

    /// Writes a PNG (0 / 255).
    pub fn save(&self, path: &Path) -> Result<()> {
        let img = image::GrayImage::from_fn(self.width as u32, self.height as u32, |x, y| {
            image::Luma([if self.data[y as usize * self.width + x as usize] > 0.5 {
                255
            } else {
                0
            }])
        });
        img.save(path)
            .map_err(|e| Error::format(path.display().to_string(), format!("writing PNG: {e}")))
    }

    /// Number of set pixels.
    pub fn area(&self) -> usize {
        self.data.iter().filter(|&&v| v > 0.5).count()
    }
}

/// MANO parameters of the hand initialisation (axis-angle, radians; metres).
#[derive(Clone, Debug, PartialEq, Deserialize, serde::Serialize)]
pub struct ManoParams {
    /// Global orientation \[3\], axis-angle (radians).
    pub global_orient: Vec<f32>,
    /// Hand pose \[45\], axis-angle (radians) per joint, MANO joint order without the wrist.
    pub hand_pose: Vec<f32>,
    #[serde(default = "zero_betas")]
    /// Shape coefficients β \[10\] (default zeros).
    pub betas: Vec<f32>,
    /// Translation \[3\], camera frame, metres.
    pub transl: Vec<f32>,
    #[serde(default = "yes")]
    /// Whether `hand_pose` is relative to a flat hand (`true`, the default) or to MANO's mean pose.
    pub flat_hand_mean: bool,
}

fn zero_betas() -> Vec<f32> {
    vec![0.0; 10]
}
fn yes() -> bool {
    true
}

/// How the hand is initialised.
#[derive(Clone, Debug, PartialEq)]
pub enum HandInit {
    /// MANO parameters.
    Mano(ManoParams),
    /// A posed 778-vertex hand, with its own faces.
    Mesh(HandMesh),
}

/// A hand given as a posed mesh (e.g. WiLoR's `{side}_hand_posed_mesh.ply`).
#[derive(Clone, Debug, PartialEq)]
pub struct HandMesh {
    /// Vertices [778 × 3], camera frame, metres.
    pub vertices: Vec<f32>,
    /// The file's own triangles (empty when it has none); outputs draw the hand with them.
    pub faces: Vec<[u32; 3]>,
    /// The MANO parameters the mesh was made from (WiLoR's), when known: stage 3 starts from
    /// them, as published EC-fit's does, while stages 1 and 2 use the mesh itself.
    pub mano: Option<ManoParams>,
}

/// One bijective contact pair.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, serde::Serialize)]
pub struct Contact {
    /// Vertex of the 3106-vertex dense hand.
    pub hand_vertex: u32,
    /// Object face.
    pub face: u32,
    /// (b0, b1); the third corner's weight is 1 − b0 − b1.
    pub bary: [f32; 2],
}

/// A loaded, validated sample.
#[derive(Clone, Debug)]
pub struct Sample {
    /// The directory (or a synthetic sample's name).
    pub name: String,
    /// The RGB frame (for overlays).
    pub image: Option<image::RgbImage>,
    /// Intrinsics at the masks' resolution.
    pub camera: Camera,
    /// Hand mask.
    pub hand_mask: Mask,
    /// Object mask (never empty).
    pub object_mask: Mask,
    /// Occlusion mask: pixels excluded from the object's mask loss (zeros when not given).
    pub occlusion_mask: Mask,
    /// Which hand.
    pub side: Side,
    /// The hand initialisation.
    pub hand: HandInit,
    /// The object template, already scaled (object frame, metres).
    pub object: Template,
    /// Bijective hand–object contact pairs.
    pub contacts: Vec<Contact>,
    /// Category pose priors, row-major rotation matrices.
    pub pose_priors: Vec<[f32; 9]>,
    /// The dense-to-MANO vertex table of the contacts' `sparse` mode (published EC-fit's
    /// `sparse_dense_mapping.json`, this side's `dense2sparse`; 3106 MANO ids), when the user
    /// gives it; `None` uses the rule of [`crate::hand::dense::DenseHand::dense_to_sparse`].
    pub dense_to_sparse: Option<Vec<u32>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MasksJson {
    hand: PathBuf,
    object: PathBuf,
    #[serde(default)]
    occlusion: Option<PathBuf>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HandJson {
    side: String,
    #[serde(default)]
    mano: Option<ManoParams>,
    #[serde(default)]
    mesh: Option<PathBuf>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectJson {
    category: String,
    #[serde(default)]
    degrees_of_scale: Option<PathBuf>,
    #[serde(default)]
    template: Option<PathBuf>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SampleJson {
    image: PathBuf,
    camera: Camera,
    masks: MasksJson,
    hand: HandJson,
    object: ObjectJson,
    contacts: Vec<Contact>,
    #[serde(default)]
    pose_priors: Vec<Vec<f32>>,
}

fn field(path: &Path, what: String) -> Error {
    Error::format(path.display().to_string(), what)
}

impl Sample {
    /// Reads `dir/sample.json` and the files it names; every check names the field at fault.
    pub fn load(dir: impl AsRef<Path>) -> Result<Sample> {
        let dir = dir.as_ref();
        let json_path = dir.join("sample.json");
        let text = crate::io::read_text(&json_path, crate::io::MAX_JSON_FILE_BYTES)?;
        let j: SampleJson = serde_json::from_str(&text)
            .map_err(|e| field(&json_path, format!("sample JSON: {e}")))?;
        let bad = |what: String| field(&json_path, what);
        let cam = j.camera;
        for (n, v) in [("fx", cam.fx), ("fy", cam.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("camera.{n} = {v} must be a positive number")));
            }
        }
        if !(cam.cx.is_finite() && cam.cy.is_finite()) || cam.width == 0 || cam.height == 0 {
            return Err(bad(format!("camera has a bad centre or size: {cam:?}")));
        }
        let image = crate::io::image::load_rgb(dir.join(&j.image))?;
        if !super::plausible::same_aspect(
            image.width() as usize,
            image.height() as usize,
            cam.width,
            cam.height,
        ) {
            return Err(bad(format!(
                "image {} is {}×{}, but camera.width × camera.height is {}×{}: they must show the \
                 same view (aspect ratios within 1 %)",
                j.image.display(),
                image.width(),
                image.height(),
                cam.width,
                cam.height
            )));
        }
        let load_mask = |p: &Path| Mask::load(&dir.join(p));
        let hand_mask = load_mask(&j.masks.hand)?;
        let object_mask = load_mask(&j.masks.object)?;
        let occlusion_mask = match &j.masks.occlusion {
            Some(p) => load_mask(p)?,
            None => Mask::zeros(hand_mask.width, hand_mask.height),
        };
        for (name, m) in [
            ("masks.object", &object_mask),
            ("masks.occlusion", &occlusion_mask),
        ] {
            if (m.width, m.height) != (hand_mask.width, hand_mask.height) {
                return Err(bad(format!(
                    "{name} is {}×{} but masks.hand is {}×{}",
                    m.width, m.height, hand_mask.width, hand_mask.height
                )));
            }
        }
        if object_mask.area() == 0 {
            return Err(bad("masks.object is empty".into()));
        }
        let camera = cam
            .resized(hand_mask.width, hand_mask.height)
            .map_err(|e| bad(format!("masks: {e}")))?;
        let side = match j.hand.side.as_str() {
            "right" => Side::Right,
            "left" => Side::Left,
            s => {
                return Err(bad(format!(
                    "hand.side must be \"right\" or \"left\", not {s:?}"
                )))
            }
        };
        if let Some(m) = &j.hand.mano {
            check_mano(m).map_err(bad)?;
        }
        let hand = match (j.hand.mano, j.hand.mesh) {
            (Some(m), None) => HandInit::Mano(m),
            (mano, Some(p)) => {
                let mut mesh = load_hand_mesh(&dir.join(p))?;
                mesh.mano = mano;
                HandInit::Mesh(mesh)
            }
            (None, None) => return Err(bad("hand needs `mano`, `mesh`, or both".into())),
        };
        let category = Category::from_name(&j.object.category);
        let object = match (&j.object.template, &j.object.degrees_of_scale) {
            (Some(t), None) => crate::object::load::load_obj(dir.join(t), category)?,
            (None, Some(s)) => {
                let p = dir.join(s);
                let text = crate::io::read_text(&p, crate::io::MAX_JSON_FILE_BYTES)?;
                let dos = DegreesOfScale::from_json(&category, &text)
                    .map_err(|e| field(&p, format!("object.degrees_of_scale: {e}")))?;
                scale_to(&Template::procedural(&category)?, &dos)?
            }
            (None, None) => {
                Template::procedural(&category).map_err(|e| bad(format!("object.category: {e}")))?
            }
            (Some(_), Some(_)) => {
                return Err(bad(
                    "object takes `template` or `degrees_of_scale`, not both".into(),
                ))
            }
        };
        let pose_priors = j
            .pose_priors
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let m: [f32; 9] = r.as_slice().try_into().map_err(|_| {
                    bad(format!(
                        "pose_priors[{i}] has {} numbers, expected 9",
                        r.len()
                    ))
                })?;
                check_rotation(&m).map_err(|e| bad(format!("pose_priors[{i}]: {e}")))?;
                Ok(m)
            })
            .collect::<Result<Vec<_>>>()?;
        let s = Sample {
            name: dir.display().to_string(),
            image: Some(image),
            camera,
            hand_mask,
            object_mask,
            occlusion_mask,
            side,
            hand,
            object,
            contacts: j.contacts,
            pose_priors,
            dense_to_sparse: None,
        };
        s.validate().map_err(|e| bad(e.to_string()))?;
        Ok(s)
    }

    /// Checks the contacts against the meshes and the masks against each other.
    pub fn validate(&self) -> Result<()> {
        if self.contacts.is_empty() {
            return Err(Error::Invalid(
                "contacts is empty: EC-fit needs at least one pair".into(),
            ));
        }
        let nf = self.object.mesh.faces.len();
        for (i, c) in self.contacts.iter().enumerate() {
            if c.hand_vertex as usize >= NUM_DENSE_VERTS {
                return Err(Error::Invalid(format!(
                    "contacts[{i}].hand_vertex = {} is past the {NUM_DENSE_VERTS} dense-hand vertices",
                    c.hand_vertex
                )));
            }
            if c.face as usize >= nf {
                return Err(Error::Invalid(format!(
                    "contacts[{i}].face = {} is past the object's {nf} faces",
                    c.face
                )));
            }
            let b2 = 1.0 - c.bary[0] - c.bary[1];
            if c.bary
                .iter()
                .chain([&b2])
                .any(|b| !(b.is_finite() && (-1e-4..=1.0001).contains(b)))
            {
                return Err(Error::Invalid(format!(
                    "contacts[{i}].bary = {:?} is not inside the triangle (each of b0, b1, 1 − b0 − b1 in [0, 1])",
                    c.bary
                )));
            }
        }
        let (w, h) = (self.hand_mask.width, self.hand_mask.height);
        for (n, m) in [
            ("object", &self.object_mask),
            ("occlusion", &self.occlusion_mask),
        ] {
            if (m.width, m.height) != (w, h) || m.data.len() != w * h {
                return Err(Error::Invalid(format!(
                    "masks.{n} is not {w}×{h} like masks.hand"
                )));
            }
        }
        if let HandInit::Mesh(HandMesh { vertices: v, .. }) = &self.hand {
            if v.len() != NUM_VERTS * 3 {
                return Err(Error::Invalid(format!(
                    "hand.mesh has {} vertices, expected {NUM_VERTS}",
                    v.len() / 3
                )));
            }
        }
        super::plausible::check(self)
    }

    /// The faces to draw the hand with in outputs: a mesh hand's own (when its file has them),
    /// else `None` (use the MANO model's closed faces).
    pub fn hand_faces(&self) -> Option<&[[u32; 3]]> {
        match &self.hand {
            HandInit::Mesh(m) if !m.faces.is_empty() => Some(&m.faces),
            _ => None,
        }
    }

    /// What is suspicious but not wrong, for the caller to show: the object template's
    /// warnings (open, non-manifold or inward-wound surfaces, degenerate faces) and those of
    /// [`super::plausible::warnings`].
    pub fn warnings(&self) -> Vec<String> {
        let mut w: Vec<String> = self
            .object
            .warnings
            .iter()
            .map(|x| format!("object template: {x}"))
            .collect();
        w.extend(super::plausible::warnings(self));
        w
    }

    /// The template-frame positions [C × 3] of the object contact points.
    pub fn object_contact_points(&self) -> Vec<f32> {
        let v = &self.object.mesh.vertices;
        self.contacts
            .iter()
            .flat_map(|c| {
                let f = self.object.mesh.faces[c.face as usize];
                let w = [c.bary[0], c.bary[1], 1.0 - c.bary[0] - c.bary[1]];
                (0..3).map(move |k| (0..3).map(|i| w[i] * v[f[i] as usize][k]).sum::<f32>())
            })
            .collect()
    }
}

/// A row-major matrix that is a rotation: orthonormal rows (to 1e-3) and determinant +1.
pub(crate) fn check_rotation(m: &[f32; 9]) -> Result<()> {
    for r in 0..3 {
        for c in 0..3 {
            let d: f32 = (0..3).map(|k| m[r * 3 + k] * m[c * 3 + k]).sum();
            let want = if r == c { 1.0 } else { 0.0 };
            if (d - want).abs().is_nan() || (d - want).abs() >= 1e-3 {
                return Err(Error::Invalid(
                    "not a rotation matrix (rows not orthonormal)".into(),
                ));
            }
        }
    }
    let det = m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6])
        + m[2] * (m[3] * m[7] - m[4] * m[6]);
    if det < 0.0 {
        return Err(Error::Invalid(
            "a reflection (determinant −1), not a rotation".into(),
        ));
    }
    Ok(())
}

/// A posed 778-vertex hand from PLY (ASCII or binary, as WiLoR writes
/// `{side}_hand_posed_mesh.ply`) or OBJ, with the file's own faces (empty if it has none).
fn load_hand_mesh(path: &Path) -> Result<HandMesh> {
    let name = path.display().to_string();
    let bad = |m: String| Error::format(name.clone(), m);
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    let (vertices, faces) = if ext.eq_ignore_ascii_case("ply") {
        let m = crate::io::ply::parse(
            &name,
            &crate::io::read_file(path, crate::io::MAX_MESH_FILE_BYTES)?,
        )?;
        (m.vertices.concat(), m.faces)
    } else {
        let text = crate::io::read_text(path, crate::io::MAX_MESH_FILE_BYTES)?;
        let mut v = Vec::new();
        let mut f = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let at = || bad(format!("line {}: `{line}`", i + 1));
            if let Some(rest) = line.strip_prefix("v ") {
                let xyz: Vec<f32> = rest
                    .split_whitespace()
                    .take(3)
                    .map(|s| s.parse::<f32>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| at())?;
                if xyz.len() != 3 {
                    return Err(at());
                }
                v.extend(xyz);
            } else if let Some(rest) = line.strip_prefix("f ") {
                // `f a b c …`, each `index[/uv[/normal]]`, 1-based or negative (relative).
                let nv = (v.len() / 3) as i64;
                let ids: Vec<u32> = rest
                    .split_whitespace()
                    .map(|t| {
                        let k: i64 = t.split('/').next().unwrap_or("").parse().ok()?;
                        let k = if k < 0 { nv + k } else { k - 1 };
                        (0..nv).contains(&k).then_some(k as u32)
                    })
                    .collect::<Option<_>>()
                    .ok_or_else(at)?;
                if ids.len() < 3 {
                    return Err(at());
                }
                for j in 1..ids.len() - 1 {
                    f.push([ids[0], ids[j], ids[j + 1]]);
                }
            }
        }
        (v, f)
    };
    if vertices.len() != NUM_VERTS * 3 || vertices.iter().any(|x| !x.is_finite()) {
        return Err(bad(format!(
            "hand mesh has {} vertices (expected {NUM_VERTS}) or a non-finite coordinate",
            vertices.len() / 3
        )));
    }
    Ok(HandMesh {
        vertices,
        faces,
        mano: None,
    })
}

/// The lengths and finiteness of MANO parameters, naming the field at fault.
fn check_mano(m: &ManoParams) -> std::result::Result<(), String> {
    for (n, v, len) in [
        ("global_orient", &m.global_orient, 3),
        ("hand_pose", &m.hand_pose, 45),
        ("betas", &m.betas, 10),
        ("transl", &m.transl, 3),
    ] {
        if v.len() != len {
            return Err(format!(
                "hand.mano.{n} has {} numbers, expected {len}",
                v.len()
            ));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(format!("hand.mano.{n} holds a non-finite number"));
        }
    }
    Ok(())
}

impl Sample {
    /// Writes the sample in the on-disk format (`sample.json`, `image.png`, the masks); the
    /// object is saved as `object.obj` so that any template round-trips.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let img = match &self.image {
            Some(i) => i.clone(),
            None => image::RgbImage::new(self.camera.width as u32, self.camera.height as u32),
        };
        let p = dir.join("image.png");
        img.save(&p)
            .map_err(|e| Error::format(p.display().to_string(), format!("writing PNG: {e}")))?;
        self.hand_mask.save(&dir.join("hand_mask.png"))?;
        self.object_mask.save(&dir.join("object_mask.png"))?;
        self.occlusion_mask.save(&dir.join("occlusion_mask.png"))?;
        let verts: Vec<f32> = self.object.mesh.flat_vertices();
        crate::io::obj::write_obj(
            dir.join("object.obj"),
            "EC-fit sample object template (object frame, metres)",
            &verts,
            &self.object.mesh.faces,
        )?;
        let hand = match &self.hand {
            HandInit::Mano(m) => serde_json::json!({"side": side_name(self.side), "mano": m}),
            HandInit::Mesh(m) => {
                crate::io::obj::write_obj(
                    dir.join("hand.obj"),
                    "hand initialisation",
                    &m.vertices,
                    &m.faces,
                )?;
                match &m.mano {
                    Some(p) => serde_json::json!({"side": side_name(self.side), "mesh": "hand.obj",
                                                 "mano": p}),
                    None => serde_json::json!({"side": side_name(self.side), "mesh": "hand.obj"}),
                }
            }
        };
        let json = serde_json::json!({
            "image": "image.png",
            "camera": self.camera,
            "masks": {"hand": "hand_mask.png", "object": "object_mask.png",
                      "occlusion": "occlusion_mask.png"},
            "hand": hand,
            "object": {"category": self.object.category.name(), "template": "object.obj"},
            "contacts": self.contacts,
            "pose_priors": self.pose_priors.iter().map(|r| r.to_vec()).collect::<Vec<_>>(),
        });
        let p = dir.join("sample.json");
        let text = serde_json::to_string_pretty(&json)
            .map_err(|e| Error::format(p.display().to_string(), e.to_string()))?;
        std::fs::write(&p, text).map_err(|e| Error::io(&p, e))
    }
}

fn side_name(s: Side) -> &'static str {
    match s {
        Side::Right => "right",
        Side::Left => "left",
    }
}
