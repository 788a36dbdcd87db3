//! Kernel families: one file per `shaders/<family>.wgsl` (or per family generated at build
//! time, [`GENERATED`]), each with shape validation, dispatch sizes, and `pub mod cpu` — the
//! CPU twin that defines what the kernel must compute (plain loops, f64 accumulation).
//!
//! Binding convention of every family: binding 0 is the parameter block, binding 1 the output,
//! bindings 2.. the inputs. Every launch function checks that each index it will touch lies
//! inside the tensor it is bound to, so a wrong shape is an [`Error`], never a silent clamp.

use crate::error::{Error, Result};
use crate::gpu::{grid_1d, PlanBuilder, Value};

pub mod activation;
pub mod activation_backward;
pub mod attention;
pub mod attention_backward;
pub mod camera;
pub mod camera_backward;
pub mod collision;
pub mod contact;
pub mod conv_transpose;
pub mod elementwise;
pub mod layernorm;
pub mod layernorm_backward;
pub mod layout;
pub mod linear;
pub mod linear_backward;
pub mod mano;
pub mod mano_backward;
pub mod mask_loss;
pub mod matmul;
pub mod object_pose;
pub mod object_pose_backward;
pub mod optim;
pub mod patch_embed;
pub mod patch_embed_backward;
pub mod preprocess;
pub mod prior;
pub mod resize;
pub mod resize_backward;
pub mod rigid;
pub mod rotations;
pub mod rotations_backward;
pub mod sdf;
pub mod sdf_grid;
pub mod soft;
pub mod soft_bin;
pub mod soft_common;
pub mod soft_grad;
pub mod softmax;
pub mod softmax_backward;
pub mod subdivide;
pub mod train_loss;
pub mod vertex_sample;

/// The families in [`SHADERS`] that have no file in `shaders/`: `build.rs` generates them
/// (with `shaders/gen_linear.rs`) into `OUT_DIR`.
pub const GENERATED: &[&str] = &["linear", "linear_subgroup"];

/// Every shader family, `(name, source)`, for validation without a device. Families whose
/// name ends in `_subgroup` use subgroup operations (validate them with that capability).
pub const SHADERS: &[(&str, &str)] = &[
    ("activation", activation::SOURCE),
    ("activation_backward", activation_backward::SOURCE),
    ("attention", attention::SOURCE),
    ("attention_backward", attention_backward::SOURCE),
    ("camera", camera::SOURCE),
    ("camera_backward", camera_backward::SOURCE),
    ("collision", collision::SOURCE),
    ("contact", contact::SOURCE),
    ("conv_transpose", conv_transpose::SOURCE),
    ("elementwise", elementwise::SOURCE),
    ("layernorm", layernorm::SOURCE),
    ("layernorm_backward", layernorm_backward::SOURCE),
    ("layout", layout::SOURCE),
    ("linear", linear::SOURCE),
    ("linear_subgroup", linear::SUBGROUP_SOURCE),
    ("linear_backward", linear_backward::SOURCE),
    ("mano", mano::SOURCE),
    ("mano_backward", mano_backward::SOURCE),
    ("mask_loss", mask_loss::SOURCE),
    ("matmul", matmul::SOURCE),
    ("object_pose", object_pose::SOURCE),
    ("object_pose_backward", object_pose_backward::SOURCE),
    ("optim", optim::SOURCE),
    ("patch_embed", patch_embed::SOURCE),
    ("patch_embed_backward", patch_embed_backward::SOURCE),
    ("preprocess", preprocess::SOURCE),
    ("prior", prior::SOURCE),
    ("resize", resize::SOURCE),
    ("resize_backward", resize_backward::SOURCE),
    ("rigid", rigid::SOURCE),
    ("rotations", rotations::SOURCE),
    ("rotations_backward", rotations_backward::SOURCE),
    ("sdf", sdf::SOURCE),
    ("sdf_grid", sdf_grid::SOURCE),
    ("soft", soft::SOURCE),
    ("soft_bin", soft_bin::SOURCE),
    ("soft_common", soft_common::COMMON_SOURCE),
    ("soft_grad", soft_grad::SOURCE),
    ("softmax", softmax::SOURCE),
    ("softmax_backward", softmax_backward::SOURCE),
    ("subdivide", subdivide::SOURCE),
    ("train_loss", train_loss::SOURCE),
    ("vertex_sample", vertex_sample::SOURCE),
];

