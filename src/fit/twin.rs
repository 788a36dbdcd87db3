//! The CPU twin of EC-fit's object-stage loss and its gradient, in f64, composed of the kernel
//! twins: what the GPU stages must compute (checked in `kernels-tests/fit.rs`, and by central
//! differences there).

use super::config::{FitConfig, Objective};
use super::object_stage::{ObjectTerms, SLOTS};
use super::problem::{Problem, LOG_SCALE, OBJECT_PARAMS};
use crate::kernels::rigid::Scale;
use crate::kernels::{contact, mask_loss, prior, rigid, sdf_grid};
use crate::render::soft::cpu::soft_silhouette;

/// (L_iou, L_c, ∂(w_iou L_iou + w_c L_c)/∂α) from the mask-loss twin, which weighs L_iou by 1:
/// ∂L_c is the difference of its λ = 1 and λ = 0 gradients.
fn weighted_mask_loss(
    width: usize,
    (wi, wc): (f64, f64),
    alpha: &[f64],
    target: &[f32],
    hand: &[f32],
    occ: &[f32],
) -> (f64, f64, Vec<f64>) {
    let (li, lc, g_iou) = mask_loss::cpu::mask_loss(width, 0.0, alpha, target, hand, occ);
    let (_, _, g_both) = mask_loss::cpu::mask_loss(width, 1.0, alpha, target, hand, occ);
    let g = g_iou
        .iter()
        .zip(&g_both)
        .map(|(a, b)| wi * a + wc * (b - a))
        .collect();
    (li, lc, g)
}

/// EC-fit's mask loss in `p`'s window ([`Problem::ecfit_centroid_constants`]): (L_iou, L_c,
/// ∂(w_iou L_iou + w_c L_c)/∂α).
fn ecfit_mask_loss(
    p: &Problem,
    weights: (f64, f64),
    alpha: &[f64],
    target: &[f32],
    hand: &[f32],
    occ: &[f32],
) -> (f64, f64, Vec<f64>) {
    let (centroid_norm, empty_centroid) = p.ecfit_centroid_constants();
    mask_loss::cpu::mask_loss_ec_fit(
        p.soft.width,
        weights,
        centroid_norm as f64,
        empty_centroid.map(|x| x as f64),
        alpha,
        target,
        hand,
        occ,
    )
}

/// The hand's signed-distance grid as the GPU built it ([N × 4] rows, column 0 = ψ).
pub struct GridRef<'a> {
    /// The grid's geometry.
    pub spec: &'a sdf_grid::GridSpec,
    /// The signed-distance rows [nodes × 4] at the grid nodes; only column 0 (ψ, metres,
    /// positive inside) is read.
    pub values: &'a [f32],
}

/// One hypothesis: its loss row (the GPU's layout, see `object_stage`), the weighted total,
/// and ∂total/∂params.
pub fn object_loss(
    p: &Problem,
    cfg: &FitConfig,
    terms: ObjectTerms,
    grid: &GridRef,
    params: &[f64; OBJECT_PARAMS],
) -> ([f64; SLOTS], f64, [f64; OBJECT_PARAMS]) {
    let w = &cfg.weights;
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let mut row = [0.0; SLOTS];
    let oc = rigid::cpu::rigid_forward(params, &f(&p.object_contacts), Scale::Log);
    let (lc, g_oc) = contact::cpu::contact_loss(&f(&p.hand_contacts), &oc);
    row[0] = lc;
    let g_oc: Vec<f64> = g_oc.iter().map(|g| g * w.contact as f64).collect();
    let mut grad = rigid::cpu::rigid_backward(params, &f(&p.object_contacts), &g_oc, Scale::Log);
    if terms == ObjectTerms::Contact {
        return (row, w.contact as f64 * lc, grad);
    }
    let tv = f(&p.object_vertices);
    let verts = rigid::cpu::rigid_forward(params, &tv, Scale::Log);
    let v32: Vec<f32> = verts.iter().map(|&x| x as f32).collect();
    let (alpha, _) = soft_silhouette(&p.soft, &v32, &p.object_faces, None);
    let (wi, wc) = (w.object_mask as f64, w.object_centroid as f64);
    let (li, lcen, g_alpha) = weighted_mask_loss(
        p.soft.width,
        (wi, wc),
        &alpha,
        &p.object_target,
        &p.hand_target,
        &p.occlusion,
    );
    row[1] = li;
    row[2] = lcen;
    let ga32: Vec<f32> = g_alpha.iter().map(|&x| x as f32).collect();
    let (_, g_sil) = soft_silhouette(&p.soft, &v32, &p.object_faces, Some(&ga32));
    let (pen, g_pen) =
        sdf_grid::cpu::penetration(grid.spec, grid.values, &verts, w.object_penetration as f64);
    row[3] = pen;
    let g_v: Vec<f64> = g_sil.iter().zip(&g_pen).map(|(a, b)| a + b).collect();
    let g_rest = rigid::cpu::rigid_backward(params, &tv, &g_v, Scale::Log);
    let mut quad = [0.0; OBJECT_PARAMS];
    quad[LOG_SCALE] = w.scale as f64;
    let zero = [0.0; OBJECT_PARAMS];
    let (lq, _, g_prior) = prior::cpu::param_prior(params, &zero, &quad, &zero);
    row[4] = lq;
    for k in 0..OBJECT_PARAMS {
        grad[k] += g_rest[k] + g_prior[k];
    }
    let total = w.contact as f64 * row[0] + wi * row[1] + wc * row[2] + row[3] + row[4];
    (row, total, grad)
}

