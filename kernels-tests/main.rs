//! GPU kernels against their CPU twins, on seeded random inputs at awkward sizes, outputs
//! poisoned with NaN before each run. Runs on any adapter; CI uses lavapipe.

mod common;

mod activation;
mod attention;
mod camera;
mod elementwise;
mod golden;
mod hand;
mod hopformer;
mod layernorm;
mod layout;
mod linear;
mod mano;
mod mask_loss;
mod matmul;
mod nn;
mod object;
mod object_pose;
mod patch_embed;
mod plan;
mod preprocess;
mod resize;
mod rotations;
mod sdf;
mod shaders;
mod soft;
mod soft_bin;
mod softmax;
mod subdivide;
mod wilor;
