//! PyTorch checkpoints (`.ckpt`, `.pth`, `.pt` written by `torch.save`) read without Python
//! and without running any of the file's code.
//!
//! # Layout
//!
//! Since torch 1.6 `torch.save` writes a ZIP archive of *stored* (uncompressed) entries under
//! one folder whose name varies (the file's stem, or `archive`):
//!
//! * `<archive>/data.pkl` — a pickle (protocol 2) of the saved object: dicts, lists, numbers,
//!   strings, and tensors as calls of `torch._utils._rebuild_tensor_v2(storage, storage_offset,
//!   size, stride, requires_grad, backward_hooks[, metadata])`, wrapped in
//!   `torch._utils._rebuild_parameter(tensor, requires_grad, backward_hooks)` for parameters;
//!   each storage is a persistent id `('storage', torch.FloatStorage, key, location, numel)`;
//! * `<archive>/data/<key>` — each storage's raw bytes, `numel × element size`;
//! * `<archive>/byteorder` — `little` or `big` (absent in old files: little);
//! * `<archive>/version`, `.format_version`, `.storage_alignment`, `.data/serialization_id` —
//!   not needed to read the tensors.
//!
//! Tensors are rebuilt from their storage, offset, size and stride: views that are not
//! contiguous (a transpose, a strided slice) are copied out in C order, and several tensors may
//! view one storage. The result is always contiguous little-endian bytes in the storage's dtype
//! ([`TorchDtype`]: f32, f16, bf16, f64, i64, i32, i16, i8, u8, bool).
//!
//! The legacy layout (torch < 1.6, or `_use_new_zipfile_serialization=False`) — a magic-number
//! pickle, a protocol pickle, a `sys_info` pickle, the object pickle, the list of storage keys,
//! then each storage as an 8-byte element count and its bytes — is read as well.
//!
//! # Why no code can run
//!
//! The pickle goes through [`crate::io::pickle`], which never imports or calls anything: it
//! records the names a pickle refers to and builds data nodes. Here it accepts, as opaque
//! [`Node::Call`]s, exactly the tensor rebuilders above (and `torch._tensor._rebuild_from_type_v2`
//! around them), `collections.OrderedDict` as a dict, and as plain names the storage classes
//! (`torch.FloatStorage`, `HalfStorage`, `BFloat16Storage`, `DoubleStorage`, `LongStorage`,
//! `IntStorage`, `ShortStorage`, `CharStorage`, `ByteStorage`, `BoolStorage`) and the dtypes
//! `torch.float32` etc. Checkpoints also carry things such as Lightning's `hyper_parameters`
//! (an `argparse.Namespace`, an `AttributeDict`, yacs' `CfgNode` in HaMeR's and WiLoR's): every
//! other name is read as an *inert class* ([`crate::io::pickle::Allow::inert_classes`]) —
//! its instances are records of the class name, arguments, state and (for a dict subclass)
//! items, never constructed or called. They may sit beside the tensors, and only become an
//! error where a tensor is expected (e.g. a tensor built by a rebuilder this reader does not
//! know). Instances of *list* subclasses are not read.
//!
//! # What comes out
//!
//! [`load`] gives a [`TorchCheckpoint`]: the tensors under their dotted key paths (nested dicts
//! and lists flattened with `.`; when the root is a dict with a `state_dict` — Lightning's
//! layout — only that dict is read and the `state_dict.` prefix is dropped), the scalar values
//! beside them (`epoch`, `global_step`, `hyper_parameters.lr`, …) as text, and the key paths of
//! values skipped. [`TorchCheckpoint::into_weight_store`] turns it into the crate's
//! [`WeightStore`] exactly as a safetensors file of the same tensors would load, and
//! [`open_weights`] opens either format.

mod zip;

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use crate::error::{Error, Result};
use crate::gpu::DType;
use crate::io::pickle::{Allow, Node, NodeId, Pickle};
use crate::nn::{HostTensor, WeightStore};

/// Largest checkpoint file read (it is read whole): 64 GiB.
pub const MAX_CHECKPOINT_FILE_BYTES: u64 = 64 << 30;

/// Element types of torch storages that this reader reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TorchDtype {
    /// `torch.float32` (`FloatStorage`).
    F32,
    /// `torch.float16` (`HalfStorage`).
    F16,
    /// `torch.bfloat16` (`BFloat16Storage`).
    BF16,
    /// `torch.float64` (`DoubleStorage`).
    F64,
    /// `torch.int64` (`LongStorage`).
    I64,
    /// `torch.int32` (`IntStorage`).
    I32,
    /// `torch.int16` (`ShortStorage`).
    I16,
    /// `torch.int8` (`CharStorage`).
    I8,
    /// `torch.uint8` (`ByteStorage`).
    U8,
    /// `torch.bool` (`BoolStorage`), one byte per element.
    Bool,
}

