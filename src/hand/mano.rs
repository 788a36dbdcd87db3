//! The MANO forward pass on the GPU, batched, with smplx's semantics, and its CPU twin.
//!
//! full pose = [global_orient | hand_pose] (+ hands_mean unless `flat_hand_mean`, for
//! axis-angle and PCA input) → rotations (Rodrigues) → v_shaped = v_template + shapedirs·β →
//! J = J_regressor·v_shaped → v_posed = v_shaped + posedirs·(R − I) → kinematic chain → linear
//! blend skinning → + transl. Outputs: 778 vertices, 16 joints (MANO order), 21 keypoints
//! (OpenPose order: joints and the five fingertip vertices). Metres and radians.

use super::model::{
    ManoModel, FINGERTIP_VERTS, NUM_BETAS, NUM_JOINTS, NUM_POSE_FEATURES, NUM_VERTS, OPENPOSE_ORDER,
};
use crate::error::{Error, Result};
use crate::gpu::{Gpu, PlanBuilder, Tensor, Value};
use crate::kernels::layout::{self, Block, CopyDesc};
use crate::kernels::mano::{self as k, ManoTopology};
use crate::kernels::matmul::{self, BLayout, MatmulDesc, Strides};
use crate::kernels::{elementwise, rotations};

/// How the hand pose (the 15 finger joints) is given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HandPose {
    /// 45 axis-angle values; `global_orient` is 3 axis-angle values.
    AxisAngle,
    /// The first `n` PCA coefficients (`hands_components` rows); `global_orient` axis-angle.
    Pca(usize),
    /// Rotation matrices [15, 3, 3] row-major; `global_orient` [3, 3]. No mean is added.
    Matrices,
    /// PyTorch3D 6D (first two rows) [15, 6]; `global_orient` [6]. No mean is added.
    Rot6d,
}

impl HandPose {
    /// Values per hand of (global_orient, hand_pose).
    pub fn sizes(self) -> (usize, usize) {
        match self {
            HandPose::AxisAngle => (3, 45),
            HandPose::Pca(n) => (3, n),
            HandPose::Matrices => (9, 135),
            HandPose::Rot6d => (6, 90),
        }
    }
}

/// The inputs of one batched forward (plan values, f32).
#[derive(Clone, Copy, Debug)]
pub struct ManoInputs {
    /// [B, 10].
    pub betas: Value,
    /// [B, 3 | 9 | 6] per [`HandPose`].
    pub global_orient: Value,
    /// [B, 45 | n | 135 | 90] per [`HandPose`].
    pub hand_pose: Value,
    /// [B, 3] metres.
    pub transl: Value,
}

/// The outputs of one batched forward (plan intermediates; `keep` the ones to read back).
#[derive(Clone, Copy, Debug)]
pub struct ManoOutputs {
    /// [B, 778, 3].
    pub vertices: Value,
    /// [B, 16, 3], MANO joint order.
    pub joints: Value,
    /// [B, 21, 3], OpenPose order.
    pub keypoints: Value,
    /// [B, 16, 3, 3] local joint rotations (row-major).
    pub rotations: Value,
}

/// A MANO model on the device.
#[derive(Clone, Debug)]
pub struct ManoLayer {
    /// Name of the model (file, or the synthetic stand-in), for reports.
    pub source: String,
    pub synthetic: bool,
    topology: ManoTopology,
    v_template: Tensor,
    shapedirs: Tensor,
    posedirs: Tensor,
    joint_template: Tensor,
    joint_shapedirs: Tensor,
    weights: Tensor,
    components: Tensor,
    mean: Tensor,
}

