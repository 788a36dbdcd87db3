//! Posing a template on the GPU for a batch of hypotheses: articulation about the hinge, then
//! rotation (6D PyTorch3D rows, axis-angle, or matrices), then translation — vertices and
//! keypoints.

use super::pool::Template;
use super::template::PART_TOP;
use crate::error::{Error, Result};
use crate::gpu::{Gpu, PlanBuilder, Tensor, Value};
use crate::kernels::object_pose::{self, Hinge};
use crate::kernels::rotations;

/// How the rotations are given.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectRotation {
    /// [B, 6]: PyTorch3D 6D (first two rows).
    Rot6d,
    /// [B, 3].
    AxisAngle,
    /// [B, 9] row-major.
    Matrix,
}

/// Inputs of one batched pose (plan values).
#[derive(Clone, Copy, Debug)]
pub struct ObjectPoseInputs {
    /// Rotation per hypothesis, laid out as the [`ObjectRotation`] the pose is recorded with.
    pub rotation: Value,
    /// [B, 3] metres.
    pub translation: Value,
    /// \[B\] radians (ignored by one-part templates).
    pub articulation: Value,
}

/// Outputs (plan intermediates).
#[derive(Clone, Copy, Debug)]
pub struct ObjectPoseOutputs {
    /// [B, V, 3].
    pub vertices: Value,
    /// [B, K, 3].
    pub keypoints: Value,
}

/// A template on the device.
#[derive(Clone, Debug)]
pub struct ObjectPoser {
    hinge: Hinge,
    vertices: Tensor,
    top: Tensor,
    keypoints: Tensor,
    keypoint_top: Tensor,
}

impl ObjectPoser {
    /// Uploads a template's vertices, part flags and keypoints.
    pub fn new(gpu: &Gpu, t: &Template) -> Result<ObjectPoser> {
        let flat: Vec<f32> = t.mesh.vertices.iter().flatten().copied().collect();
        let top: Vec<f32> = t
            .mesh
            .parts
            .iter()
            .map(|&p| (p == PART_TOP) as u8 as f32)
            .collect();
        let kp: Vec<f32> = t
            .keypoints
            .iter()
            .flat_map(|&i| t.mesh.vertices[i as usize])
            .collect();
        let kp_top: Vec<f32> = t.keypoints.iter().map(|&i| top[i as usize]).collect();
        let hinge = match t.articulation {
            Some(a) => Hinge {
                pivot: a.pivot,
                axis: a.axis,
            },
            None => Hinge {
                pivot: [0.0; 3],
                axis: [0.0, 0.0, -1.0],
            },
        };
        let name = t.category.name();
        Ok(ObjectPoser {
            hinge,
            vertices: gpu.upload(
                &format!("{name}.vertices"),
                &[t.mesh.vertices.len(), 3],
                &flat,
            )?,
            top: gpu.upload(&format!("{name}.top_part"), &[top.len()], &top)?,
            keypoints: gpu.upload(&format!("{name}.keypoints"), &[t.keypoints.len(), 3], &kp)?,
            keypoint_top: gpu.upload(
                &format!("{name}.keypoint_top_part"),
                &[kp_top.len()],
                &kp_top,
            )?,
        })
    }

    /// Records the pose of `batch` hypotheses.
    pub fn forward(
        &self,
        plan: &mut PlanBuilder,
        rotation: ObjectRotation,
        batch: usize,
        x: &ObjectPoseInputs,
    ) -> Result<ObjectPoseOutputs> {
        let per = match rotation {
            ObjectRotation::Rot6d => 6,
            ObjectRotation::AxisAngle => 3,
            ObjectRotation::Matrix => 9,
        };
        let got: usize = plan.shape(x.rotation).iter().product();
        if got != batch * per {
            return Err(Error::shape(
                format!("object rotation `{}` ({rotation:?})", plan.name(x.rotation)),
                format!("[{batch}, {per}]"),
                format!("{:?}", plan.shape(x.rotation)),
            ));
        }
        let rot = match rotation {
            ObjectRotation::Matrix => x.rotation,
            ObjectRotation::Rot6d => {
                let m = plan.temp("object.rotation", &[batch, 9])?;
                rotations::rot6d_to_matrix(plan, x.rotation, m)?;
                m
            }
            ObjectRotation::AxisAngle => {
                let m = plan.temp("object.rotation", &[batch, 9])?;
                rotations::axis_angle_to_matrix(plan, x.rotation, m)?;
                m
            }
        };
        let nv = self.vertices.shape()[0];
        let nk = self.keypoints.shape()[0];
        let vertices = plan.temp("object.vertices", &[batch, nv, 3])?;
        let keypoints = plan.temp("object.keypoints", &[batch, nk, 3])?;
        let (v, top, k, ktop) = (
            plan.external(&self.vertices),
            plan.external(&self.top),
            plan.external(&self.keypoints),
            plan.external(&self.keypoint_top),
        );
        object_pose::pose(
            plan,
            &self.hinge,
            batch,
            v,
            top,
            rot,
            x.translation,
            x.articulation,
            vertices,
        )?;
        object_pose::pose(
            plan,
            &self.hinge,
            batch,
            k,
            ktop,
            rot,
            x.translation,
            x.articulation,
            keypoints,
        )?;
        Ok(ObjectPoseOutputs {
            vertices,
            keypoints,
        })
    }
}