/// Storage classes and their element types.
const STORAGES: [(&str, TorchDtype); 10] = [
    ("torch.FloatStorage", TorchDtype::F32),
    ("torch.HalfStorage", TorchDtype::F16),
    ("torch.BFloat16Storage", TorchDtype::BF16),
    ("torch.DoubleStorage", TorchDtype::F64),
    ("torch.LongStorage", TorchDtype::I64),
    ("torch.IntStorage", TorchDtype::I32),
    ("torch.ShortStorage", TorchDtype::I16),
    ("torch.CharStorage", TorchDtype::I8),
    ("torch.ByteStorage", TorchDtype::U8),
    ("torch.BoolStorage", TorchDtype::Bool),
];

const REBUILD_V2: &str = "torch._utils._rebuild_tensor_v2";
const REBUILD_V1: &str = "torch._utils._rebuild_tensor";
const REBUILD_PARAMETER: &str = "torch._utils._rebuild_parameter";
const REBUILD_PARAMETER_STATE: &str = "torch._utils._rebuild_parameter_with_state";
const REBUILD_FROM_TYPE: &str = "torch._tensor._rebuild_from_type_v2";

impl TorchDtype {
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            TorchDtype::I8 | TorchDtype::U8 | TorchDtype::Bool => 1,
            TorchDtype::F16 | TorchDtype::BF16 | TorchDtype::I16 => 2,
            TorchDtype::F32 | TorchDtype::I32 => 4,
            TorchDtype::F64 | TorchDtype::I64 => 8,
        }
    }

    /// torch's name (`float32`, `bfloat16`, `int64`, `bool`, …).
    pub fn name(self) -> &'static str {
        match self {
            TorchDtype::F32 => "float32",
            TorchDtype::F16 => "float16",
            TorchDtype::BF16 => "bfloat16",
            TorchDtype::F64 => "float64",
            TorchDtype::I64 => "int64",
            TorchDtype::I32 => "int32",
            TorchDtype::I16 => "int16",
            TorchDtype::I8 => "int8",
            TorchDtype::U8 => "uint8",
            TorchDtype::Bool => "bool",
        }
    }

    /// The element type of a storage class (`torch.FloatStorage` → F32).
    pub fn from_storage_class(class: &str) -> Option<TorchDtype> {
        STORAGES.iter().find(|(n, _)| *n == class).map(|&(_, d)| d)
    }

    /// The crate's GPU dtype, for the three that models load (f32, f16, bf16).
    pub fn gpu(self) -> Option<DType> {
        match self {
            TorchDtype::F32 => Some(DType::F32),
            TorchDtype::F16 => Some(DType::F16),
            TorchDtype::BF16 => Some(DType::BF16),
            _ => None,
        }
    }
}

impl std::fmt::Display for TorchDtype {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One tensor of a checkpoint, contiguous.
#[derive(Clone, Debug, PartialEq)]
pub struct TorchTensor {
    /// Element type (the storage's).
    pub dtype: TorchDtype,
    /// Dimensions; empty for a 0-dimensional tensor.
    pub shape: Vec<usize>,
    /// `shape.product() × dtype.size()` bytes, little-endian, C order.
    pub data: Vec<u8>,
}

impl TorchTensor {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
}

/// What [`load`] read from a checkpoint.
#[derive(Clone, Debug, Default)]
pub struct TorchCheckpoint {
    /// The file, as named in errors.
    pub source: String,
    /// The tensors under their dotted key paths (`state_dict.` dropped, see the module docs).
    pub tensors: BTreeMap<String, TorchTensor>,
    /// Numbers, strings and bools beside the tensors (`epoch`, `global_step`,
    /// `hyper_parameters.lr`, …), as text.
    pub info: BTreeMap<String, String>,
    /// Values in the tensors' tree that are neither tensors nor containers, by key path and
    /// what they are (an opaque `argparse.Namespace`, a number, `None`, …).
    pub skipped: Vec<(String, String)>,
}

impl TorchCheckpoint {
    /// Removes the tensors that models cannot load (anything but f32, f16 and bf16 — e.g.
    /// BatchNorm's int64 `num_batches_tracked`) and returns their names.
    pub fn retain_floats(&mut self) -> Vec<String> {
        let drop: Vec<String> = self
            .tensors
            .iter()
            .filter(|(_, t)| t.dtype.gpu().is_none())
            .map(|(k, _)| k.clone())
            .collect();
        for k in &drop {
            self.tensors.remove(k);
        }
        drop
    }

