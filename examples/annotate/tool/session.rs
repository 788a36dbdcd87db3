//! One open sample: its files, the dense hand and object as surfaces, the painting, the
//! contact axes and the transferred patches, and writing the annotation files.
//!
//! A sample is a published EC-fit input folder (`src/fit/ecfit.rs`), read by this tool as far
//! as annotation needs it: `frame_*.{jpg,png}`, `{left,right}_hand_posed_mesh.ply` (778 MANO
//! vertices, camera frame, metres; the side is the folder name's) and `object.obj` (object
//! frame, metres). The tool writes `contact_vertices_bodyparts.json`,
//! `contact_vertices_sparse.json` and `corresponding_contacts.json` into the folder, where
//! `fit --ecfit` reads the last.
//!
//! Painting happens on the posed hand; transfers measure the patch on the **flat hand** of
//! `annotate::flat_pool` closest to the folder's WiLoR pose (`wilor_output.pkl`, the side's
//! hand pose; the same β), as the paper's pipeline does, so that finger spacing is that of a
//! flat hand and not of the grasp. The dense vertex ids are the same on both hands; the axis
//! shown on the posed hand is the flat hand's, its direction carried over by the start face's
//! edge coordinates. Without a WiLoR pose for the side the posed hand is measured itself (the
//! sample's `transfer_hand` says which).

use std::path::{Path, PathBuf};

use hopgpu::annotate::paint::Painting;
use hopgpu::annotate::regions::{BodyParts, HandRegions, Region, REGIONS};
use hopgpu::annotate::surface::{Surface, SurfacePoint};
use hopgpu::annotate::transfer::{self, HandAxis, Transferred};
use hopgpu::hand::dense::{DenseHand, NUM_DENSE_VERTS};
use hopgpu::hand::model::NUM_VERTS;
use hopgpu::hand::{ManoModel, Side};

/// The annotation files, in the order they are written.
pub const BODYPARTS: &str = "contact_vertices_bodyparts.json";
/// MANO-vertex image of the bodyparts file.
pub const SPARSE: &str = "contact_vertices_sparse.json";
/// PICO contacts for EC-fit.
pub const PICO: &str = "corresponding_contacts.json";

/// An open sample.
pub struct Session {
    /// The folder.
    pub dir: PathBuf,
    /// Which hand (from the folder name).
    pub side: Side,
    /// The category's name (from the folder name; `unknown` when it has none).
    pub category: String,
    /// The frame's bytes and MIME type.
    pub image: (Vec<u8>, &'static str),
    /// The dense posed hand, camera frame, metres.
    pub hand: Surface,
    /// Region of every dense vertex.
    pub regions: HandRegions,
    /// Dense → MANO vertex (for the sparse file).
    pub dense_to_sparse: Vec<u32>,
    /// The object, object frame, metres.
    pub object: Surface,
    /// The painted dense vertices.
    pub painting: Painting,
    /// Per region ([`REGIONS`] order), the last transfer.
    pub transfers: [Option<Transferred>; 3],
    /// The dense hand transfers measure patches on (see the module documentation), its own
    /// frame, metres.
    pub measure: Surface,
    /// That hand's wrist joint, its frame.
    pub measure_wrist: [f64; 3],
    /// What `measure` is, in words (for the page and the README's users).
    pub transfer_hand: String,
}

/// The flat pool hand closest to the folder's WiLoR pose for `side`, as (dense surface, wrist,
/// description); `None` when the folder has no `wilor_output.pkl` or no hand of that side.
fn flat_hand(
    dir: &Path,
    model: &ManoModel,
    dense: &DenseHand,
    side: Side,
) -> Result<Option<(Surface, [f64; 3], String)>, String> {
    let pkl = dir.join("wilor_output.pkl");
    if !pkl.is_file() {
        return Ok(None);
    }
    let wilor = hopgpu::fit::wilor_output::WilorOutput::load(&pkl).map_err(|e| e.to_string())?;
    let Some(hand) = wilor.side(side) else {
        return Ok(None);
    };
    let params = hand.mano_params(side);
    let (index, distance) = hopgpu::annotate::flat_pool::closest_flat_hand(&params.hand_pose, side)
        .map_err(|e| format!("{}: {e}", pkl.display()))?;
    let entry = &hopgpu::annotate::flat_pool::flat_pool(side)[index];
    let o = hopgpu::hand::forward_cpu(
        model,
        hopgpu::hand::HandPose::AxisAngle,
        true,
        &params.betas,
        &[0.0; 3],
        &entry.theta,
        [0.0; 3],
    );
    let verts: Vec<f32> = o.vertices.iter().map(|&v| v as f32).collect();
    let dense_pos = dense.pose(&verts).map_err(|e| e.to_string())?;
    let surface =
        Surface::new("flat pool hand", &dense_pos, &dense.faces).map_err(|e| e.to_string())?;
    let wrist = [o.joints[0], o.joints[1], o.joints[2]];
    let what = format!(
        "flat pool hand {index} (finger spread level {}, thumb {}; {:.3} rad from WiLoR's pose)",
        entry.finger_level, entry.thumb_level, distance
    );
    Ok(Some((surface, wrist, what)))
}

/// `d` (a tangent of face `f` of `from`) carried to face `f` of `to`: the same coefficients
/// on the face's two edges from its first corner, normalised.
fn carry_direction(from: &Surface, to: &Surface, f: u32, d: [f64; 3]) -> [f64; 3] {
    let edges = |s: &Surface| {
        let [a, b, c] = s.faces[f as usize].map(|v| s.vertices[v as usize]);
        let e = |p: [f64; 3]| [p[0] - a[0], p[1] - a[1], p[2] - a[2]];
        (e(b), e(c))
    };
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let (u, v) = edges(from);
    // Least squares d ≈ α u + β v.
    let (uu, uv, vv) = (dot(u, u), dot(u, v), dot(v, v));
    let (du, dv) = (dot(d, u), dot(d, v));
    let det = uu * vv - uv * uv;
    if det.abs() < 1e-30 {
        return d;
    }
    let (alpha, beta) = ((du * vv - dv * uv) / det, (dv * uu - du * uv) / det);
    let (u2, v2) = edges(to);
    let m: [f64; 3] = std::array::from_fn(|k| alpha * u2[k] + beta * v2[k]);
    let n = dot(m, m).sqrt();
    if n < 1e-30 {
        d
    } else {
        m.map(|x| x / n)
    }
}

fn region_index(r: Region) -> usize {
    REGIONS.iter().position(|&x| x == r).unwrap_or(0)
}

/// The frame of `dir`: its one `frame_*` picture, else its one picture.
fn find_frame(dir: &Path) -> Result<PathBuf, String> {
    let entries = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut pictures = Vec::new();
    for e in entries.flatten() {
        let p = e.path();
        let ext = p
            .extension()
            .and_then(|x| x.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        if matches!(ext.as_str(), "jpg" | "jpeg" | "png") {
            pictures.push(p);
        }
    }
    pictures.sort();
    let frames: Vec<&PathBuf> = pictures
        .iter()
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("frame_"))
        })
        .collect();
    match frames.first() {
        Some(f) => Ok((*f).clone()),
        None => Err(format!(
            "{}: missing the frame (frame_*.jpg or .png)",
            dir.display()
        )),
    }
}

