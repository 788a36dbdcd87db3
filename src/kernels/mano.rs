//! MANO's non-matmul steps: pose assembly, pose features, the kinematic chain, linear blend
//! skinning, translated joints and the 21 keypoints. Shapes are fixed by MANO: 16 joints,
//! 45 hand-pose values, 135 pose features; the vertex count is a parameter.

use super::{check_f32, check_numel, check_u32, grid, words};
use crate::error::{Error, Result};
use crate::gpu::{Access, KernelSpec, PlanBuilder, Value};

/// `shaders/mano.wgsl`.
pub const SOURCE: &str = include_str!("../../shaders/mano.wgsl");

use Access::{Read as R, ReadWrite as W, Uniform as U, Unused as X};

const fn spec(entry: &'static str, bindings: &'static [Access]) -> KernelSpec {
    KernelSpec {
        family: "mano",
        source: SOURCE,
        entry,
        bindings,
    }
}
const ASSEMBLE: KernelSpec = spec("assemble_pose", &[U, W, X, R, R, R]);
const FEATURES: KernelSpec = spec("pose_features", &[U, W, X, R]);
const CHAIN: KernelSpec = spec("kinematic_chain", &[U, W, W, R, R]);
const SKIN: KernelSpec = spec("skin", &[U, W, X, R, R, R, R]);
const FINISH: KernelSpec = spec("finish_joints", &[U, W, X, R, R]);
const KEYPOINTS: KernelSpec = spec("keypoints", &[U, W, X, R, R]);

/// The per-call constants every entry point reads.
#[derive(Clone, Copy, Debug)]
pub struct ManoTopology {
    /// Parent of each joint (root's entry ignored).
    pub parents: [u32; 16],
    /// Vertex count (778 for MANO).
    pub verts: usize,
    /// 21 keypoints: `< 16` a joint, `16 + t` fingertip `t`.
    pub order: [u32; 21],
    /// Fingertip vertex ids.
    pub tips: [u32; 5],
}

fn params(t: &ManoTopology, batch: usize, use_mean: bool) -> Result<Vec<u8>> {
    let mut w = vec![
        check_u32("batch", batch)?,
        use_mean as u32,
        check_u32("vertices", t.verts)?,
        0,
    ];
    w.extend_from_slice(&t.parents);
    let mut order = [0u32; 24];
    order[..21].copy_from_slice(&t.order);
    w.extend_from_slice(&order);
    let mut tips = [0u32; 8];
    tips[..5].copy_from_slice(&t.tips);
    w.extend_from_slice(&tips);
    Ok(words(&w))
}

fn check(plan: &PlanBuilder, v: Value, role: &str, n: usize) -> Result<()> {
    check_f32(plan, v, role)?;
    check_numel(plan, v, role, n)
}

/// `[global_orient (3) | hand_pose (45) + mean·use_mean]` per hand → `out` [B, 48].
#[allow(clippy::too_many_arguments)]
pub fn assemble_pose(
    plan: &mut PlanBuilder,
    t: &ManoTopology,
    batch: usize,
    global_orient: Value,
    hand_pose: Value,
    mean: Value,
    use_mean: bool,
    out: Value,
) -> Result<()> {
    check(plan, global_orient, "global_orient", batch * 3)?;
    check(plan, hand_pose, "hand_pose (axis-angle)", batch * 45)?;
    check(plan, mean, "hands_mean", 45)?;
    check(plan, out, "full pose", batch * 48)?;
    let g = grid(plan, batch * 48, 64)?;
    plan.dispatch(
        &ASSEMBLE,
        &[],
        &params(t, batch, use_mean)?,
        &[out, global_orient, hand_pose, mean],
        g,
    )
}

/// `rot` [B, 16, 9] → `out` [B, 135] = R_j − I for j = 1..15.
pub fn pose_features(
    plan: &mut PlanBuilder,
    t: &ManoTopology,
    batch: usize,
    rot: Value,
    out: Value,
) -> Result<()> {
    check(plan, rot, "joint rotations", batch * 144)?;
    check(plan, out, "pose features", batch * 135)?;
    let g = grid(plan, batch * 135, 64)?;
    plan.dispatch(&FEATURES, &[], &params(t, batch, false)?, &[out, rot], g)
}