    /// The crate's weight store, exactly as a safetensors file of the same tensors loads
    /// ([`WeightStore::from_bytes`]): f32, f16 and bf16 tensors keep their bytes; a tensor of
    /// any other dtype is an error naming it, all of them at once (see
    /// [`TorchCheckpoint::retain_floats`]). [`TorchCheckpoint::info`] becomes the metadata.
    pub fn into_weight_store(self) -> Result<WeightStore> {
        let problems: Vec<String> = self
            .tensors
            .iter()
            .filter(|(_, t)| t.dtype.gpu().is_none())
            .map(|(k, t)| {
                format!(
                    "`{k}` is stored as {}; only float32, float16 and bfloat16 are supported \
                     (TorchCheckpoint::retain_floats drops the others)",
                    t.dtype
                )
            })
            .collect();
        if !problems.is_empty() {
            return Err(Error::Weights {
                source: self.source,
                problems,
            });
        }
        let tensors = self.tensors.into_iter().filter_map(|(k, t)| {
            Some((
                k,
                HostTensor {
                    dtype: t.dtype.gpu()?,
                    shape: t.shape,
                    bytes: t.data,
                },
            ))
        });
        let metadata: HashMap<String, String> = self.info.into_iter().collect();
        Ok(WeightStore::from_tensors(&self.source, tensors, metadata))
    }
}

/// Reads a checkpoint written by `torch.save` (zip or legacy layout).
pub fn load(path: impl AsRef<Path>) -> Result<TorchCheckpoint> {
    let path = path.as_ref();
    let bytes = super::read_file(path, MAX_CHECKPOINT_FILE_BYTES)?;
    from_bytes(&path.display().to_string(), &bytes)
}

/// Opens weights for a model from either a safetensors file or a torch checkpoint, told apart
/// by their first bytes; a checkpoint's non-float tensors are refused as in
/// [`TorchCheckpoint::into_weight_store`].
pub fn open_weights(path: impl AsRef<Path>) -> Result<WeightStore> {
    let path = path.as_ref();
    let bytes = super::read_file(path, MAX_CHECKPOINT_FILE_BYTES)?;
    let source = path.display().to_string();
    if is_checkpoint(&bytes) {
        from_bytes(&source, &bytes)?.into_weight_store()
    } else {
        WeightStore::from_bytes(&source, &bytes)
    }
}

/// Whether `bytes` start like a torch checkpoint (a zip archive, or the legacy layout's
/// magic-number pickle).
pub fn is_checkpoint(bytes: &[u8]) -> bool {
    bytes.starts_with(b"PK\x03\x04") || bytes.starts_with(LEGACY_MAGIC)
}

/// The legacy layout's first pickle: protocol 2, `LONG1` of 10 bytes holding
/// 0x1950a86a20f9469cfc6c, `STOP`.
const LEGACY_MAGIC: &[u8] = b"\x80\x02\x8a\x0a\x6c\xfc\x9c\x46\xf9\x20\x6a\xa8\x50\x19.";

/// Parses checkpoint bytes; `source` names them in errors.
pub fn from_bytes(source: &str, bytes: &[u8]) -> Result<TorchCheckpoint> {
    if bytes.starts_with(LEGACY_MAGIC) {
        return legacy(source, bytes);
    }
    if !bytes.starts_with(b"PK") {
        return Err(Error::format(
            source,
            if bytes.starts_with(b"\x80") {
                "a pickle but not a torch checkpoint (no zip archive, no legacy magic number); \
                 use hopgpu::io::pickle for plain pickles"
            } else {
                "not a torch checkpoint: neither a zip archive (torch ≥ 1.6) nor the legacy \
                 torch.save layout"
            },
        ));
    }
    let z = zip::Zip::open(source, bytes)?;
    let pkl = z
        .entries
        .iter()
        .find(|e| {
            e.name
                .strip_suffix("/data.pkl")
                .is_some_and(|p| !p.is_empty() && !p.contains('/'))
        })
        .ok_or_else(|| {
            Error::format(
                source,
                "a zip archive without `<archive>/data.pkl`: not written by torch.save",
            )
        })?;
    let prefix = pkl.name.trim_end_matches("data.pkl").to_string();
    let big_endian = match z.find(&format!("{prefix}byteorder")) {
        None => false,
        Some(e) => match z.read(e)? {
            b"little" => false,
            b"big" => true,
            other => {
                return Err(Error::format(
                    source,
                    format!(
                        "`{prefix}byteorder` says {:?}, not `little` or `big`",
                        String::from_utf8_lossy(other)
                    ),
                ))
            }
        },
    };
    let pkl_source = format!("{source} (entry {})", pkl.name);
    let pickle = parse(&pkl_source, z.read(pkl)?, 0)?;
    let storage = |key: &str| -> Result<&[u8]> {
        let name = format!("{prefix}data/{key}");
        match z.find(&name) {
            Some(e) => z.read(e),
            None => Err(Error::format(
                source,
                format!("storage entry `{name}` is missing from the archive"),
            )),
        }
    };
    Reader {
        source,
        p: &pickle,
        storage: &storage,
        big_endian,
        visits: 0,
        out_bytes: 0,
        out_limit: out_limit(bytes.len()),
    }
    .checkpoint()
}

/// Largest total of tensor bytes rebuilt from a file of `len` bytes: tensors may view one
/// storage several times (tied weights), or repeat it with stride 0, but a file cannot make
/// the reader allocate without bound.
fn out_limit(len: usize) -> usize {
    len.saturating_mul(8).saturating_add(1 << 28)
}

/// Names the reader accepts beyond plain data.
fn allow() -> Allow {
    let mut globals: Vec<String> = STORAGES.iter().map(|(n, _)| n.to_string()).collect();
    for d in [
        "float32", "float", "float16", "half", "bfloat16", "float64", "double", "int64", "long",
        "int32", "int", "int16", "short", "int8", "uint8", "bool",
    ] {
        globals.push(format!("torch.{d}"));
    }
    globals.push("torch.UntypedStorage".into());
    Allow {
        calls: [
            REBUILD_V2,
            REBUILD_V1,
            REBUILD_PARAMETER,
            REBUILD_PARAMETER_STATE,
            REBUILD_FROM_TYPE,
        ]
        .iter()
        .map(|s| s.to_string())
        .collect(),
        globals,
        // Checkpoints carry objects of no interest beside the tensors (Lightning's
        // `argparse.Namespace`, yacs' `CfgNode`): read as inert records, never run.
        inert_classes: true,
    }
}

/// Parses the pickle at `offset` with [`allow`]: the tensor rebuilders and storage names it
/// knows, and every other name as an inert class ([`Allow::inert_classes`]) — an
/// `argparse.Namespace` or a dict subclass such as yacs' `CfgNode` (its items kept) — that is
/// never called.
fn parse(source: &str, bytes: &[u8], offset: usize) -> Result<Pickle> {
    Pickle::parse_at(source, bytes, offset, &allow())
}

/// Most values visited while flattening (a pickle's shared nodes could otherwise make the
/// walk exponential).
const MAX_VISITS: usize = 1 << 24;
/// Deepest nesting followed.
const MAX_DEPTH: usize = 64;

struct Reader<'a> {
    source: &'a str,
    p: &'a Pickle,
    storage: &'a dyn Fn(&str) -> Result<&'a [u8]>,
    big_endian: bool,
    visits: usize,
    out_bytes: usize,
    out_limit: usize,
}

