//! The official MANO pickles (`MANO_RIGHT.pkl`, `MANO_LEFT.pkl`) read as they are, with the
//! restricted reader of [`crate::io::pickle`]: Python 2 pickles whose arrays are numpy arrays or
//! chumpy `Ch` objects (their `x`) and whose `J_regressor` is a scipy CSC matrix. No Python,
//! chumpy or scipy is needed, and no code in the file runs.
//!
//! The keys that hopgpu uses become f32 tensors under the same names, so
//! [`super::ManoModel::from_store`] checks them exactly as it checks a safetensors file;
//! the pickle's other keys (`J`, `bs_style`, `hands_coeffs`, …) are ignored.

use std::collections::HashMap;
use std::path::Path;

use crate::error::{Error, Result};
use crate::gpu::DType;
use crate::io::pickle::{Allow, Pickle};
use crate::nn::weights::{HostTensor, WeightStore};

/// The pickle keys [`super::ManoModel::from_store`] reads.
pub const KEYS: [&str; 9] = [
    "v_template",
    "shapedirs",
    "posedirs",
    "J_regressor",
    "weights",
    "kintree_table",
    "f",
    "hands_components",
    "hands_mean",
];

/// The MANO tensors of a pickle file, as a store (`source` = the file's path).
pub fn store(path: &Path) -> Result<WeightStore> {
    let p = Pickle::open(path, &Allow::default())?;
    from_pickle(&p)
}

/// The MANO tensors of a parsed pickle. Missing keys are left out, so that `from_store` names
/// them all at once.
pub fn from_pickle(p: &Pickle) -> Result<WeightStore> {
    if p.dict(p.root).is_none() {
        return Err(Error::format(
            p.source(),
            "a MANO pickle holds a dict at the top level",
        ));
    }
    let mut tensors = Vec::new();
    for key in KEYS {
        let Some(id) = p.get(p.root, key) else {
            continue;
        };
        let a = p.array(id, key)?;
        let values = a.to_f32();
        tensors.push((
            key.to_string(),
            HostTensor {
                shape: a.shape.clone(),
                dtype: DType::F32,
                bytes: values.iter().flat_map(|x| x.to_le_bytes()).collect(),
            },
        ));
    }
    Ok(WeightStore::from_tensors(
        p.source(),
        tensors,
        HashMap::new(),
    ))
}