/// `rot` [B, 16, 9], rest `joints` [B, 16, 3] → `transforms` [B, 16, 12] (A_j, 3×4 row-major) and
/// `posed` [B, 16, 3].
pub fn kinematic_chain(
    plan: &mut PlanBuilder,
    t: &ManoTopology,
    batch: usize,
    rot: Value,
    joints: Value,
    transforms: Value,
    posed: Value,
) -> Result<()> {
    for (j, &p) in t.parents.iter().enumerate().skip(1) {
        if p as usize >= j {
            return Err(Error::Invalid(format!(
                "joint {j} has parent {p}: parents must precede their children"
            )));
        }
    }
    check(plan, rot, "joint rotations", batch * 144)?;
    check(plan, joints, "rest joints", batch * 48)?;
    check(plan, transforms, "joint transforms", batch * 192)?;
    check(plan, posed, "posed joints", batch * 48)?;
    let g = grid(plan, batch, 64)?;
    plan.dispatch(
        &CHAIN,
        &[],
        &params(t, batch, false)?,
        &[transforms, posed, rot, joints],
        g,
    )
}

/// Packs dense skinning weights [V × 16] for [`skin`]: per vertex [count, 16 joint ids, 16
/// weights] (ids and count as u32 bit patterns), non-zero weights first in joint order.
pub fn pack_skin_weights(dense: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(dense.len() / 16 * 33);
    for row in dense.chunks_exact(16) {
        let nz: Vec<(u32, f32)> = row
            .iter()
            .enumerate()
            .filter(|(_, &w)| w != 0.0)
            .map(|(j, &w)| (j as u32, w))
            .collect();
        out.push(f32::from_bits(nz.len() as u32));
        out.extend((0..16).map(|k| f32::from_bits(nz.get(k).map_or(0, |e| e.0))));
        out.extend((0..16).map(|k| nz.get(k).map_or(0.0, |e| e.1)));
    }
    out
}

/// Linear blend skinning: `v_posed` [B, V, 3], `transforms` [B, 16, 12], `weights` [V, 33] packed
/// by [`pack_skin_weights`],
/// `transl` [B, 3] → `out` [B, V, 3].
#[allow(clippy::too_many_arguments)]
pub fn skin(
    plan: &mut PlanBuilder,
    t: &ManoTopology,
    batch: usize,
    transforms: Value,
    v_posed: Value,
    weights: Value,
    transl: Value,
    out: Value,
) -> Result<()> {
    check(plan, transforms, "joint transforms", batch * 192)?;
    check(plan, v_posed, "posed rest vertices", batch * t.verts * 3)?;
    check(plan, weights, "packed skinning weights", t.verts * 33)?;
    check(plan, transl, "transl", batch * 3)?;
    check(plan, out, "vertices", batch * t.verts * 3)?;
    let g = grid(plan, batch * t.verts, 64)?;
    plan.dispatch(
        &SKIN,
        &[],
        &params(t, batch, false)?,
        &[out, transforms, v_posed, weights, transl],
        g,
    )
}

/// `posed` [B, 16, 3] + `transl` [B, 3] → `out` [B, 16, 3].
pub fn finish_joints(
    plan: &mut PlanBuilder,
    t: &ManoTopology,
    batch: usize,
    posed: Value,
    transl: Value,
    out: Value,
) -> Result<()> {
    check(plan, posed, "posed joints", batch * 48)?;
    check(plan, transl, "transl", batch * 3)?;
    check(plan, out, "joints", batch * 48)?;
    let g = grid(plan, batch * 48, 64)?;
    plan.dispatch(
        &FINISH,
        &[],
        &params(t, batch, false)?,
        &[out, posed, transl],
        g,
    )
}