/// A dict's or list's entries with their keys as text (string keys as they are, numbers
/// printed), or `None` for other nodes.
fn children(p: &Pickle, id: NodeId) -> Option<Vec<(String, NodeId)>> {
    let keyed = |items: &[(NodeId, NodeId)]| {
        items
            .iter()
            .map(|&(k, v)| {
                let key = p
                    .str(k)
                    .or_else(|| p.int(k).map(|i| i.to_string()))
                    .unwrap_or_else(|| format!("<{}>", short_kind(p.node(k))));
                (key, v)
            })
            .collect()
    };
    match p.node(id) {
        Node::Dict(items) => Some(keyed(items)),
        // A dict subclass's instance (yacs' `CfgNode`): its items.
        Node::Object { items, .. } if !items.is_empty() => Some(keyed(items)),
        Node::List(v) | Node::Tuple(v) => Some(
            v.iter()
                .enumerate()
                .map(|(i, &c)| (i.to_string(), c))
                .collect(),
        ),
        _ => None,
    }
}

fn short_kind(n: &Node) -> String {
    match n {
        Node::Call { func, .. } => format!("an opaque `{func}`"),
        Node::Object { class, .. } => format!("an opaque `{class}`"),
        Node::Global(g) => format!("the name `{g}`"),
        Node::Persistent(_) => "a bare storage".into(),
        Node::None => "None".into(),
        Node::Bool(_) => "a bool".into(),
        Node::Int(_) => "an int".into(),
        Node::Float(_) => "a float".into(),
        Node::Str(_) => "a string".into(),
        Node::Bytes(_) => "bytes".into(),
        Node::Set(_) => "a set".into(),
        Node::Array(_) => "a numpy array".into(),
        Node::Dtype(_) => "a numpy dtype".into(),
        Node::List(_) | Node::Tuple(_) | Node::Dict(_) => "a container".into(),
    }
}

fn join(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_string()
    } else {
        format!("{prefix}.{key}")
    }
}

