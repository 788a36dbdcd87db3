//! Hands: the MANO model file, the batched GPU forward (skinning, joints, keypoints), rotation
//! conventions, the dense 3106-vertex hand, and the synthetic stand-in hand.

pub mod dense;
pub mod fit_mesh;
pub mod mano;
pub mod mano_pickle;
pub mod model;
pub mod rotations;
pub mod synthetic;

pub use mano::{
    backward_cpu, forward_cpu, forward_cpu_f64, HandPose, ManoGrads, ManoGradsHost, ManoInputs,
    ManoLayer, ManoOutputs,
};
pub use model::{ManoModel, Side};
pub use synthetic::synthetic_hand;

/// The MANO model to use: the file at `path` when one is given — or, when `path` is a
/// folder (MANO's `models/`), its `MANO_RIGHT` / `MANO_LEFT` `.pkl` or `.safetensors` for
/// `side` — else the synthetic stand-in (whose `source` and `synthetic` flag say so — report
/// them wherever the hand is used).
pub fn model_or_synthetic(path: Option<&std::path::Path>, side: Side) -> crate::Result<ManoModel> {
    match path {
        Some(dir) if dir.is_dir() => {
            let stem = match side {
                Side::Right => "MANO_RIGHT",
                Side::Left => "MANO_LEFT",
            };
            let found = ["pkl", "safetensors"]
                .iter()
                .map(|e| dir.join(format!("{stem}.{e}")))
                .find(|p| p.is_file())
                .ok_or_else(|| {
                    crate::Error::Invalid(format!(
                        "{}: no {stem}.pkl or {stem}.safetensors in this folder",
                        dir.display()
                    ))
                })?;
            ManoModel::open(&found, side)
        }
        Some(p) => ManoModel::open(p, side),
        None => Ok(synthetic_hand(side)),
    }
}
