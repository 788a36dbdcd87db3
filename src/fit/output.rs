//! Writing a fit's results: parameters (JSON), posed meshes (OBJ), per-stage loss curves
//! (JSON) and before/after overlays (PNG).

use std::path::Path;

use super::figures::Figures;
use super::{FitResult, Sample};
use crate::error::{Error, Result};
use crate::io::obj::write_obj;
use crate::io::overlay::{draw_meshes, save_png, Intrinsics, MeshDraw};

fn write_json(path: &Path, v: &serde_json::Value) -> Result<()> {
    let text = serde_json::to_string_pretty(v)
        .map_err(|e| Error::format(path.display().to_string(), e.to_string()))?;
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Writes `params.json` (with `figures`), `curves.json`, `hand.obj`, `object.obj`,
/// `hand_initial.obj`, `object_initial.obj`, `object_stage1.obj`, `transform_phase1.json` and
/// `transform_phase2.json` (published EC-fit's object transforms), `overlay_before.png`,
/// `overlay_after.png` and `comparison.png` (image | before | after) into `dir`.
pub fn write(
    dir: &Path,
    sample: &Sample,
    r: &FitResult,
    hand_faces: &[[u32; 3]],
    figures: &Figures,
) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let of = &sample.object.mesh.faces;
    write_obj(
        dir.join("object.obj"),
        "EC-fit object (camera frame, metres)",
        &r.object_final,
        of,
    )?;
    write_obj(
        dir.join("object_initial.obj"),
        "EC-fit object before stage 1 (the chosen initialisation)",
        &r.object_initial,
        of,
    )?;
    write_obj(
        dir.join("object_stage1.obj"),
        "EC-fit object after stage 1",
        &r.object_stage1,
        of,
    )?;
    write_obj(
        dir.join("hand.obj"),
        "EC-fit hand (camera frame, metres)",
        &r.hand_final,
        hand_faces,
    )?;
    write_obj(
        dir.join("hand_initial.obj"),
        "EC-fit hand initialisation",
        &r.hand_initial,
        hand_faces,
    )?;
    let params = serde_json::json!({
        "sample": sample.name,
        "object": {
            "category": sample.object.category.name(),
            "rotation": r.rotation,
            "translation_m": r.translation,
            "scale": r.scale,
            "best_initialisation": r.best,
            "best_initialisation_name": r.init_names[r.best],
        },
        "hand": r.hand_params,
        "stage3_skipped": r.stage3_skipped,
        "warnings": r.warnings,
        "seconds_per_stage": r.seconds,
        "initialisations": r.init_names,
        "figures": figures,
    });
    write_json(&dir.join("params.json"), &params)?;
    // Published EC-fit's `transform_phase{1,2}.json`: the 4 × 4 matrix taking the object
    // template (its own frame) to the camera. EC-fit's leaves stage 2's scale out; this one
    // holds s·R, so that it reproduces `object.obj`.
    let p1 = &r.stage1_params[r.best * super::OBJECT_PARAMS..(r.best + 1) * super::OBJECT_PARAMS];
    let s1 = super::rebase::Similarity::from_params(p1, r.origin, true);
    let s2 = super::rebase::Similarity {
        s: r.scale as f64,
        r: r.rotation.map(|x| x as f64),
        t: r.translation.map(|x| x as f64),
    };
    for (name, m) in [("transform_phase1.json", s1), ("transform_phase2.json", s2)] {
        let rows: Vec<Vec<f64>> = (0..4)
            .map(|i| match i {
                3 => vec![0.0, 0.0, 0.0, 1.0],
                _ => (0..4)
                    .map(|k| if k < 3 { m.s * m.r[i * 3 + k] } else { m.t[i] })
                    .collect(),
            })
            .collect();
        write_json(&dir.join(name), &serde_json::json!({ "transform": rows }))?;
    }
    let curves = serde_json::json!({
        "stage1": r.curves[0],
        "stage2": r.curves[1],
        "stage3": r.curves[2],
    });
    write_json(&dir.join("curves.json"), &curves)?;
    let (w, h) = (sample.camera.width as u32, sample.camera.height as u32);
    let base = match &sample.image {
        Some(img) if img.dimensions() == (w, h) => img.clone(),
        Some(img) => image::imageops::resize(img, w, h, image::imageops::FilterType::Triangle),
        None => image::RgbImage::from_pixel(w, h, image::Rgb([96, 96, 96])),
    };
    let k = Intrinsics {
        fx: sample.camera.fx,
        fy: sample.camera.fy,
        cx: sample.camera.cx,
        cy: sample.camera.cy,
    };
    let mut panels = vec![base.clone()];
    for (name, hand, object) in [
        ("overlay_before.png", &r.hand_initial, &r.object_initial),
        ("overlay_after.png", &r.hand_final, &r.object_final),
    ] {
        let mut img = base.clone();
        let meshes = [
            MeshDraw {
                vertices: hand,
                faces: hand_faces,
                rgb: [230, 170, 140],
            },
            MeshDraw {
                vertices: object,
                faces: of,
                rgb: [110, 170, 240],
            },
        ];
        draw_meshes(&mut img, &k, &meshes, 0.7)?;
        save_png(&img, dir.join(name))?;
        panels.push(img);
    }
    let mut strip = image::RgbImage::new(3 * w, h);
    for (i, p) in panels.iter().enumerate() {
        image::imageops::replace(&mut strip, p, i as i64 * w as i64, 0);
    }
    save_png(&strip, dir.join("comparison.png"))
}