impl Reader<'_> {
    fn err(&self, key: &str, what: impl std::fmt::Display) -> Error {
        Error::format(self.source, format!("tensor `{key}`: {what}"))
    }

    fn checkpoint(mut self) -> Result<TorchCheckpoint> {
        let mut ck = TorchCheckpoint {
            source: self.source.to_string(),
            ..Default::default()
        };
        let root = self.p.root;
        let state_dict = self
            .p
            .get(root, "state_dict")
            .filter(|&s| matches!(self.p.node(s), Node::Dict(_)));
        match state_dict {
            Some(sd) => {
                self.walk(sd, "", 0, &mut ck)?;
                for (k, v) in children(self.p, root).unwrap_or_default() {
                    if k != "state_dict" {
                        self.scalars(v, &k, 0, &mut ck.info)?;
                    }
                }
            }
            None => self.walk(root, "", 0, &mut ck)?,
        }
        Ok(ck)
    }

    fn visit(&mut self, key: &str) -> Result<()> {
        self.visits += 1;
        if self.visits > MAX_VISITS {
            return Err(Error::format(
                self.source,
                format!("more than {MAX_VISITS} values to visit (at `{key}`)"),
            ));
        }
        Ok(())
    }

    /// Collects tensors under `id`, flattening containers.
    fn walk(
        &mut self,
        id: NodeId,
        key: &str,
        depth: usize,
        ck: &mut TorchCheckpoint,
    ) -> Result<()> {
        self.visit(key)?;
        if depth > MAX_DEPTH {
            return Err(Error::format(
                self.source,
                format!("`{key}` nests deeper than {MAX_DEPTH} levels"),
            ));
        }
        if let Some(t) = self.tensor(id, key)? {
            if ck.tensors.insert(key.to_string(), t).is_some() {
                return Err(self.err(key, "two values flatten to this name"));
            }
            return Ok(());
        }
        if let Some(items) = children(self.p, id) {
            for (k, v) in items {
                // A module's state_dict keeps its version numbers in `_metadata`.
                if k == "_metadata" && matches!(self.p.node(v), Node::Dict(_)) {
                    continue;
                }
                self.walk(v, &join(key, &k), depth + 1, ck)?;
            }
            return Ok(());
        }
        match self.p.node(id) {
            Node::Str(s) => {
                ck.info.insert(key.to_string(), s.clone());
            }
            Node::Int(i) => {
                ck.info.insert(key.to_string(), i.to_string());
            }
            Node::Float(x) => {
                ck.info.insert(key.to_string(), x.to_string());
            }
            Node::Bool(b) => {
                ck.info
                    .insert(key.to_string(), if *b { "True" } else { "False" }.into());
            }
            // Anything torch builds that is not a known tensor rebuilder (an inert record).
            Node::Call { func, .. } | Node::Object { class: func, .. }
                if func.starts_with("torch.") =>
            {
                return Err(self.err(
                    key,
                    format!("built by `{func}`, which this reader does not rebuild"),
                ))
            }
            n => ck.skipped.push((key.to_string(), short_kind(n))),
        }
        Ok(())
    }

    /// Scalars beside the state dict, flattened; containers and opaque objects' state dicts
    /// are followed (an `argparse.Namespace`'s fields).
    fn scalars(
        &mut self,
        id: NodeId,
        key: &str,
        depth: usize,
        info: &mut BTreeMap<String, String>,
    ) -> Result<()> {
        self.visit(key)?;
        if depth > 8 {
            return Ok(());
        }
        let node = self.p.node(id);
        let text = match node {
            Node::Str(s) => Some(s.clone()),
            Node::Int(i) => Some(i.to_string()),
            Node::Float(x) => Some(x.to_string()),
            Node::Bool(b) => Some(if *b { "True" } else { "False" }.to_string()),
            _ => None,
        };
        if let Some(t) = text {
            info.insert(key.to_string(), t);
            return Ok(());
        }
        let inner = match node {
            Node::Dict(_) => Some(id),
            Node::Object { items, .. } if !items.is_empty() => Some(id),
            Node::Object { state, .. } | Node::Call { state, .. } => *state,
            _ => None,
        };
        if let Some(items) = inner.and_then(|i| match self.p.node(i) {
            Node::Dict(_) | Node::Object { .. } => children(self.p, i),
            _ => None,
        }) {
            for (k, v) in items {
                self.scalars(v, &join(key, &k), depth + 1, info)?;
            }
        }
        Ok(())
    }

    /// The tensor a node stands for, `None` when it is not one.
    fn tensor(&mut self, id: NodeId, key: &str) -> Result<Option<TorchTensor>> {
        let (func, args) = match self.p.node(id) {
            Node::Call { func, args, .. } => (func.as_str(), args.clone()),
            _ => return Ok(None),
        };
        match func {
            REBUILD_V2 | REBUILD_V1 => self.rebuild(&args, key).map(Some),
            REBUILD_PARAMETER | REBUILD_PARAMETER_STATE => {
                let data = *args
                    .first()
                    .ok_or_else(|| self.err(key, format!("`{func}` without its tensor")))?;
                match self.tensor(data, key)? {
                    Some(t) => Ok(Some(t)),
                    None => Err(self.err(
                        key,
                        format!(
                            "a parameter whose data is {}, not a tensor",
                            short_kind(self.p.node(data))
                        ),
                    )),
                }
            }
            REBUILD_FROM_TYPE => {
                // (func, new_type, args, state): func(*args), then the subclass is set.
                let inner = args.first().map(|&f| self.p.node(f));
                let inner_args = args.get(2).and_then(|&a| self.p.items(a));
                match (inner, inner_args) {
                    (Some(Node::Global(f)), Some(a)) if f == REBUILD_V2 || f == REBUILD_V1 => {
                        let a = a.to_vec();
                        self.rebuild(&a, key).map(Some)
                    }
                    _ => Err(self.err(
                        key,
                        format!("`{func}` around something other than `{REBUILD_V2}`"),
                    )),
                }
            }
            _ => Ok(None),
        }
    }

    /// `_rebuild_tensor_v2(storage, storage_offset, size, stride, …)`.
    fn rebuild(&mut self, args: &[NodeId], key: &str) -> Result<TorchTensor> {
        if args.len() < 4 {
            return Err(self.err(key, format!("the rebuilder has {} arguments", args.len())));
        }
        let p = self.p;
        let pid = match p.node(args[0]) {
            Node::Persistent(pid) => *pid,
            n => {
                return Err(self.err(
                    key,
                    format!("its storage is {}, not a storage reference", short_kind(n)),
                ))
            }
        };
        let (dtype, storage_key, numel) = self.storage_ref(pid, key)?;
        let storage =
            (self.storage)(&storage_key).map_err(|e| self.err(key, format!("its storage: {e}")))?;
        let offset = p
            .int(args[1])
            .and_then(|o| usize::try_from(o).ok())
            .ok_or_else(|| self.err(key, "the storage offset is not a non-negative integer"))?;
        let dims = |id: NodeId, what: &str| -> Result<Vec<usize>> {
            p.items(id)
                .and_then(|v| {
                    v.iter()
                        .map(|&d| p.int(d).and_then(|d| usize::try_from(d).ok()))
                        .collect::<Option<Vec<usize>>>()
                })
                .ok_or_else(|| self.err(key, format!("its {what} is not a tuple of sizes")))
        };
        let shape = dims(args[2], "size")?;
        let stride = dims(args[3], "stride")?;
        if shape.len() != stride.len() {
            return Err(self.err(
                key,
                format!("size {shape:?} and stride {stride:?} have different lengths"),
            ));
        }
        let esize = dtype.size();
        if storage.len() % esize != 0 {
            return Err(self.err(
                key,
                format!(
                    "storage `{storage_key}` has {} bytes, not a whole number of {dtype} elements",
                    storage.len()
                ),
            ));
        }
        if let Some(n) = numel.filter(|&n| n as u128 * esize as u128 != storage.len() as u128) {
            return Err(self.err(
                key,
                format!(
                    "storage `{storage_key}` holds {} bytes, its reference says {n} {dtype} \
                     elements",
                    storage.len()
                ),
            ));
        }
        let data = view(storage, esize, offset, &shape, &stride, self.big_endian).map_err(|m| {
            self.err(
                key,
                format!(
                    "{m} (storage `{storage_key}` of {} {dtype} elements, offset {offset}, \
                     size {shape:?}, stride {stride:?})",
                    storage.len() / esize
                ),
            )
        })?;
        self.out_bytes = self.out_bytes.saturating_add(data.len());
        if self.out_bytes > self.out_limit {
            return Err(self.err(
                key,
                format!(
                    "the tensors add up to more than {} bytes, far more than the file holds \
                     (stride-0 views repeated without bound?)",
                    self.out_limit
                ),
            ));
        }
        Ok(TorchTensor { dtype, shape, data })
    }

    /// `('storage', storage_type, key, location, numel)` → (element type, key, numel).
    fn storage_ref(&self, pid: NodeId, key: &str) -> Result<(TorchDtype, String, Option<i64>)> {
        let p = self.p;
        let items = p
            .items(pid)
            .ok_or_else(|| self.err(key, "its persistent id is not a tuple"))?;
        if items.len() < 3 || p.str(items[0]).as_deref() != Some("storage") {
            return Err(self.err(
                key,
                "its persistent id is not ('storage', type, key, location, numel)",
            ));
        }
        let dtype = match p.node(items[1]) {
            Node::Global(class) => TorchDtype::from_storage_class(class).ok_or_else(|| {
                self.err(
                    key,
                    format!(
                        "storage type `{class}` is not read (float32/16, bfloat16, float64, \
                         int64/32/16/8, uint8 and bool are)"
                    ),
                )
            })?,
            n => {
                return Err(self.err(
                    key,
                    format!("its storage type is {}, not a name", short_kind(n)),
                ))
            }
        };
        let skey = p
            .str(items[2])
            .or_else(|| p.int(items[2]).map(|i| i.to_string()))
            .ok_or_else(|| self.err(key, "its storage key is not a string"))?;
        if skey.contains('/') || skey.contains("..") {
            return Err(self.err(key, format!("storage key `{skey}` is not a plain name")));
        }
        // The legacy layout's sixth field marks a storage that is a view of another (torch
        // < 0.4); its offset would be lost.
        if items
            .get(5)
            .is_some_and(|&v| !matches!(p.node(v), Node::None))
        {
            return Err(self.err(
                key,
                format!(
                    "storage `{skey}` is a view of another storage (legacy view_metadata),                      which is not read: load the file in Python and save it again"
                ),
            ));
        }
        let numel = items.get(4).and_then(|&n| p.int(n));
        Ok((dtype, skey, numel))
    }
}