impl ManoLayer {
    /// Uploads a model.
    pub fn new(gpu: &Gpu, m: &ManoModel) -> Result<ManoLayer> {
        let mut parents = [0u32; 16];
        for (j, p) in m.parents.iter().enumerate() {
            parents[j] = p.unwrap_or(0) as u32;
        }
        let order = OPENPOSE_ORDER.map(|o| o as u32);
        // J = J_regressor · (v_template + shapedirs · β) = J_regressor·v_template +
        // (J_regressor·shapedirs) · β: exact, and a [48 × 10] product per hand on the GPU
        // instead of a [16 × 778] · [778 × 3] one.
        let (jt, js) = joint_blend(m);
        let tips = FINGERTIP_VERTS.map(|v| v as u32);
        Ok(ManoLayer {
            source: m.source.clone(),
            synthetic: m.synthetic,
            topology: ManoTopology {
                parents,
                verts: NUM_VERTS,
                order,
                tips,
            },
            v_template: gpu.upload("mano.v_template", &[NUM_VERTS * 3], &m.v_template)?,
            shapedirs: gpu.upload("mano.shapedirs", &[NUM_VERTS * 3, NUM_BETAS], &m.shapedirs)?,
            posedirs: gpu.upload(
                "mano.posedirs",
                &[NUM_VERTS * 3, NUM_POSE_FEATURES],
                &m.posedirs,
            )?,
            joint_template: gpu.upload("mano.J_regressor·v_template", &[NUM_JOINTS * 3], &jt)?,
            joint_shapedirs: gpu.upload(
                "mano.J_regressor·shapedirs",
                &[NUM_JOINTS * 3, NUM_BETAS],
                &js,
            )?,
            weights: gpu.upload(
                "mano.weights (packed non-zeros)",
                &[NUM_VERTS, 33],
                &k::pack_skin_weights(&m.weights),
            )?,
            components: gpu.upload("mano.hands_components", &[45, 45], &m.hands_components)?,
            mean: gpu.upload("mano.hands_mean", &[45], &m.hands_mean)?,
        })
    }

    /// Records the batched forward of `batch` hands.
    pub fn forward(
        &self,
        plan: &mut PlanBuilder,
        pose: HandPose,
        flat_hand_mean: bool,
        batch: usize,
        x: &ManoInputs,
    ) -> Result<ManoOutputs> {
        let t = &self.topology;
        let (go_n, hp_n) = pose.sizes();
        let want = |v: Value, n: usize, what: &str, plan: &PlanBuilder| -> Result<()> {
            let got: usize = plan.shape(v).iter().product();
            if got != batch * n {
                return Err(Error::shape(
                    format!(
                        "MANO {what} `{}` for {batch} hand(s), {pose:?}",
                        plan.name(v)
                    ),
                    format!("{} values ([{batch}, {n}])", batch * n),
                    format!("{:?}", plan.shape(v)),
                ));
            }
            Ok(())
        };
        want(x.betas, NUM_BETAS, "betas", plan)?;
        want(x.global_orient, go_n, "global_orient", plan)?;
        want(x.hand_pose, hp_n, "hand_pose", plan)?;
        want(x.transl, 3, "transl", plan)?;
        if let HandPose::Pca(n) = pose {
            if n == 0 || n > 45 {
                return Err(Error::Invalid(format!(
                    "PCA hand pose needs 1..=45 components, got {n}"
                )));
            }
        }
        let rot = plan.temp("mano.rotations", &[batch, 16, 3, 3])?;
        match pose {
            HandPose::AxisAngle | HandPose::Pca(_) => {
                let hp45 = if let HandPose::Pca(n) = pose {
                    // hand_pose [B, n] · components[:n] ([n, 45] = B in KN layout).
                    let full = plan.temp("mano.hand_pose45", &[batch, 45])?;
                    let comps = plan.external(&self.components);
                    let d = MatmulDesc {
                        m: batch,
                        n: 45,
                        k: n,
                        batch_outer: 1,
                        batch_inner: 1,
                        b_layout: BLayout::KN,
                        a: Strides {
                            row_stride: n,
                            ..Default::default()
                        },
                        b: Strides {
                            row_stride: 45,
                            ..Default::default()
                        },
                        c: Strides {
                            row_stride: 45,
                            ..Default::default()
                        },
                        bias_off: 0,
                    };
                    matmul::matmul(plan, &d, x.hand_pose, comps, None, full)?;
                    full
                } else {
                    x.hand_pose
                };
                let full = plan.temp("mano.full_pose", &[batch, 48])?;
                let mean = plan.external(&self.mean);
                k::assemble_pose(
                    plan,
                    t,
                    batch,
                    x.global_orient,
                    hp45,
                    mean,
                    !flat_hand_mean,
                    full,
                )?;
                rotations::axis_angle_to_matrix(plan, full, rot)?;
            }
            HandPose::Matrices => {
                copy_rows(plan, batch, x.global_orient, 9, rot, 144, 0)?;
                copy_rows(plan, batch, x.hand_pose, 135, rot, 144, 9)?;
            }
            HandPose::Rot6d => {
                let d6 = plan.temp("mano.rot6d", &[batch, 16, 6])?;
                copy_rows(plan, batch, x.global_orient, 6, d6, 96, 0)?;
                copy_rows(plan, batch, x.hand_pose, 90, d6, 96, 6)?;
                rotations::rot6d_to_matrix(plan, d6, rot)?;
            }
        }
        // v_shaped = v_template + shapedirs · β: a Linear with W = shapedirs [2334, 10].
        let v_shaped = plan.temp("mano.v_shaped", &[batch, NUM_VERTS * 3])?;
        let (sd, vt) = (
            plan.external(&self.shapedirs),
            plan.external(&self.v_template),
        );
        crate::kernels::linear::linear(plan, x.betas, sd, Some(vt), v_shaped)?;
        // Rest joints from β directly (see `joint_blend`).
        let joints_rest = plan.temp("mano.joints_rest", &[batch, 48])?;
        let (js, jt) = (
            plan.external(&self.joint_shapedirs),
            plan.external(&self.joint_template),
        );
        crate::kernels::linear::linear(plan, x.betas, js, Some(jt), joints_rest)?;
        // v_posed = v_shaped + posedirs · (R − I).
        let feats = plan.temp("mano.pose_features", &[batch, NUM_POSE_FEATURES])?;
        k::pose_features(plan, t, batch, rot, feats)?;
        let offsets = plan.temp("mano.pose_offsets", &[batch, NUM_VERTS * 3])?;
        let pd = plan.external(&self.posedirs);
        crate::kernels::linear::linear(plan, feats, pd, None, offsets)?;
        let v_posed = plan.temp("mano.v_posed", &[batch, NUM_VERTS, 3])?;
        elementwise::add(plan, v_shaped, offsets, v_posed)?;
        let transforms = plan.temp("mano.transforms", &[batch, 16, 12])?;
        let posed = plan.temp("mano.posed_joints", &[batch, 16, 3])?;
        k::kinematic_chain(plan, t, batch, rot, joints_rest, transforms, posed)?;
        let vertices = plan.temp("mano.vertices", &[batch, NUM_VERTS, 3])?;
        let w = plan.external(&self.weights);
        k::skin(plan, t, batch, transforms, v_posed, w, x.transl, vertices)?;
        let joints = plan.temp("mano.joints", &[batch, 16, 3])?;
        k::finish_joints(plan, t, batch, posed, x.transl, joints)?;
        let keypoints = plan.temp("mano.keypoints", &[batch, 21, 3])?;
        k::keypoints(plan, t, batch, joints, vertices, keypoints)?;
        Ok(ManoOutputs {
            vertices,
            joints,
            keypoints,
            rotations: rot,
        })
    }
}

