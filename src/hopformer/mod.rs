//! HOPformer: the object backbone (DINOv2), the hand backbone (WiLoR's ViT-H), the decoder
//! head and its outputs. In progress: the DINOv2 backbone is here.

pub mod dinov2;
pub mod head;