/// The elements of a strided view of `storage`, contiguous and little-endian; errors say what
/// is out of range.
fn view(
    storage: &[u8],
    esize: usize,
    offset: usize,
    shape: &[usize],
    stride: &[usize],
    big_endian: bool,
) -> std::result::Result<Vec<u8>, String> {
    let numel = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&n| n <= crate::io::pickle::MAX_ELEMENTS)
        .ok_or("too many elements")?;
    let total = storage.len() / esize;
    if numel == 0 {
        if offset > total {
            return Err("the offset is past the end of the storage".into());
        }
        return Ok(Vec::new());
    }
    let last = shape
        .iter()
        .zip(stride)
        .try_fold(offset, |a, (&d, &s)| {
            (d - 1).checked_mul(s).and_then(|x| a.checked_add(x))
        })
        .ok_or("the view's extent overflows")?;
    if last >= total {
        return Err(format!(
            "the view reaches element {last}, past the end of the storage"
        ));
    }
    // A dimension of one element never moves: its stride (any number) is irrelevant.
    let stride: Vec<usize> = shape
        .iter()
        .zip(stride)
        .map(|(&d, &s)| if d == 1 { 0 } else { s })
        .collect();
    // Contiguous: strides are C order's wherever a dimension has more than one element.
    let mut want = 1usize;
    let mut contiguous = true;
    for (&d, &s) in shape.iter().zip(&stride).rev() {
        if d != 1 && s != want {
            contiguous = false;
        }
        want *= d;
    }
    let mut out = if contiguous {
        storage[offset * esize..(offset + numel) * esize].to_vec()
    } else {
        let mut out = Vec::with_capacity(numel * esize);
        let mut idx = vec![0usize; shape.len()];
        let mut at = offset;
        for _ in 0..numel {
            out.extend_from_slice(&storage[at * esize..(at + 1) * esize]);
            // Odometer over the dimensions, last fastest.
            for d in (0..shape.len()).rev() {
                idx[d] += 1;
                at += stride[d];
                if idx[d] < shape[d] {
                    break;
                }
                at -= stride[d] * shape[d];
                idx[d] = 0;
            }
        }
        out
    };
    if big_endian && esize > 1 {
        for c in out.chunks_exact_mut(esize) {
            c.reverse();
        }
    }
    Ok(out)
}