/// The hand's EC-fit collision grid as the GPU built it (normalised φ per node).
pub struct CollisionRef<'a> {
    /// The grid's cube.
    pub spec: &'a crate::kernels::collision::CollisionGrid,
    /// φ at the nodes ([`crate::kernels::collision::CollisionGrid::nodes`] values).
    pub values: &'a [f32],
}

/// One hypothesis under [`super::config::Objective::EcFit`] (published EC-fit's terms): its
/// loss row, the weighted total and ∂total/∂params, for the hypothesis's own `template`
/// [V × 3] and `contacts` [C × 3] (the rebased ones of `ObjectStage::templates`) and
/// parameters with a linear scale.
pub fn object_loss_ecfit(
    p: &Problem,
    cfg: &FitConfig,
    terms: ObjectTerms,
    grid: &CollisionRef,
    template: &[f64],
    contacts: &[f64],
    params: &[f64; OBJECT_PARAMS],
) -> ([f64; SLOTS], f64, [f64; OBJECT_PARAMS]) {
    use crate::kernels::collision;
    let w = &cfg.weights;
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let mut row = [0.0; SLOTS];
    let w_con = match terms {
        ObjectTerms::Contact => w.stage1_contact,
        ObjectTerms::Full => w.contact,
    } as f64;
    let oc = rigid::cpu::rigid_forward(params, contacts, Scale::Linear);
    let (lc, g_oc) = contact::cpu::contact_loss_mean_squared(&f(&p.hand_contacts), &oc);
    row[0] = lc;
    let g_oc: Vec<f64> = g_oc.iter().map(|g| g * w_con).collect();
    let mut grad = rigid::cpu::rigid_backward(params, contacts, &g_oc, Scale::Linear);
    if terms == ObjectTerms::Contact {
        return (row, w_con * lc, grad);
    }
    let verts = rigid::cpu::rigid_forward(params, template, Scale::Linear);
    let v32: Vec<f32> = verts.iter().map(|&x| x as f32).collect();
    let (alpha, _) = soft_silhouette(&p.soft, &v32, &p.object_faces, None);
    let (wi, wc) = (w.object_mask as f64, w.object_centroid as f64);
    let (li, lcen, g_alpha) = ecfit_mask_loss(
        p,
        (wi, wc),
        &alpha,
        &p.object_target,
        &p.hand_target,
        &p.occlusion,
    );
    row[1] = li;
    row[2] = lcen;
    let ga32: Vec<f32> = g_alpha.iter().map(|&x| x as f32).collect();
    let (_, g_sil) = soft_silhouette(&p.soft, &v32, &p.object_faces, Some(&ga32));
    let (col, g_col) =
        collision::cpu::collision(grid.spec, grid.values, &verts, w.object_penetration as f64);
    row[3] = col;
    let g_v: Vec<f64> = g_sil.iter().zip(&g_col).map(|(a, b)| a + b).collect();
    let g_rest = rigid::cpu::rigid_backward(params, template, &g_v, Scale::Linear);
    let mut quad = [0.0; OBJECT_PARAMS];
    quad[LOG_SCALE] = w.scale as f64;
    let mut reference = [0.0; OBJECT_PARAMS];
    reference[LOG_SCALE] = 1.0;
    let zero = [0.0; OBJECT_PARAMS];
    let (lq, _, g_prior) = prior::cpu::param_prior(params, &reference, &quad, &zero);
    row[4] = lq;
    for k in 0..OBJECT_PARAMS {
        grad[k] += g_rest[k] + g_prior[k];
    }
    let total = w_con * row[0] + wi * row[1] + wc * row[2] + row[3] + row[4];
    (row, total, grad)
}