/// `joints` [B, 16, 3] (translated), `vertices` [B, V, 3] → `out` [B, 21, 3] in `t.order`.
pub fn keypoints(
    plan: &mut PlanBuilder,
    t: &ManoTopology,
    batch: usize,
    joints: Value,
    vertices: Value,
    out: Value,
) -> Result<()> {
    if let Some(&v) = t.tips.iter().find(|&&v| v as usize >= t.verts) {
        return Err(Error::Invalid(format!(
            "fingertip vertex id {v} is outside 0..{}",
            t.verts
        )));
    }
    if let Some(&o) = t.order.iter().find(|&&o| o >= 21) {
        return Err(Error::Invalid(format!(
            "keypoint source {o} is outside 0..21"
        )));
    }
    check(plan, joints, "joints", batch * 48)?;
    check(plan, vertices, "vertices", batch * t.verts * 3)?;
    check(plan, out, "keypoints", batch * 63)?;
    let g = grid(plan, batch * 63, 64)?;
    plan.dispatch(
        &KEYPOINTS,
        &[],
        &params(t, batch, false)?,
        &[out, joints, vertices],
        g,
    )
}

/// CPU twins (f64), one hand at a time.
pub mod cpu {
    use super::ManoTopology;

    /// [R_j − I]_{j=1..15} from row-major rotations [16 × 9].
    pub fn pose_features(rot: &[f64]) -> Vec<f64> {
        (9..144)
            .map(|i| rot[i] - if (i % 9) % 4 == 0 { 1.0 } else { 0.0 })
            .collect()
    }

    /// (A [16 × 12], posed joints [16 × 3]) from rotations [16 × 9] and rest joints [16 × 3].
    pub fn kinematic_chain(t: &ManoTopology, rot: &[f64], joints: &[f64]) -> (Vec<f64>, Vec<f64>) {
        let mut g_rot = vec![[0.0; 9]; 16];
        let mut g_t = vec![[0.0; 3]; 16];
        let mut a = vec![0.0; 192];
        let mut posed = vec![0.0; 48];
        for j in 0..16 {
            let r: [f64; 9] = rot[j * 9..j * 9 + 9].try_into().expect("9");
            let jj = [joints[j * 3], joints[j * 3 + 1], joints[j * 3 + 2]];
            if j == 0 {
                g_rot[0] = r;
                g_t[0] = jj;
            } else {
                let p = t.parents[j] as usize;
                let rel = [
                    jj[0] - joints[p * 3],
                    jj[1] - joints[p * 3 + 1],
                    jj[2] - joints[p * 3 + 2],
                ];
                g_rot[j] = crate::kernels::rotations::cpu::matmul3(&g_rot[p], &r);
                for i in 0..3 {
                    g_t[j][i] =
                        (0..3).map(|k| g_rot[p][i * 3 + k] * rel[k]).sum::<f64>() + g_t[p][i];
                }
            }
            for i in 0..3 {
                let rj: f64 = (0..3).map(|k| g_rot[j][i * 3 + k] * jj[k]).sum();
                for k in 0..3 {
                    a[j * 12 + i * 4 + k] = g_rot[j][i * 3 + k];
                }
                a[j * 12 + i * 4 + 3] = g_t[j][i] - rj;
                posed[j * 3 + i] = g_t[j][i];
            }
        }
        (a, posed)
    }

    /// Skinned vertices [V × 3] (+ transl).
    pub fn skin(a: &[f64], v_posed: &[f64], weights: &[f64], transl: [f64; 3]) -> Vec<f64> {
        let nv = v_posed.len() / 3;
        let mut out = vec![0.0; nv * 3];
        for v in 0..nv {
            let x = [v_posed[v * 3], v_posed[v * 3 + 1], v_posed[v * 3 + 2], 1.0];
            for j in 0..16 {
                let w = weights[v * 16 + j];
                for i in 0..3 {
                    out[v * 3 + i] += w * (0..4).map(|k| a[j * 12 + i * 4 + k] * x[k]).sum::<f64>();
                }
            }
            for i in 0..3 {
                out[v * 3 + i] += transl[i];
            }
        }
        out
    }

    /// 21 keypoints [21 × 3] from translated joints [16 × 3] and vertices [V × 3].
    pub fn keypoints(t: &ManoTopology, joints: &[f64], vertices: &[f64]) -> Vec<f64> {
        t.order
            .iter()
            .flat_map(|&o| {
                let o = o as usize;
                let base = if o < 16 {
                    &joints[o * 3..o * 3 + 3]
                } else {
                    &vertices[t.tips[o - 16] as usize * 3..t.tips[o - 16] as usize * 3 + 3]
                };
                base.to_vec()
            })
            .collect()
    }
}