/// The legacy (pre-1.6) layout: magic, protocol and sys_info pickles, the object pickle, the
/// storage-key list pickle, then each storage as a little-endian u64 element count and bytes.
fn legacy(source: &str, bytes: &[u8]) -> Result<TorchCheckpoint> {
    let proto = parse(source, bytes, LEGACY_MAGIC.len())?;
    if proto.int(proto.root) != Some(1001) {
        return Err(Error::format(
            source,
            "legacy torch.save layout with an unknown protocol version (1001 is read); load \
             it in Python and save it again with torch.save (torch ≥ 1.6 writes the zip layout)",
        ));
    }
    let sys = parse(source, bytes, proto.end)?;
    if let Some(le) = sys.get(sys.root, "little_endian") {
        if sys.int(le) == Some(0) {
            return Err(Error::format(
                source,
                "a big-endian legacy checkpoint; save it again with torch ≥ 1.6",
            ));
        }
    }
    let main = parse(source, bytes, sys.end)?;
    let keys_p = parse(source, bytes, main.end)?;
    let keys: Vec<String> = keys_p
        .items(keys_p.root)
        .ok_or_else(|| Error::format(source, "legacy layout: the storage-key list is not a list"))?
        .iter()
        .map(|&k| keys_p.str(k))
        .collect::<Option<_>>()
        .ok_or_else(|| Error::format(source, "legacy layout: a storage key is not a string"))?;
    // Each storage's element size comes from the persistent ids that name it.
    let mut sizes: HashMap<String, usize> = HashMap::new();
    collect_storage_sizes(&main, main.root, 0, &mut sizes, &mut 0);
    let mut storages: HashMap<String, &[u8]> = HashMap::new();
    let mut at = keys_p.end;
    for k in &keys {
        let cut = || {
            Error::format(
                source,
                format!("legacy layout: storage `{k}` at byte {at} runs past the end (truncated?)"),
            )
        };
        let n = bytes
            .get(at..at + 8)
            .map(|s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
            .ok_or_else(cut)?;
        let esize = *sizes.get(k).ok_or_else(|| {
            Error::format(
                source,
                format!("legacy layout: storage `{k}` is listed but no tensor names its type"),
            )
        })?;
        let len = usize::try_from(n)
            .ok()
            .and_then(|n| n.checked_mul(esize))
            .ok_or_else(cut)?;
        let start = at + 8;
        let data = start
            .checked_add(len)
            .and_then(|e| bytes.get(start..e))
            .ok_or_else(cut)?;
        storages.insert(k.clone(), data);
        at = start + len;
    }
    let storage = |key: &str| -> Result<&[u8]> {
        storages.get(key).copied().ok_or_else(|| {
            Error::format(
                source,
                format!("legacy layout: storage `{key}` is missing from the file"),
            )
        })
    };
    Reader {
        source,
        p: &main,
        storage: &storage,
        big_endian: false,
        visits: 0,
        out_bytes: 0,
        out_limit: out_limit(bytes.len()),
    }
    .checkpoint()
}

/// Element sizes of the storages that persistent ids name (legacy layout).
fn collect_storage_sizes(
    p: &Pickle,
    id: NodeId,
    depth: usize,
    out: &mut HashMap<String, usize>,
    visits: &mut usize,
) {
    *visits += 1;
    if depth > MAX_DEPTH || *visits > MAX_VISITS {
        return;
    }
    let next: Vec<NodeId> = match p.node(id) {
        Node::Persistent(pid) => {
            if let Some(items) = p.items(*pid) {
                if let (Some(Node::Global(class)), Some(k)) = (
                    items.get(1).map(|&c| p.node(c)),
                    items.get(2).and_then(|&k| p.str(k)),
                ) {
                    if let Some(d) = TorchDtype::from_storage_class(class) {
                        out.insert(k, d.size());
                    }
                }
            }
            return;
        }
        Node::Dict(items) => items.iter().map(|&(_, v)| v).collect(),
        Node::List(v) | Node::Tuple(v) => v.clone(),
        Node::Call { args, state, .. } => args.iter().copied().chain(*state).collect(),
        Node::Object {
            args, state, items, ..
        } => args
            .iter()
            .copied()
            .chain(*state)
            .chain(items.iter().map(|&(_, v)| v))
            .collect(),
        _ => return,
    };
    for n in next {
        collect_storage_sizes(p, n, depth + 1, out, visits);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torch_views_copy_out_strided_elements_in_c_order() {
        let storage: Vec<u8> = (0u8..12).collect();
        // A 3×4 matrix's transpose: size (4, 3), stride (1, 4).
        let t = view(&storage, 1, 0, &[4, 3], &[1, 4], false).unwrap();
        assert_eq!(t, [0, 4, 8, 1, 5, 9, 2, 6, 10, 3, 7, 11]);
        // Every other column of row 1.
        assert_eq!(view(&storage, 1, 4, &[2], &[2], false).unwrap(), [4, 6]);
        // Contiguous with an offset, and a 0-d tensor.
        assert_eq!(view(&storage, 1, 10, &[2], &[1], false).unwrap(), [10, 11]);
        assert_eq!(view(&storage, 1, 3, &[], &[], false).unwrap(), [3]);
        // Big-endian elements are swapped.
        assert_eq!(
            view(&storage, 2, 1, &[2], &[1], true).unwrap(),
            [3, 2, 5, 4]
        );
        // Out of range.
        let e = view(&storage, 1, 0, &[4, 3], &[1, 5], false).unwrap_err();
        assert!(e.contains("past the end"), "{e}");
        assert!(view(&storage, 1, 0, &[2], &[usize::MAX], false).is_err());
        assert!(view(&storage, 1, 13, &[0], &[1], false).is_err());
        assert!(view(&storage, 1, 0, &[1 << 40, 1 << 40], &[0, 0], false).is_err());
        // A one-element dimension's stride does not matter, however large.
        let t = view(&storage, 1, 1, &[2, 1, 3], &[4, usize::MAX, 1], false).unwrap();
        assert_eq!(t, [1, 2, 3, 5, 6, 7]);
        let t = view(&storage, 1, 0, &[3, 1], &[4, usize::MAX], false).unwrap();
        assert_eq!(t, [0, 4, 8]);
    }
}
