//! Training checkpoints: AdamW's parameters, moments and step counter, the optimiser's config
//! (schedule and parameter groups included) and the data pipeline's position ([`Progress`]) in
//! one safetensors file, written atomically (temporary file in the same directory, flushed,
//! renamed over the target), so that a killed job leaves the old checkpoint or the new one.
//!
//! Tensors: `params` F32 \[P\], `adamw.moments` F32 [P, 2], `adamw.step` U32 \[1\]. Metadata:
//! `format` = [`FORMAT`], `training` = JSON `{ "config", "groups", "progress", "step" }`.
//! [`load`] checks the format, every tensor's name, shape and dtype (none missing, none
//! unexpected, values finite), the step against the metadata, and the stored config and groups
//! against the caller's; errors name the file and the tensor or field. Resuming is bit-identical
//! to not stopping: the f32 bits go to the file and come back unchanged.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::AdamWState;
use crate::error::{Error, Result};
use crate::gpu::Gpu;
use crate::kernels::optim::{AdamWConfig, ParamGroup};

/// The `format` metadata of a training checkpoint.
pub const FORMAT: &str = "hopgpu training checkpoint v1";

/// Where the data pipeline stands: the RNG seed, the epoch and the position in it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Progress {
    /// Seed of the run's random generator.
    pub seed: u64,
    /// Completed epochs.
    pub epoch: u64,
    /// Samples consumed in the current epoch.
    pub cursor: u64,
}

#[derive(Serialize, Deserialize)]
struct Meta {
    config: AdamWConfig,
    groups: Vec<ParamGroup>,
    progress: Progress,
    step: u32,
}

const PARAMS: &str = "params";
const MOMENTS: &str = "adamw.moments";
const STEP: &str = "adamw.step";

/// Writes `state` and `progress` to `path` atomically (one readback of each tensor).
pub fn save(
    path: impl AsRef<Path>,
    gpu: &Gpu,
    state: &AdamWState,
    progress: &Progress,
) -> Result<()> {
    let path = path.as_ref();
    let params = gpu.download(&state.params)?;
    let moments = gpu.download(&state.moments)?;
    let step = state.read_step(gpu)?;
    let meta = Meta {
        config: state.config,
        groups: state.groups.clone(),
        progress: *progress,
        step,
    };
    let json = serde_json::to_string(&meta)
        .map_err(|e| Error::Invalid(format!("serialising the training metadata: {e}")))?;
    let p = params.len();
    let bytes = |v: &[f32]| -> Vec<u8> { v.iter().flat_map(|x| x.to_le_bytes()).collect() };
    let data = [
        (PARAMS, safetensors::Dtype::F32, vec![p], bytes(&params)),
        (
            MOMENTS,
            safetensors::Dtype::F32,
            vec![p, 2],
            bytes(&moments),
        ),
        (
            STEP,
            safetensors::Dtype::U32,
            vec![1],
            step.to_le_bytes().to_vec(),
        ),
    ];
    let views = data
        .iter()
        .map(|(n, d, s, b)| {
            safetensors::tensor::TensorView::new(*d, s.clone(), b).map(|v| (n.to_string(), v))
        })
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| Error::Invalid(format!("building the checkpoint {}: {e}", path.display())))?;
    let mut md = HashMap::new();
    md.insert("format".to_string(), FORMAT.to_string());
    md.insert("training".to_string(), json);
    let out = safetensors::serialize(views, Some(md)).map_err(|e| {
        Error::Invalid(format!(
            "serialising the checkpoint {}: {e}",
            path.display()
        ))
    })?;
    write_atomic(path, &out)
}

