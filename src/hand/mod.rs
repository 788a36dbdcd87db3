//! Hands: the MANO model file, the batched GPU forward (skinning, joints, keypoints), rotation
//! conventions, the dense 3106-vertex hand, and the synthetic stand-in hand.

pub mod dense;
pub mod mano;
pub mod model;
pub mod rotations;

pub use mano::{forward_cpu, HandPose, ManoInputs, ManoLayer, ManoOutputs};
pub use model::{ManoModel, Side};
