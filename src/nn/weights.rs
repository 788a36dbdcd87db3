//! Reading weights from safetensors under the names users' checkpoints carry, and reporting
//! every missing, unexpected, mis-shaped or non-finite tensor at once.
//!
//! A [`WeightStore`] holds one file's tensors on the host (raw bytes, f32/f16/bf16, plus the
//! file's string metadata). A [`Loader`] takes tensors out of it for a model: each request
//! checks name, shape and values and records a problem instead of failing at once, returning a
//! one-element placeholder; [`Loader::finish`] then fails with all problems listed, so a model
//! is only ever used with complete, valid weights.

use std::collections::{BTreeSet, HashMap};

use crate::error::{Error, Result};
use crate::gpu::{bf16_to_f32, f16_to_f32, DType, Gpu, Tensor};

/// One tensor as stored in the file.
#[derive(Clone, Debug)]
pub struct HostTensor {
    /// Shape as stored.
    pub shape: Vec<usize>,
    /// Storage dtype (f32, f16 or bf16).
    pub dtype: DType,
    /// Little-endian element bytes.
    pub bytes: Vec<u8>,
}

impl HostTensor {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }

    /// The values widened to f32.
    pub fn to_f32(&self) -> Vec<f32> {
        match self.dtype {
            DType::F32 => self
                .bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            DType::F16 => self
                .bytes
                .chunks_exact(2)
                .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
            DType::BF16 => self
                .bytes
                .chunks_exact(2)
                .map(|c| bf16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
        }
    }
}

/// The tensors and metadata of one safetensors file.
#[derive(Clone, Debug)]
pub struct WeightStore {
    source: String,
    tensors: HashMap<String, HostTensor>,
    metadata: HashMap<String, String>,
}

impl WeightStore {
    /// Reads a safetensors file.
    pub fn open(path: impl AsRef<std::path::Path>) -> Result<WeightStore> {
        let path = path.as_ref();
        let bytes = crate::io::read_file(path, u64::MAX)?;
        Self::from_bytes(&path.display().to_string(), &bytes)
    }

    /// Parses safetensors bytes; `source` names them in errors.
    pub fn from_bytes(source: &str, bytes: &[u8]) -> Result<WeightStore> {
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| Error::format(source, format!("not a valid safetensors file: {e}")))?;
        let (_, meta) = safetensors::SafeTensors::read_metadata(bytes)
            .map_err(|e| Error::format(source, format!("bad safetensors header: {e}")))?;
        let mut tensors = HashMap::new();
        let mut problems = Vec::new();
        for (name, view) in st.iter() {
            let dtype = match view.dtype() {
                safetensors::Dtype::F32 => DType::F32,
                safetensors::Dtype::F16 => DType::F16,
                safetensors::Dtype::BF16 => DType::BF16,
                other => {
                    problems.push(format!(
                        "`{name}` is stored as {other:?}; only F32, F16 and BF16 are supported"
                    ));
                    continue;
                }
            };
            tensors.insert(
                name.to_string(),
                HostTensor {
                    shape: view.shape().to_vec(),
                    dtype,
                    bytes: view.data().to_vec(),
                },
            );
        }
        if !problems.is_empty() {
            return Err(Error::Weights {
                source: source.to_string(),
                problems,
            });
        }
        Ok(WeightStore {
            source: source.to_string(),
            tensors,
            metadata: meta.metadata().clone().unwrap_or_default(),
        })
    }

    /// A store built in memory (e.g. from another file format); `source` names it in errors.
    pub fn from_tensors(
        source: &str,
        tensors: impl IntoIterator<Item = (String, HostTensor)>,
        metadata: HashMap<String, String>,
    ) -> WeightStore {
        WeightStore {
            source: source.to_string(),
            tensors: tensors.into_iter().collect(),
            metadata,
        }
    }

    /// Takes the store apart: `(source, tensors by name, metadata)`, moving the bytes.
    pub fn into_parts(self) -> (String, HashMap<String, HostTensor>, HashMap<String, String>) {
        (self.source, self.tensors, self.metadata)
    }

    /// The file (or other source) the tensors came from.
    pub fn source(&self) -> &str {
        &self.source
    }

    /// A string from the file's metadata.
    pub fn metadata(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(String::as_str)
    }

    /// A tensor by its full name.
    pub fn get(&self, name: &str) -> Option<&HostTensor> {
        self.tensors.get(name)
    }

    /// All tensor names, sorted.
    pub fn names(&self) -> Vec<&str> {
        let mut v: Vec<&str> = self.tensors.keys().map(String::as_str).collect();
        v.sort();
        v
    }

    /// Names that start with `prefix`, sorted.
    pub fn names_with_prefix(&self, prefix: &str) -> Vec<&str> {
        self.names()
            .into_iter()
            .filter(|n| n.starts_with(prefix))
            .collect()
    }

    /// The f32 values of a tensor, failing with a precise error when absent or mis-shaped.
    pub fn f32(&self, name: &str, shape: Option<&[usize]>) -> Result<Vec<f32>> {
        let t = self.tensors.get(name).ok_or_else(|| Error::Weights {
            source: self.source.clone(),
            problems: vec![format!("missing tensor `{name}`")],
        })?;
        if let Some(s) = shape {
            if t.shape != s {
                return Err(Error::Weights {
                    source: self.source.clone(),
                    problems: vec![format!("`{name}` has shape {:?}, expected {s:?}", t.shape)],
                });
            }
        }
        Ok(t.to_f32())
    }
}