/// Reads a checkpoint written by [`save`] for an optimiser of `config` and `groups` and uploads
/// its state; returns it with the saved [`Progress`]. Every problem is reported at once.
pub fn load(
    path: impl AsRef<Path>,
    gpu: &Gpu,
    config: &AdamWConfig,
    groups: &[ParamGroup],
) -> Result<(AdamWState, Progress)> {
    let path = path.as_ref();
    let source = path.display().to_string();
    let bytes = crate::io::read_file(path, u64::MAX)?;
    let st = safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::format(&source, format!("not a valid safetensors file: {e}")))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| Error::format(&source, format!("bad safetensors header: {e}")))?;
    let md = header.metadata().clone().unwrap_or_default();
    match md.get("format").map(String::as_str) {
        Some(FORMAT) => {}
        other => {
            return Err(Error::format(
                &source,
                format!("metadata `format` is {other:?}, expected {FORMAT:?}"),
            ))
        }
    }
    let meta: Meta = md
        .get("training")
        .ok_or_else(|| Error::format(&source, "metadata `training` is missing"))
        .and_then(|j| {
            serde_json::from_str(j)
                .map_err(|e| Error::format(&source, format!("metadata `training`: {e}")))
        })?;
    let mut problems = config_differences(&meta.config, config);
    if meta.groups != groups {
        problems.push(format!(
            "parameter groups differ: the file has {:?}, the optimiser {:?}",
            meta.groups, groups
        ));
    }
    let p: usize = groups.iter().map(|g| g.len).sum();
    let want = [
        (PARAMS, safetensors::Dtype::F32, vec![p]),
        (MOMENTS, safetensors::Dtype::F32, vec![p, 2]),
        (STEP, safetensors::Dtype::U32, vec![1]),
    ];
    let mut found: HashMap<&str, Vec<u8>> = HashMap::new();
    for (name, view) in st.iter() {
        let Some((n, dtype, shape)) = want.iter().find(|w| w.0 == name) else {
            problems.push(format!("unexpected tensor `{name}`"));
            continue;
        };
        if view.dtype() != *dtype || view.shape() != shape.as_slice() {
            problems.push(format!(
                "`{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                view.dtype(),
                view.shape()
            ));
            continue;
        }
        found.insert(n, view.data().to_vec());
    }
    for (n, d, s) in &want {
        if !found.contains_key(n) && st.tensor(n).is_err() {
            problems.push(format!("missing tensor `{n}` ({d:?} {s:?})"));
        }
    }
    let f32s = |b: &[u8]| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let params = found.get(PARAMS).map(|b| f32s(b));
    let moments = found.get(MOMENTS).map(|b| f32s(b));
    for (name, v) in [(PARAMS, &params), (MOMENTS, &moments)] {
        if let Some(v) = v {
            let bad = v.iter().filter(|x| !x.is_finite()).count();
            if bad > 0 {
                problems.push(format!("`{name}` holds {bad} NaN or infinite value(s)"));
            }
        }
    }
    if let Some(b) = found.get(STEP) {
        let step = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        if step != meta.step {
            problems.push(format!(
                "`{STEP}` holds {step}, the metadata says {}",
                meta.step
            ));
        }
    }
    match (params, moments) {
        (Some(params), Some(moments)) if problems.is_empty() => {
            let state = AdamWState::with_state(
                gpu,
                *config,
                groups.to_vec(),
                &params,
                &moments,
                meta.step,
            )?;
            Ok((state, meta.progress))
        }
        _ => Err(Error::Weights { source, problems }),
    }
}

/// The config fields that differ, by name.
fn config_differences(file: &AdamWConfig, want: &AdamWConfig) -> Vec<String> {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(file), serde_json::to_value(want))
    else {
        return vec!["the AdamW config cannot be compared".into()];
    };
    let mut out = Vec::new();
    for (k, va) in &a {
        let vb = b.get(k).unwrap_or(&serde_json::Value::Null);
        if va != vb {
            out.push(format!(
                "config field `{k}` is {va} in the file, {vb} in the optimiser"
            ));
        }
    }
    out
}

/// Writes `path` so that it is either its old content or all of the new.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write;
    let name = path
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("checkpoint");
    let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    let written = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(&tmp, e));
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}
