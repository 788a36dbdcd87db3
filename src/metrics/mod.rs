//! Evaluation metrics of ARCTIC (Fan et al., CVPR 2023) as used by HOPformer / EPIC-Contact,
//! with the supplementary's symmetry-aware variants.
//!
//! The definitions follow ARCTIC's evaluation code (repository `zc-alexfan/arctic`:
//! `src/utils/eval_modules.py`, `src/utils/mdev.py`, `src/utils/loss_modules.py`,
//! `common/metrics.py`, `scripts_method/evaluate_metrics.py`) so that numbers compare with the
//! papers' tables. Each module's documentation says which function it follows and where it
//! had to choose.
//!
//! Conventions: camera frame, metres inside; reports in mm (lengths), m/s² (ACC), degrees
//! (AAE), % (SR, Cls). Hands are MANO (778 vertices) with 21 OpenPose-order keypoints (wrist =
//! 0). The object root is the centroid of the bottom part (part id 2; every vertex for one
//! part). Frames are at 30 fps.
//!
//! - [`frames`], [`data`]: containers and shape checks.
//! - [`nn`]: exact nearest-neighbour search (k-d tree).
//! - [`pose`]: MPJPE, MRRPE, SR, AAE, Cls, pose L2.
//! - [`contact`]: ground-truth contact fields and CDev; [`mdev`]: MDev windows.
//! - [`accel`]: ACC; [`symmetric`]: symmetry-aware CDev, SR, ACC_o, MDev.
//! - [`aggregate`]: ARCTIC's NaN-mean aggregation and metric keys.
//! - [`penetration`]: hook for precomputed penetration depth/volume (computation pending).
//! - [`evaluate`]: one sequence, every metric; [`format`](mod@format): safetensors files.

pub mod accel;
pub mod aggregate;
pub mod contact;
pub mod data;
pub mod evaluate;
pub mod format;
pub mod frames;
pub mod mdev;
pub mod nn;
pub mod penetration;
pub mod pose;
pub mod symmetric;

pub use aggregate::{keys, Aggregator, SequenceMetrics};
pub use data::{GroundTruth, HandFrames, Prediction, Side};
pub use evaluate::{evaluate_sequence, EvalConfig, SymmetryMode};
pub use frames::Frames;
pub use mdev::MdevMode;