/// The fixed inputs of the stage-3 twin: the fitted object's contact points [C × 3] (camera
/// frame) and its signed-distance grid.
pub struct HandFixed<'a> {
    /// The fitted object's contact points [C × 3] (camera frame, metres).
    pub object_contacts: &'a [f32],
    /// The object's signed-distance grid.
    pub grid: GridRef<'a>,
    /// Θ₀ \[45\]: the initialisation's hand pose (axis-angle, radians).
    pub pose_init: &'a [f32],
    /// MANO betas \[10\] of the initialisation.
    pub betas: &'a [f32],
    /// Whether the pose is relative to a flat hand ([`crate::fit::ManoParams::flat_hand_mean`]).
    pub flat_hand_mean: bool,
    /// Under [`Objective::EcFit`]: the object's collision grid and the term's weight (EC-fit's
    /// × 10 for some categories applied); `None` under [`Objective::Hopgpu`].
    pub collision: Option<(CollisionRef<'a>, f64)>,
}

/// Stage 3 for one hand: its loss row (the GPU's layout, see `hand_stage`), the weighted total,
/// and the gradient \[51\] = (∂/∂global_orient \[3\], ∂/∂hand_pose \[45\], ∂/∂transl \[3\]).
pub fn hand_loss(
    p: &Problem,
    cfg: &FitConfig,
    model: &crate::hand::ManoModel,
    fixed: &HandFixed,
    x: &[f64; 51],
) -> crate::Result<([f64; SLOTS], f64, Vec<f64>)> {
    use crate::hand::mano::{backward_cpu, forward_cpu_f64};
    use crate::hand::HandPose;
    let w = &cfg.weights;
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let betas = f(fixed.betas);
    let (orient, pose, transl) = (&x[0..3], &x[3..48], [x[48], x[49], x[50]]);
    let fwd = forward_cpu_f64(
        model,
        HandPose::AxisAngle,
        fixed.flat_hand_mean,
        &betas,
        orient,
        pose,
        transl,
    );
    let verts = fwd.vertices;
    let v32: Vec<f32> = verts.iter().map(|&v| v as f32).collect();
    let mut row = [0.0; SLOTS];
    let ecfit = cfg.objective == Objective::EcFit;
    let faces = &p.silhouette_hand_faces;
    let (alpha, _) = soft_silhouette(&p.soft, &v32, faces, None);
    let none = vec![0.0f32; alpha.len()];
    let (wi, wc) = (w.hand_mask as f64, w.hand_centroid as f64);
    let (li, lc, g_alpha) = if ecfit {
        ecfit_mask_loss(p, (wi, wc), &alpha, &p.hand_target, &none, &none)
    } else {
        weighted_mask_loss(
            p.soft.width,
            (wi, wc),
            &alpha,
            &p.hand_target,
            &none,
            &p.hand_occluder,
        )
    };
    row[1] = li;
    row[2] = lc;
    let ga32: Vec<f32> = g_alpha.iter().map(|&g| g as f32).collect();
    let (_, g_sil) = soft_silhouette(&p.soft, &v32, faces, Some(&ga32));
    let hc = contact::cpu::sparse_gather(&p.contact_map, &verts);
    let (lcon, g_o) = if ecfit {
        contact::cpu::contact_loss_mean_squared(&hc, &f(fixed.object_contacts))
    } else {
        contact::cpu::contact_loss(&hc, &f(fixed.object_contacts))
    };
    row[0] = lcon;
    let g_h: Vec<f64> = g_o.iter().map(|g| -g * w.hand_contact as f64).collect();
    let g_con = contact::cpu::sparse_gather(&p.contact_map.transpose(), &g_h);
    let (pen, g_pen) = match (&fixed.collision, ecfit) {
        (Some((grid, weight)), true) => {
            crate::kernels::collision::cpu::collision(grid.spec, grid.values, &verts, *weight)
        }
        _ => sdf_grid::cpu::penetration(
            fixed.grid.spec,
            fixed.grid.values,
            &verts,
            w.hand_penetration as f64,
        ),
    };
    row[3] = pen;
    let g_v: Vec<f64> = (0..verts.len())
        .map(|i| g_sil[i] + g_con[i] + g_pen[i])
        .collect();
    let g = backward_cpu(
        model,
        HandPose::AxisAngle,
        fixed.flat_hand_mean,
        &betas,
        orient,
        pose,
        transl,
        &g_v,
        None,
    )?;
    let wr = w.hand_regulariser as f64;
    let (quad, norm) = if ecfit {
        ([wr / 45.0; 45], [0.0; 45])
    } else {
        ([0.0; 45], [wr * wr; 45])
    };
    let (lq, ln, g_reg) = prior::cpu::param_prior(pose, &f(fixed.pose_init), &quad, &norm);
    row[4] = lq;
    row[5] = ln;
    let mut grad = g.global_orient.clone();
    grad.extend(g.hand_pose.iter().zip(&g_reg).map(|(a, b)| a + b));
    grad.extend(g.transl);
    let total = w.hand_contact as f64 * lcon + wi * li + wc * lc + pen + lq + ln;
    Ok((row, total, grad))
}
