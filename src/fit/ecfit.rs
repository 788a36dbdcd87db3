//! Published EC-fit's input folder, read as EC-fit reads it (`src/dataset/hand_dataset.py` and
//! `src/utils/load_utils.py` of `ZJHTerry18/ec-fit`), into a [`Sample`].
//!
//! ```text
//! P01_01_70386_70723_left_saucepan/
//!   frame_*.jpg                    the RGB frame (456×256 for EPIC; only for pictures)
//!   {left,right}_hand_posed_mesh.ply   WiLoR's posed hand (the side is the folder name's)
//!   wilor_output.pkl               WiLoR's per-side arrays: camera and MANO parameters
//!   hand_mask.png, object_mask.png VISOR masks (any size; 854×480 for EPIC)
//!   occ_obj_mask.png               optional: pixels that hide the object
//!   object.obj                     the object mesh (metres, object frame)
//!   corresponding_contacts.json    PICO contacts (see [`super::pico`])
//! ```
//!
//! * **Side and category** come from the folder's name, as EC-fit takes them: left when the
//!   name contains `left`, else right; the category is the sixth `_`-separated field (after a
//!   trailing `.mp4`, which EPIC-Contact's clip folders carry, is removed — EC-fit cuts the
//!   last four characters whatever they are, which on a folder without `.mp4` such as its own
//!   examples' yields `sauc` for `saucepan`; here the category is the name's).
//! * **Camera**: f = `focal_length` for both axes, principal point = `img_size` itself (not
//!   half of it), and an image of 2 × `img_size` pixels: EC-fit renders 912×512 for a 456×256
//!   frame, with the principal point at its centre. The masks are brought to that size.
//! * **Masks** stay soft, as EC-fit's are: the first channel of the file in OpenCV's BGR
//!   order (blue), divided by 255, resized bilinearly as `cv2.resize` does
//!   ([`resize_linear`]). The hand mask is first resized to `img_size`, then kept only inside
//!   WiLoR's box (centre ± `box_size`/4, truncated to whole pixels as EC-fit's `int()` does),
//!   then resized to the render size.
//! * **Hand**: the PLY mesh with its own faces for stages 1 and 2; the MANO parameters of
//!   `wilor_output.pkl` (global orientation = rotvec(`rot`), y and z negated for a left hand;
//!   `hand_params_original`; `betas`; translation `pred_cam_t`; flat hand mean) for stage 3.
//! * **Contacts**: `corresponding_contacts.json`, with EC-fit's pairing (dropped regions are
//!   returned as warnings).

use std::path::{Path, PathBuf};

use super::sample::{Camera, HandInit, HandMesh, Mask, Sample};
use super::wilor_output::WilorOutput;
use crate::error::{Error, Result};
use crate::hand::Side;
use crate::object::Category;

/// What a folder holds besides the [`Sample`]: notes for the user.
#[derive(Clone, Debug)]
pub struct EcfitFolder {
    /// The sample, ready for [`super::fit`].
    pub sample: Sample,
    /// Contacts dropped or paired across regions, missing optional files, and the like.
    pub warnings: Vec<String>,
}

/// Side and category from an EC-fit folder name (`P01_01_70386_70723_left_saucepan`, or an
/// EPIC-Contact clip name ending in `.mp4`). The category is `None` when the name has fewer
/// than six `_`-separated fields.
pub fn side_and_category(name: &str) -> (Side, Option<Category>) {
    let side = if name.contains("left") {
        Side::Left
    } else {
        Side::Right
    };
    let stem = name.strip_suffix(".mp4").unwrap_or(name);
    let category = stem.split('_').nth(5).map(Category::from_name);
    (side, category)
}

