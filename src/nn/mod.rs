//! Neural-network layers that record into a plan: Linear, LayerNorm, MLP, multi-head
//! attention, the torch transformer decoder; weight loading from safetensors, and name maps from
//! upstream checkpoints' tensor names to hopgpu's.

pub mod attention;
pub mod decoder;
pub mod layers;
pub mod namemap;
pub mod vit;
pub mod weights;

pub use attention::{AttentionKind, MultiHeadAttention};
pub use decoder::{DecoderConfig, DecoderLayer, TransformerDecoder};
pub use layers::{LayerNorm, Linear, Mlp};
pub use namemap::{MapReport, Mapping, NameMap};
pub use weights::{HostTensor, Loader, WeightStore};
