//! Figures of a fit on a real sample, where no ground truth exists: how well the posed meshes
//! explain the masks, per stage and per initialisation.
//!
//! * **Object IoU (occlusion-aware)**: the object's hard silhouette at the masks' resolution,
//!   less the pixels of the hand mask and of the occlusion mask (what the camera cannot see
//!   of the object), against the object mask less the occlusion mask; intersection over
//!   union. Masks count where they are ≥ ½ (EC-fit's masks are soft after resizing).
//! * **Hand IoU**: the hand's hard silhouette against the hand mask.
//!
//! Computed on the CPU once after the fit (the scanline hard mask of
//! [`crate::render::soft::cpu::hard_mask`]), never inside the optimisation.

use super::sample::{Mask, Sample};
use super::FitResult;
use crate::render::soft::{cpu::hard_mask, SoftSettings};

/// The figures of one fit.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Figures {
    /// Occlusion-aware object IoU per initialisation, before stage 1.
    pub object_iou_initial: Vec<f64>,
    /// … after stage 1.
    pub object_iou_stage1: Vec<f64>,
    /// … after stage 2 (the object's final pose).
    pub object_iou_stage2: Vec<f64>,
    /// The chosen initialisation's object IoU after stage 2.
    pub object_iou: f64,
    /// Hand IoU of the initial hand (stages 1 and 2 keep it).
    pub hand_iou_initial: f64,
    /// Hand IoU after stage 3 (the initial one when stage 3 did not run).
    pub hand_iou: f64,
}

fn camera_settings(sample: &Sample) -> SoftSettings {
    let c = sample.camera;
    SoftSettings {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        sigma_ndc2: 1e-4,
        blur_radius_ndc: 0.0,
        faces_per_pixel: 1,
        ndc_side: None,
    }
}

fn iou(pred: &[bool], target: &[bool]) -> f64 {
    let (mut i, mut u) = (0usize, 0usize);
    for (&p, &t) in pred.iter().zip(target) {
        i += (p && t) as usize;
        u += (p || t) as usize;
    }
    if u == 0 {
        1.0
    } else {
        i as f64 / u as f64
    }
}

fn set(m: &Mask) -> Vec<bool> {
    m.data.iter().map(|&v| v >= 0.5).collect()
}

/// Occlusion-aware IoU of an object posed at `vertices` [V × 3] (camera frame, metres).
pub fn object_iou(sample: &Sample, vertices: &[f32]) -> f64 {
    let s = camera_settings(sample);
    let (cover, _) = hard_mask(&s, vertices, &sample.object.mesh.faces);
    let (hand, occ, obj) = (
        set(&sample.hand_mask),
        set(&sample.occlusion_mask),
        set(&sample.object_mask),
    );
    let pred: Vec<bool> = (0..cover.len())
        .map(|i| cover[i] > 0 && !hand[i] && !occ[i])
        .collect();
    let target: Vec<bool> = (0..obj.len()).map(|i| obj[i] && !occ[i]).collect();
    iou(&pred, &target)
}

/// IoU of a hand posed at `vertices` [778 × 3] drawn with `faces`, against the hand mask.
pub fn hand_iou(sample: &Sample, vertices: &[f32], faces: &[[u32; 3]]) -> f64 {
    let s = camera_settings(sample);
    let (cover, _) = hard_mask(&s, vertices, faces);
    let pred: Vec<bool> = cover.iter().map(|&c| c > 0).collect();
    iou(&pred, &set(&sample.hand_mask))
}

/// The figures of `r`, a fit of `sample`; `hand_faces` draw the hand.
pub fn compute(sample: &Sample, r: &FitResult, hand_faces: &[[u32; 3]]) -> Figures {
    let template: Vec<f32> = sample.object.mesh.flat_vertices();
    let per_init = |params: &[f32]| -> Vec<f64> {
        params
            .chunks_exact(super::OBJECT_PARAMS)
            .map(|p| {
                let v = r.posed_template(p, &template);
                if v.iter().all(|x| x.is_finite()) {
                    object_iou(sample, &v)
                } else {
                    f64::NAN
                }
            })
            .collect()
    };
    let hand_iou_initial = hand_iou(sample, &r.hand_initial, hand_faces);
    Figures {
        object_iou_initial: per_init(&r.initial_params),
        object_iou_stage1: per_init(&r.stage1_params),
        object_iou_stage2: per_init(&r.stage2_params),
        object_iou: object_iou(sample, &r.object_final),
        hand_iou_initial,
        hand_iou: if r.hand_params.is_some() {
            hand_iou(sample, &r.hand_final, hand_faces)
        } else {
            hand_iou_initial
        },
    }
}
