#![warn(missing_docs)]

//! hopgpu — 3D hand–object pose estimation (HOPformer inference, EC-fit) on wgpu, with
//! hand-written WGSL kernels, each validated against a plain-Rust CPU twin.
//!
//! Layers (arrows point down only): `nn` → `kernels` → `gpu`. See `DESIGN.md` in the shared
//! project folder for the map of the house.

pub mod error;
pub mod fit;
pub mod gpu;
pub mod hand;
pub mod hopformer;
pub mod io;
pub mod kernels;
pub mod metrics;
pub mod nn;
pub mod object;
pub mod render;

pub use error::{Error, Result};
pub use gpu::{DType, Gpu, Plan, PlanBuilder, Tensor};