/// (J_regressor · v_template [48], J_regressor · shapedirs [48 × 10]), accumulated in f64.
fn joint_blend(m: &ManoModel) -> (Vec<f32>, Vec<f32>) {
    let mut jt = vec![0.0f64; NUM_JOINTS * 3];
    let mut js = vec![0.0f64; NUM_JOINTS * 3 * NUM_BETAS];
    for j in 0..NUM_JOINTS {
        for v in 0..NUM_VERTS {
            let r = m.j_regressor[j * NUM_VERTS + v] as f64;
            if r == 0.0 {
                continue;
            }
            for c in 0..3 {
                jt[j * 3 + c] += r * m.v_template[v * 3 + c] as f64;
                for l in 0..NUM_BETAS {
                    js[(j * 3 + c) * NUM_BETAS + l] +=
                        r * m.shapedirs[(v * 3 + c) * NUM_BETAS + l] as f64;
                }
            }
        }
    }
    (
        jt.iter().map(|&x| x as f32).collect(),
        js.iter().map(|&x| x as f32).collect(),
    )
}

/// Copies `cols` values per hand from `src` [B, cols] into `dst` rows of `stride` at `offset`.
fn copy_rows(
    plan: &mut PlanBuilder,
    batch: usize,
    src: Value,
    cols: usize,
    dst: Value,
    stride: usize,
    offset: usize,
) -> Result<()> {
    let d = CopyDesc {
        batch,
        rows: 1,
        cols,
        from: Block {
            off: 0,
            batch_stride: cols,
            row_stride: cols,
        },
        to: Block {
            off: offset,
            batch_stride: stride,
            row_stride: stride,
        },
    };
    layout::copy2d(plan, &d, src, dst)
}