impl Session {
    /// Opens `dir` with the hand model `model` (whose side must be the folder's). Errors name
    /// the file at fault.
    pub fn open(dir: &Path, model: &ManoModel) -> Result<Session, String> {
        let name = dir
            .file_name()
            .and_then(|n| n.to_str())
            .ok_or_else(|| format!("{}: not a folder name", dir.display()))?;
        if !dir.is_dir() {
            return Err(format!("{}: not a folder", dir.display()));
        }
        let (side, category) = hopgpu::fit::ecfit::side_and_category(name);
        if side != model.side {
            return Err(format!(
                "{}: the folder's hand is {side:?}, the model's {:?}",
                dir.display(),
                model.side
            ));
        }
        let side_name = if side == Side::Left { "left" } else { "right" };
        let frame = find_frame(dir)?;
        let bytes = hopgpu::io::read_file(&frame, hopgpu::io::MAX_IMAGE_FILE_BYTES)
            .map_err(|e| e.to_string())?;
        // Decoded once here so that a broken picture is named now, not in the browser.
        hopgpu::io::image::load_rgb(&frame).map_err(|e| e.to_string())?;
        let mime = if frame.extension().and_then(|x| x.to_str()) == Some("png") {
            "image/png"
        } else {
            "image/jpeg"
        };
        let ply = dir.join(format!("{side_name}_hand_posed_mesh.ply"));
        if !ply.is_file() {
            return Err(format!(
                "{}: missing {side_name}_hand_posed_mesh.ply (the posed hand)",
                dir.display()
            ));
        }
        let mesh = hopgpu::io::ply::load(&ply).map_err(|e| e.to_string())?;
        if mesh.vertices.len() != NUM_VERTS {
            return Err(format!(
                "{}: {} vertices; a MANO hand has {NUM_VERTS}",
                ply.display(),
                mesh.vertices.len()
            ));
        }
        let posed: Vec<f32> = mesh.vertices.concat();
        let dense = DenseHand::new(model).map_err(|e| e.to_string())?;
        let dense_pos = dense.pose(&posed).map_err(|e| e.to_string())?;
        let hand = Surface::new("dense hand", &dense_pos, &dense.faces)
            .map_err(|e| format!("{}: {e}", ply.display()))?;
        let regions =
            HandRegions::from_weights(&model.weights, &dense).map_err(|e| e.to_string())?;
        let mut wrist = [0.0f64; 3];
        for (i, p) in posed.chunks_exact(3).enumerate() {
            for k in 0..3 {
                wrist[k] += model.j_regressor[i] as f64 * p[k] as f64;
            }
        }
        let obj = dir.join("object.obj");
        if !obj.is_file() {
            return Err(format!(
                "{}: missing object.obj (the object mesh)",
                dir.display()
            ));
        }
        let cat = category.unwrap_or_else(|| hopgpu::object::Category::from_name("unknown"));
        let template =
            hopgpu::object::load::load_obj(&obj, cat.clone()).map_err(|e| e.to_string())?;
        let object = Surface::new(
            "object",
            &template.mesh.flat_vertices(),
            &template.mesh.faces,
        )
        .map_err(|e| format!("{}: {e}", obj.display()))?;
        let (measure, measure_wrist, transfer_hand) = match flat_hand(dir, model, &dense, side)? {
            Some(f) => f,
            None => (
                hand.clone(),
                wrist,
                "the posed hand (no WiLoR pose for this side in wilor_output.pkl)".to_string(),
            ),
        };
        let painting = match dir.join(BODYPARTS) {
            p if p.is_file() => {
                let parts = BodyParts::load(&p, NUM_DENSE_VERTS).map_err(|e| e.to_string())?;
                Painting::from_bodyparts(NUM_DENSE_VERTS, &parts).map_err(|e| e.to_string())?
            }
            _ => Painting::new(NUM_DENSE_VERTS),
        };
        Ok(Session {
            dir: dir.to_path_buf(),
            side,
            category: cat.name().to_string(),
            image: (bytes, mime),
            hand,
            regions,
            dense_to_sparse: dense.dense_to_sparse,
            object,
            painting,
            transfers: [None, None, None],
            measure,
            measure_wrist,
            transfer_hand,
        })
    }