/// Bilinear resampling of a row-major [sh × sw] image to [dh × dw] with `cv2.resize`'s
/// `INTER_LINEAR` rule: destination pixel x samples source x' = (x + ½)·sw/dw − ½; below 0 it
/// takes column 0, at or past the last column the last column (no weight on a neighbour).
pub fn resize_linear(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<f32> {
    let taps = |d: usize, s: usize| -> Vec<(usize, f64)> {
        let scale = s as f64 / d as f64;
        (0..d)
            .map(|x| {
                let f = (x as f64 + 0.5) * scale - 0.5;
                let mut i = f.floor();
                let mut t = f - i;
                if i < 0.0 {
                    i = 0.0;
                    t = 0.0;
                }
                if i >= (s - 1) as f64 {
                    i = (s - 1) as f64;
                    t = 0.0;
                }
                (i as usize, t)
            })
            .collect()
    };
    let (tx, ty) = (taps(dw, sw), taps(dh, sh));
    let at = |x: usize, y: usize| src[y * sw + x.min(sw - 1)] as f64;
    let mut out = vec![0.0f32; dw * dh];
    for (y, &(y0, fy)) in ty.iter().enumerate() {
        let y1 = (y0 + 1).min(sh - 1);
        for (x, &(x0, fx)) in tx.iter().enumerate() {
            let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
            let bottom = at(x0, y1) * (1.0 - fx) + at(x0 + 1, y1) * fx;
            out[y * dw + x] = (top * (1.0 - fy) + bottom * fy) as f32;
        }
    }
    out
}

/// A mask file as EC-fit reads it: the blue channel (OpenCV's first) / 255, soft.
pub fn load_soft_mask(path: &Path) -> Result<Mask> {
    let img = crate::io::image::load_image(path)?.to_rgb8();
    let (w, h) = img.dimensions();
    Ok(Mask {
        width: w as usize,
        height: h as usize,
        data: img.pixels().map(|p| p.0[2] as f32 / 255.0).collect(),
    })
}

fn resized(m: &Mask, w: usize, h: usize) -> Mask {
    Mask {
        width: w,
        height: h,
        data: resize_linear(&m.data, m.width, m.height, w, h),
    }
}

/// EC-fit's hand mask: resized to `img_size`, zero outside WiLoR's box (centre ±
/// `box_size`/4, whole pixels by truncation), resized to `render` (w, h).
pub fn crop_hand_mask(
    m: &Mask,
    img_size: [usize; 2],
    box_center: [f32; 2],
    box_size: f32,
    render: [usize; 2],
) -> Mask {
    let small = resized(m, img_size[0], img_size[1]);
    let half = box_size as f64 * 0.5 * 0.5;
    // Python's int() truncates toward zero; max/min as EC-fit applies them.
    let lo = |c: f32| ((c as f64 - half).trunc() as i64).max(0) as usize;
    let hi = |c: f32, n: usize| ((c as f64 + half).trunc() as i64).clamp(0, n as i64) as usize;
    let (x0, y0) = (lo(box_center[0]), lo(box_center[1]));
    let (x1, y1) = (
        hi(box_center[0], small.width),
        hi(box_center[1], small.height),
    );
    let mut kept = Mask::zeros(small.width, small.height);
    for y in y0..y1.max(y0) {
        for x in x0..x1.max(x0) {
            let i = y * small.width + x;
            kept.data[i] = small.data[i];
        }
    }
    resized(&kept, render[0], render[1])
}

/// The frame: the folder's one `frame_*` JPEG or PNG (else its only JPEG).
fn find_frame(dir: &Path) -> Result<PathBuf> {
    let mut frames = Vec::new();
    let mut jpegs = Vec::new();
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for e in entries {
        let p = e.map_err(|e| Error::io(dir, e))?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let ext = p
            .extension()
            .and_then(|x| x.to_str())
            .unwrap_or("")
            .to_ascii_lowercase();
        let picture = matches!(ext.as_str(), "jpg" | "jpeg" | "png");
        if picture && name.starts_with("frame") {
            frames.push(p.clone());
        }
        if matches!(ext.as_str(), "jpg" | "jpeg") {
            jpegs.push(p);
        }
    }
    frames.sort();
    jpegs.sort();
    match (frames.len(), jpegs.len()) {
        (1, _) => Ok(frames.remove(0)),
        (0, 1) => Ok(jpegs.remove(0)),
        (0, _) => Err(Error::Invalid(format!(
            "{}: no frame (a `frame_*.jpg`) in the EC-fit folder",
            dir.display()
        ))),
        (n, _) => Err(Error::Invalid(format!(
            "{}: {n} `frame_*` pictures; an EC-fit folder holds one frame",
            dir.display()
        ))),
    }
}

fn required(dir: &Path, name: &str, what: &str) -> Result<PathBuf> {
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(Error::Invalid(format!(
            "{}: missing {name} ({what})",
            dir.display()
        )))
    }
}