/// Packs a parameter block of 32-bit words.
pub(crate) fn words(w: &[u32]) -> Vec<u8> {
    bytemuck::cast_slice(w).to_vec()
}

/// Number of elements of a plan value.
pub(crate) fn numel(plan: &PlanBuilder, v: Value) -> usize {
    plan.shape(v).iter().product()
}

/// Checks that `last_index` (the largest element index a kernel will touch) is inside `v`.
pub(crate) fn check_extent(
    plan: &PlanBuilder,
    v: Value,
    role: &str,
    last_index: usize,
) -> Result<()> {
    let n = numel(plan, v);
    if last_index >= n {
        return Err(Error::shape(
            format!("{role} `{}`", plan.name(v)),
            format!("at least {} elements", last_index + 1),
            format!("{:?} ({n} elements)", plan.shape(v)),
        ));
    }
    Ok(())
}

/// Checks that `v` has exactly `n` elements.
pub(crate) fn check_numel(plan: &PlanBuilder, v: Value, role: &str, n: usize) -> Result<()> {
    let got = numel(plan, v);
    if got != n {
        return Err(Error::shape(
            format!("{role} `{}`", plan.name(v)),
            format!("{n} elements"),
            format!("{:?} ({got} elements)", plan.shape(v)),
        ));
    }
    Ok(())
}

/// Checks that a value is stored as f32 (activations and most inputs must be).
pub(crate) fn check_f32(plan: &PlanBuilder, v: Value, role: &str) -> Result<()> {
    if plan.dtype(v) != crate::gpu::DType::F32 {
        return Err(Error::Invalid(format!(
            "{role} `{}` must be stored as f32, it is {:?}",
            plan.name(v),
            plan.dtype(v)
        )));
    }
    Ok(())
}

/// Index arithmetic must fit the shaders' u32.
pub(crate) fn check_u32(what: &str, n: usize) -> Result<u32> {
    u32::try_from(n).map_err(|_| {
        Error::Invalid(format!(
            "{what} = {n} exceeds the 32-bit index range of the kernels"
        ))
    })
}

/// Workgroups for `threads` invocations at `wg` per workgroup, folded to respect the limit.
pub(crate) fn grid(plan: &PlanBuilder, threads: usize, wg: usize) -> Result<[u32; 3]> {
    let n = check_u32("workgroup count", threads.div_ceil(wg))?;
    Ok(grid_1d(
        n,
        plan.gpu().limits().max_compute_workgroups_per_dimension,
    ))
}

/// Lanes per row for the row-reduction kernels (softmax, LayerNorm): on CPU adapters one
/// invocation per row (1: the `*_rows` entry points; llvmpipe pays per workgroup and per
/// barrier, measured 6× slower with a workgroup per row), 256 elsewhere.
pub(crate) fn row_lanes(plan: &PlanBuilder) -> f64 {
    if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        1.0
    } else {
        256.0
    }
}

/// Lanes per hypothesis for the per-hypothesis reductions of EC-fit (`rigid`, `sdf_grid`,
/// `collision`): 16
/// on CPU adapters (llvmpipe runs a workgroup's SIMD groups one after another and pays for each
/// barrier; measured 1.2–2× faster than 64), 128 elsewhere.
pub(crate) fn hypothesis_lanes(plan: &PlanBuilder) -> u32 {
    if plan.gpu().adapter_info().device_type == wgpu::DeviceType::Cpu {
        16
    } else {
        128
    }
}

pub(crate) fn check_lanes(lanes: u32) -> Result<()> {
    if lanes == 0 || lanes > 256 || !lanes.is_power_of_two() {
        return Err(Error::Invalid(format!(
            "lanes per row must be a power of two in 1..=256, got {lanes}"
        )));
    }
    Ok(())
}
