//! The library's one error type. Every variant names what is at fault (a file, a tensor, a field)
//! so that a user can act on the message without reading the source.

use std::fmt;

/// Everything the library can report to its caller.
#[derive(Debug)]
pub enum Error {
    /// No GPU adapter could be found or opened.
    NoAdapter(String),
    /// The device could not be created or was lost.
    Device(String),
    /// A shader failed to parse or validate, or a pipeline could not be created.
    Shader {
        /// The kernel family (the shader file's name without `.wgsl`).
        family: String,
        /// What the parser, the validator or wgpu reported.
        message: String,
    },
    /// A tensor's shape does not match what an operation requires.
    Shape {
        /// The tensor or argument at fault, by name.
        what: String,
        /// The shape the operation requires.
        expected: String,
        /// The shape it was given.
        got: String,
    },
    /// A tensor is larger than the adapter allows for one storage binding.
    TooLarge {
        /// The tensor's name.
        tensor: String,
        /// Bytes it needs.
        bytes: u64,
        /// The adapter's limit in bytes.
        limit: u64,
        /// Which wgpu limit: `max_storage_buffer_binding_size` or `max_buffer_size`.
        limit_name: &'static str,
    },
    /// An invalid argument that is neither a shape nor a size problem.
    Invalid(String),
    /// A file could not be read or written.
    Io {
        /// The file.
        path: String,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// A file was read but its content is malformed (bad safetensors header, bad JSON, ...).
    Format {
        /// The file.
        path: String,
        /// What is wrong with its content.
        message: String,
    },
    /// Weights do not match a model: every problem found, one per line.
    Weights {
        /// Where the weights came from (a file path or a model's name).
        source: String,
        /// Every problem found (missing, unexpected, mis-shaped or non-finite tensors).
        problems: Vec<String>,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NoAdapter(m) => write!(f, "no GPU adapter: {m}"),
            Error::Device(m) => write!(f, "GPU device error: {m}"),
            Error::Shader { family, message } => write!(f, "shader `{family}`: {message}"),
            Error::Shape { what, expected, got } => {
                write!(f, "shape mismatch for {what}: expected {expected}, got {got}")
            }
            Error::TooLarge { tensor, bytes, limit, limit_name } => write!(
                f,
                "tensor `{tensor}` needs {bytes} bytes, over the adapter's {limit_name} of {limit} bytes"
            ),
            Error::Invalid(m) => write!(f, "{m}"),
            Error::Io { path, source } => write!(f, "{path}: {source}"),
            Error::Format { path, message } => write!(f, "{path}: {message}"),
            Error::Weights { source, problems } => {
                write!(f, "{source}: {} problem(s) with the weights:", problems.len())?;
                for p in problems {
                    write!(f, "\n  - {p}")?;
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for Error {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Error::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Shorthand for a shape error.
    pub fn shape(
        what: impl Into<String>,
        expected: impl Into<String>,
        got: impl Into<String>,
    ) -> Self {
        Error::Shape {
            what: what.into(),
            expected: expected.into(),
            got: got.into(),
        }
    }
    /// Shorthand for an I/O error on a path.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
    /// Shorthand for a format error on a path.
    pub fn format(path: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// Collects the problems of a configuration, one per bad field, so that every one is reported
/// at once and before anything is allocated from the numbers.
///
/// Bounds are generous (several times the largest published model) but finite, so that a
/// corrupt or hostile number (a layer count of 1e9, a width of 2⁴⁰) is refused by name instead
/// of becoming an allocation abort or an overflow.
#[derive(Debug)]
pub(crate) struct FieldCheck {
    scope: String,
    problems: Vec<String>,
}

impl FieldCheck {
    /// A check of the config called `scope` in the messages (e.g. "HOPformer config `tiny`").
    pub(crate) fn new(scope: impl Into<String>) -> FieldCheck {
        FieldCheck {
            scope: scope.into(),
            problems: Vec::new(),
        }
    }

    /// `field` must lie in `lo..=hi`.
    pub(crate) fn count(&mut self, field: &str, value: usize, lo: usize, hi: usize) -> &mut Self {
        if value < lo || value > hi {
            self.problems
                .push(format!("{field} = {value} is outside {lo}..={hi}"));
        }
        self
    }

    /// `field` must be finite and lie in `lo..=hi`.
    pub(crate) fn real(&mut self, field: &str, value: f64, lo: f64, hi: f64) -> &mut Self {
        if !(value.is_finite() && value >= lo && value <= hi) {
            self.problems.push(format!(
                "{field} = {value} is outside [{}, {}]",
                readable(lo),
                readable(hi)
            ));
        }
        self
    }

    /// `ok` must hold; `msg` says what is wrong otherwise.
    pub(crate) fn require(&mut self, ok: bool, msg: impl FnOnce() -> String) -> &mut Self {
        if !ok {
            self.problems.push(msg());
        }
        self
    }

    /// Whether nothing was found so far (later checks may rely on the fields being in range).
    pub(crate) fn ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// Merges the problems of a sub-config's check, prefixing its fields with `prefix`.
    pub(crate) fn absorb(&mut self, prefix: &str, other: FieldCheck) -> &mut Self {
        self.problems
            .extend(other.problems.into_iter().map(|p| format!("{prefix}{p}")));
        self
    }

    /// `Error::Invalid` listing every problem, or `Ok`.
    pub(crate) fn finish(self) -> Result<()> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "{}: {}",
                self.scope,
                self.problems.join("; ")
            )))
        }
    }
}

/// A bound as a person writes it: `0.999`, `1e-12`, `16384`.
fn readable(x: f64) -> String {
    if x == 0.0 || (1e-4..1e7).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}