    /// The painted vertices of `region`.
    pub fn patch(&self, region: Region) -> Result<Vec<u32>, String> {
        let p = self
            .painting
            .selection(&self.regions, region)
            .map_err(|e| e.to_string())?;
        if p.is_empty() {
            return Err(format!("nothing is painted on the {}", region.name()));
        }
        Ok(p)
    }

    /// The contact axis of `region`'s painted patch on the measured hand (what transfers use).
    fn measured_axis(&self, region: Region) -> Result<HandAxis, String> {
        let patch = self.patch(region)?;
        HandAxis::of_patch(&self.measure, &patch, self.measure_wrist).map_err(|e| e.to_string())
    }

    /// The contact axis of `region`'s painted patch as shown on the posed hand: the measured
    /// axis' start (the same face and barycentrics) and its direction carried to that face.
    pub fn axis(&self, region: Region) -> Result<HandAxis, String> {
        let a = self.measured_axis(region)?;
        let direction = carry_direction(&self.measure, &self.hand, a.start.face, a.direction);
        Ok(HandAxis { direction, ..a })
    }

    /// Transfers `region`'s patch onto the object from `start` toward `toward` (object
    /// points) and keeps the result.
    pub fn transfer(
        &mut self,
        region: Region,
        start: &SurfacePoint,
        toward: &SurfacePoint,
    ) -> Result<&Transferred, String> {
        let patch = self.patch(region)?;
        let axis = self.measured_axis(region)?;
        let t = transfer::transfer(
            &self.measure,
            region,
            &patch,
            &axis,
            &self.object,
            start,
            self.object.position(toward),
        )
        .map_err(|e| e.to_string())?;
        let i = region_index(region);
        self.transfers[i] = Some(t);
        self.transfers[i]
            .as_ref()
            .ok_or_else(|| "transfer lost".to_string())
    }

    /// Drops transfers whose region's painting changed since (their hand vertices differ).
    pub fn drop_stale_transfers(&mut self) {
        for (i, &r) in REGIONS.iter().enumerate() {
            let now = self
                .painting
                .selection(&self.regions, r)
                .unwrap_or_default();
            let stale = self.transfers[i]
                .as_ref()
                .is_some_and(|t| t.pairs.iter().map(|p| p.0).collect::<Vec<_>>() != now);
            if stale {
                self.transfers[i] = None;
            }
        }
    }

    /// Writes the three files; returns their paths. The bodyparts and sparse files hold the
    /// whole painting; the PICO file the regions transferred so far (at least one, and each
    /// region painted must be transferred, so that the files agree).
    pub fn save(&self) -> Result<Vec<PathBuf>, String> {
        let parts = self
            .painting
            .to_bodyparts(&self.regions)
            .map_err(|e| e.to_string())?;
        let mut done = Vec::new();
        for (i, &r) in REGIONS.iter().enumerate() {
            match (&self.transfers[i], parts.get(r).is_empty()) {
                (Some(t), false) => done.push(t.clone()),
                (None, false) => {
                    return Err(format!(
                        "the {} are painted but not transferred: click the axis start and \
                         direction on the object first",
                        r.name()
                    ))
                }
                _ => {}
            }
        }
        if done.is_empty() {
            return Err("nothing to save: paint a region and transfer it first".into());
        }
        let sparse = parts
            .to_sparse(&self.dense_to_sparse)
            .map_err(|e| e.to_string())?;
        let paths = [BODYPARTS, SPARSE, PICO].map(|f| self.dir.join(f));
        parts.write(&paths[0]).map_err(|e| e.to_string())?;
        sparse.write(&paths[1]).map_err(|e| e.to_string())?;
        transfer::write_pico(&paths[2], &done).map_err(|e| e.to_string())?;
        Ok(paths.to_vec())
    }
}