/// Reads an EC-fit input folder (module docs). `category` overrides the folder name's.
pub fn load(dir: impl AsRef<Path>, category: Option<Category>) -> Result<EcfitFolder> {
    let dir = dir.as_ref();
    let name = dir
        .file_name()
        .and_then(|n| n.to_str())
        .ok_or_else(|| Error::Invalid(format!("{}: not a folder name", dir.display())))?;
    let (side, from_name) = side_and_category(name);
    let category = category.or(from_name).ok_or_else(|| {
        Error::Invalid(format!(
            "{}: the folder name has no category (EC-fit takes the sixth `_` field, as in \
             P01_01_70386_70723_left_saucepan); give one with --category",
            dir.display()
        ))
    })?;
    let side_name = match side {
        Side::Left => "left",
        Side::Right => "right",
    };
    let mut warnings = Vec::new();
    let ply = required(
        dir,
        &format!("{side_name}_hand_posed_mesh.ply"),
        "WiLoR's posed hand for the folder name's side",
    )?;
    let pkl = required(
        dir,
        "wilor_output.pkl",
        "WiLoR's camera and MANO parameters",
    )?;
    let obj = required(dir, "object.obj", "the object mesh, metres")?;
    let contacts = required(
        dir,
        "corresponding_contacts.json",
        "PICO hand–object contacts",
    )?;
    let hand_mask_path = required(dir, "hand_mask.png", "the hand's mask")?;
    let object_mask_path = required(dir, "object_mask.png", "the object's mask")?;
    let wilor = WilorOutput::load(&pkl)?;
    let w = wilor.side(side).ok_or_else(|| {
        Error::format(
            pkl.display().to_string(),
            format!("no `{side_name}` entry, but the folder name says the hand is {side_name}"),
        )
    })?;
    let bad_pkl = |m: String| Error::format(pkl.display().to_string(), m);
    let [iw, ih] = w.img_size;
    // Twice the frame is rendered: 4096 keeps the masks within 8192² (256 MiB each).
    let whole = |v: f32| (1.0..=4096.0).contains(&v) && v.fract() == 0.0;
    if !(whole(iw) && whole(ih)) {
        return Err(bad_pkl(format!(
            "{side_name}.img_size = {:?} is not a frame size in whole pixels (1 to 4096)",
            w.img_size
        )));
    }
    let (iw, ih) = (iw as usize, ih as usize);
    let (rw, rh) = (2 * iw, 2 * ih);
    let camera = Camera {
        fx: w.focal_length,
        fy: w.focal_length,
        cx: iw as f32,
        cy: ih as f32,
        width: rw,
        height: rh,
    };
    let image = crate::io::image::load_rgb(find_frame(dir)?)?;
    let object_mask = resized(&load_soft_mask(&object_mask_path)?, rw, rh);
    let hand_mask = crop_hand_mask(
        &load_soft_mask(&hand_mask_path)?,
        [iw, ih],
        w.box_center,
        w.box_size,
        [rw, rh],
    );
    let occ_path = dir.join("occ_obj_mask.png");
    let occlusion_mask = if occ_path.is_file() {
        resized(&load_soft_mask(&occ_path)?, rw, rh)
    } else {
        Mask::zeros(rw, rh)
    };
    if object_mask.data.iter().all(|&v| v <= 0.0) {
        return Err(Error::format(
            object_mask_path.display().to_string(),
            "the object mask is empty".to_string(),
        ));
    }
    let mesh = crate::io::ply::load(&ply)?;
    if mesh.vertices.len() != crate::hand::model::NUM_VERTS {
        return Err(Error::format(
            ply.display().to_string(),
            format!(
                "{} vertices; a MANO hand has {}",
                mesh.vertices.len(),
                crate::hand::model::NUM_VERTS
            ),
        ));
    }
    let object = crate::object::load::load_obj(&obj, category)?;
    let pico = super::pico::load(&contacts, &object.mesh.faces, object.mesh.vertices.len())?;
    for d in &pico.dropped {
        warnings.push(format!("contacts: dropped {d}"));
    }
    warnings.extend(pico.warnings.iter().map(|x| format!("contacts: {x}")));
    let sample = Sample {
        name: dir.display().to_string(),
        image: Some(image),
        camera,
        hand_mask,
        object_mask,
        occlusion_mask,
        side,
        hand: HandInit::Mesh(HandMesh {
            vertices: mesh.vertices.concat(),
            faces: mesh.faces,
            mano: Some(w.mano_params(side)),
        }),
        object,
        contacts: pico.contacts,
        pose_priors: Vec::new(),
        dense_to_sparse: None,
    };
    sample
        .validate()
        .map_err(|e| Error::Invalid(format!("{}: {e}", dir.display())))?;
    if let Some(bad) = w.vertices.iter().position(|x| !x.is_finite()) {
        return Err(bad_pkl(format!(
            "{side_name}.vertices[{}] is not finite",
            bad / 3
        )));
    }
    Ok(EcfitFolder { sample, warnings })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_and_category_follow_the_folder_name_as_ecfit_reads_it() {
        let (s, c) = side_and_category("P01_01_70386_70723_left_saucepan");
        assert_eq!(
            (s, c.map(|c| c.name().to_string())),
            (Side::Left, Some("saucepan".into()))
        );
        let (s, c) = side_and_category("P01_01_28797_28850_right_cup_1720.mp4");
        assert_eq!(
            (s, c.map(|c| c.name().to_string())),
            (Side::Right, Some("cup".into()))
        );
        assert!(side_and_category("P01_left").1.is_none());
    }

    #[test]
    fn resize_linear_matches_opencv_on_hand_computed_cases() {
        // 2 → 4 upsampling: x' = (x + ½)/2 − ½ = −0.25, 0.25, 0.75, 1.25 → 0, 0.25, 0.75, 1
        // (clamped at both ends).
        let up = resize_linear(&[0.0, 1.0], 2, 1, 4, 1);
        assert_eq!(up, vec![0.0, 0.25, 0.75, 1.0]);
        // 4 → 2 downsampling: x' = 0.5, 2.5 → halfway between neighbours.
        let down = resize_linear(&[0.0, 1.0, 2.0, 3.0], 4, 1, 2, 1);
        assert_eq!(down, vec![0.5, 2.5]);
        // Same size is the identity.
        let same = resize_linear(&[0.1, 0.2, 0.3, 0.4], 2, 2, 2, 2);
        assert_eq!(same, vec![0.1, 0.2, 0.3, 0.4]);
    }

    #[test]
    fn the_hand_mask_is_kept_inside_the_box_only() {
        let m = Mask {
            width: 8,
            height: 4,
            data: vec![1.0; 32],
        };
        // Box centre (4, 2), size 4 → ± 1 px: columns 3..5, rows 1..3 at the 8×4 size.
        let c = crop_hand_mask(&m, [8, 4], [4.0, 2.0], 4.0, [8, 4]);
        let set: Vec<usize> = (0..32).filter(|&i| c.data[i] > 0.0).collect();
        assert_eq!(set, vec![8 + 3, 8 + 4, 16 + 3, 16 + 4]);
    }
}
