//! HOPformer: the object backbone (DINOv2), the hand backbone (WiLoR's ViT-H), the decoder
//! head, and the whole model with its outputs.

pub mod dinov2;
pub mod head;
pub mod model;
pub mod weights;
pub mod wilor;