/// Takes a model's tensors out of a [`WeightStore`], collecting every problem.
pub struct Loader<'a> {
    store: &'a WeightStore,
    gpu: &'a Gpu,
    prefix: String,
    problems: Vec<String>,
    used: BTreeSet<String>,
}

impl<'a> Loader<'a> {
    /// Loads tensors named `prefix + name` (e.g. prefix `weights.` for golden cases, or `""`).
    pub fn new(gpu: &'a Gpu, store: &'a WeightStore, prefix: &str) -> Loader<'a> {
        Loader {
            store,
            gpu,
            prefix: prefix.to_string(),
            problems: Vec::new(),
            used: BTreeSet::new(),
        }
    }

    /// The device tensors are uploaded to.
    pub fn gpu(&self) -> &'a Gpu {
        self.gpu
    }

    /// Whether `name` exists (marks nothing as used).
    pub fn has(&self, name: &str) -> bool {
        self.store.get(&format!("{}{name}", self.prefix)).is_some()
    }

    /// Records a problem found by the caller (e.g. an inconsistent config).
    pub fn problem(&mut self, msg: String) {
        self.problems.push(msg);
    }

    /// Host tensor checked for presence, shape and finite values; `None` after recording why.
    pub fn host(&mut self, name: &str, shape: &[usize]) -> Option<&'a HostTensor> {
        let full = format!("{}{name}", self.prefix);
        let Some(t) = self.store.get(&full) else {
            self.problems.push(format!(
                "missing tensor `{full}` (expected shape {shape:?})"
            ));
            return None;
        };
        self.used.insert(full.clone());
        if t.shape != shape {
            self.problems.push(format!(
                "`{full}` has shape {:?}, expected {shape:?}",
                t.shape
            ));
            return None;
        }
        let bad = t.to_f32().iter().filter(|v| !v.is_finite()).count();
        if bad > 0 {
            self.problems
                .push(format!("`{full}` holds {bad} NaN or infinite value(s)"));
            return None;
        }
        Some(t)
    }

    /// f32 values on the host (placeholder zeros of the right length on a problem).
    pub fn host_f32(&mut self, name: &str, shape: &[usize]) -> Vec<f32> {
        match self.host(name, shape) {
            Some(t) => t.to_f32(),
            None => vec![0.0; shape.iter().product()],
        }
    }

    /// A small tensor (bias, norm, scale, embedding) uploaded as f32.
    pub fn f32(&mut self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let full = format!("{}{name}", self.prefix);
        match self.host(name, shape) {
            Some(t) => self.gpu.upload(&full, shape, &t.to_f32()),
            None => self.placeholder(&full),
        }
    }

    /// A matrix uploaded in its stored dtype (f16/bf16 stay half: the matmul unpacks them).
    pub fn matrix(&mut self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let full = format!("{}{name}", self.prefix);
        match self.host(name, shape) {
            Some(t) => self.gpu.upload_raw(&full, shape, t.dtype, &t.bytes),
            None => self.placeholder(&full),
        }
    }

    /// Uploads host data built by the caller (e.g. q, k, v concatenated into one matrix).
    pub fn upload_host(&mut self, name: &str, t: &HostTensor) -> Result<Tensor> {
        if self.problems.is_empty() {
            self.gpu.upload_raw(name, &t.shape, t.dtype, &t.bytes)
        } else {
            self.placeholder(name)
        }
    }

    fn placeholder(&self, name: &str) -> Result<Tensor> {
        self.gpu.upload(&format!("{name} (missing)"), &[1], &[0.0])
    }

    /// Fails with every problem at once; tensors under `prefix` that no request used are
    /// reported as unexpected (tensors outside `prefix` belong to other parts and are ignored).
    pub fn finish(self, scope: &str) -> Result<()> {
        let mut problems = self.problems;
        let full_scope = format!("{}{scope}", self.prefix);
        for name in self.store.names_with_prefix(&full_scope) {
            if !self.used.contains(name) {
                problems.push(format!("unexpected tensor `{name}`"));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Weights {
                source: self.store.source.clone(),
                problems,
            })
        }
    }
}

/// Concatenates matrices of one dtype along their first axis (e.g. q, k, v → in_proj).
pub fn concat_rows(parts: &[&HostTensor]) -> Option<HostTensor> {
    let first = parts.first()?;
    let cols: usize = first.shape[1..].iter().product();
    if parts
        .iter()
        .any(|p| p.dtype != first.dtype || p.shape[1..].iter().product::<usize>() != cols)
    {
        return None;
    }
    let rows: usize = parts.iter().map(|p| p.shape[0]).sum();
    let mut shape = first.shape.clone();
    shape[0] = rows;
    let bytes = parts.iter().flat_map(|p| p.bytes.iter().copied()).collect();
    Some(HostTensor {
        shape,
        dtype: first.dtype,
        bytes,
    })
}

/// Rows `[start, end)` of a matrix (e.g. the q or kv part of torch's packed in_proj).
pub fn slice_rows(t: &HostTensor, start: usize, end: usize) -> HostTensor {
    let cols: usize = t.shape[1..].iter().product();
    let es = t.dtype.size();
    let mut shape = t.shape.clone();
    shape[0] = end - start;
    HostTensor {
        shape,
        dtype: t.dtype,
        bytes: t.bytes[start * cols * es..end * cols * es].to_vec(),
    }
}
