//! GPU kernels against their CPU twins, on seeded random inputs at awkward sizes, outputs
//! poisoned with NaN before each run. Runs on any adapter; CI uses lavapipe.

mod common;
/// The Linear kernel generator that `build.rs` runs, for tests at other tile parameters.
#[path = "../shaders/gen_linear.rs"]
mod gen_linear;

mod activation;
mod activation_backward;
mod attention;
mod attention_backward;
mod camera;
mod camera_backward;
mod collision;
mod contact;
mod conv_transpose;
mod ecfit;
mod elementwise;
mod fit;
mod fuzz;
mod golden;
mod hand;
mod hopformer;
mod layernorm;
mod layernorm_backward;
mod layout;
mod linear;
mod linear_backward;
mod mano;
mod mano_backward;
mod mask_loss;
mod matmul;
mod namemap;
mod nn;
mod object;
mod object_pose;
mod object_pose_backward;
mod optim;
mod patch_embed;
mod patch_embed_backward;
mod pickle;
mod plan;
mod ply;
mod preprocess;
mod prior;
mod protocol;
mod resize;
mod resize_backward;
mod rigid;
mod rotations;
mod rotations_backward;
mod sdf;
mod sdf_grid;
mod shaders;
mod soft;
mod soft_bin;
mod softmax;
mod softmax_backward;
mod subdivide;
mod synthetic_data;
mod torch_ckpt;
mod train;
mod train_loss;
mod vertex_sample;
mod video;
mod wilor;
mod wilor_chain;