/// Result of the CPU twin for one hand.
#[derive(Clone, Debug)]
pub struct ManoHost {
    /// [778 × 3].
    pub vertices: Vec<f64>,
    /// [16 × 3].
    pub joints: Vec<f64>,
    /// [21 × 3].
    pub keypoints: Vec<f64>,
}

/// The CPU twin: one hand, f64, composed of the kernel twins.
pub fn forward_cpu(
    m: &ManoModel,
    pose: HandPose,
    flat_hand_mean: bool,
    betas: &[f32],
    global_orient: &[f32],
    hand_pose: &[f32],
    transl: [f32; 3],
) -> ManoHost {
    use crate::kernels::rotations::cpu as rc;
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let mut rot = vec![0.0; 144];
    match pose {
        HandPose::AxisAngle | HandPose::Pca(_) => {
            let hp: Vec<f64> = match pose {
                HandPose::Pca(n) => (0..45)
                    .map(|j| {
                        (0..n)
                            .map(|i| hand_pose[i] as f64 * m.hands_components[i * 45 + j] as f64)
                            .sum()
                    })
                    .collect(),
                _ => f(hand_pose),
            };
            let mut full = f(global_orient);
            full.extend(hp.iter().enumerate().map(|(i, v)| {
                v + if flat_hand_mean {
                    0.0
                } else {
                    m.hands_mean[i] as f64
                }
            }));
            for j in 0..16 {
                rot[j * 9..j * 9 + 9].copy_from_slice(&rc::axis_angle_to_matrix([
                    full[j * 3],
                    full[j * 3 + 1],
                    full[j * 3 + 2],
                ]));
            }
        }
        HandPose::Matrices => {
            rot[..9].copy_from_slice(&f(global_orient));
            rot[9..].copy_from_slice(&f(hand_pose));
        }
        HandPose::Rot6d => {
            let all: Vec<f64> = f(global_orient).into_iter().chain(f(hand_pose)).collect();
            for j in 0..16 {
                rot[j * 9..j * 9 + 9].copy_from_slice(&rc::rot6d_to_matrix(
                    all[j * 6..j * 6 + 6].try_into().expect("6"),
                ));
            }
        }
    }
    let nv = NUM_VERTS * 3;
    let v_shaped: Vec<f64> = (0..nv)
        .map(|i| {
            m.v_template[i] as f64
                + (0..NUM_BETAS)
                    .map(|l| m.shapedirs[i * NUM_BETAS + l] as f64 * betas[l] as f64)
                    .sum::<f64>()
        })
        .collect();
    let joints_rest: Vec<f64> = (0..48)
        .map(|i| {
            (0..NUM_VERTS)
                .map(|v| m.j_regressor[(i / 3) * NUM_VERTS + v] as f64 * v_shaped[v * 3 + i % 3])
                .sum()
        })
        .collect();
    let feats = k::cpu::pose_features(&rot);
    let v_posed: Vec<f64> = (0..nv)
        .map(|i| {
            v_shaped[i]
                + (0..NUM_POSE_FEATURES)
                    .map(|p| m.posedirs[i * NUM_POSE_FEATURES + p] as f64 * feats[p])
                    .sum::<f64>()
        })
        .collect();
    let mut parents = [0u32; 16];
    for (j, p) in m.parents.iter().enumerate() {
        parents[j] = p.unwrap_or(0) as u32;
    }
    let topo = ManoTopology {
        parents,
        verts: NUM_VERTS,
        order: OPENPOSE_ORDER.map(|o| o as u32),
        tips: FINGERTIP_VERTS.map(|v| v as u32),
    };
    let (a, posed) = k::cpu::kinematic_chain(&topo, &rot, &joints_rest);
    let t = [transl[0] as f64, transl[1] as f64, transl[2] as f64];
    let vertices = k::cpu::skin(&a, &v_posed, &f(&m.weights), t);
    let joints: Vec<f64> = posed
        .iter()
        .enumerate()
        .map(|(i, v)| v + t[i % 3])
        .collect();
    let keypoints = k::cpu::keypoints(&topo, &joints, &vertices);
    ManoHost {
        vertices,
        joints,
        keypoints,
    }
}
