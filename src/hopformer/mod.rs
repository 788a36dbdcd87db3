//! HOPformer: the object backbone (DINOv2), the hand backbone (WiLoR's ViT-H), the decoder
//! head, and the whole model with its outputs.

pub mod dinov2;
pub mod head;
pub mod loss;
pub mod model;
pub mod output;
pub mod protocol;
pub mod video;
pub mod weights;
pub mod wilor;
pub mod wilor_model;
pub mod wilor_refine;

/// Upper bounds on the numbers of a model configuration, checked before anything is allocated
/// from them. Several times the largest published model (DINOv2-g: width 1536, 40 layers;
/// WiLoR's ViT-H: 1280, 32; the full HOPformer: 1.87 B parameters), but finite, so that a
/// corrupt or hostile config is refused by field name instead of aborting an allocation.
pub(crate) mod bounds {
    /// Any width: hidden sizes, MLP and head widths, head counts.
    pub const MAX_WIDTH: usize = 16_384;
    /// Transformer blocks or decoder layers of one part.
    pub const MAX_LAYERS: usize = 256;
    /// Patch size in pixels.
    pub const MAX_PATCH: usize = 64;
    /// Input image side in pixels.
    pub const MAX_IMAGE_SIDE: usize = 4096;
    /// Tokens of one sequence.
    pub const MAX_TOKENS: usize = 16_384;
    /// Parameters of the whole model (16 GiB at f32).
    pub const MAX_PARAMETERS: usize = 4 << 30;
    /// Object classes.
    pub const MAX_CLASSES: usize = 1024;
}
