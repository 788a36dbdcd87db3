//! Neural-network layers that record into a plan: Linear, LayerNorm, MLP, multi-head
//! attention, the torch transformer decoder; and weight loading from safetensors.

pub mod attention;
pub mod decoder;
pub mod layers;
pub mod vit;
pub mod weights;

pub use attention::{AttentionKind, MultiHeadAttention};
pub use decoder::{DecoderConfig, DecoderLayer, TransformerDecoder};
pub use layers::{LayerNorm, Linear, Mlp};
pub use weights::{HostTensor, Loader, WeightStore};
