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
    Shader { family: String, message: String },
    /// A tensor's shape does not match what an operation requires.
    Shape {
        what: String,
        expected: String,
        got: String,
    },
    /// A tensor is larger than the adapter allows for one storage binding.
    TooLarge {
        tensor: String,
        bytes: u64,
        limit: u64,
        limit_name: &'static str,
    },
    /// An invalid argument that is neither a shape nor a size problem.
    Invalid(String),
    /// A file could not be read or written.
    Io {
        path: String,
        source: std::io::Error,
    },
    /// A file was read but its content is malformed (bad safetensors header, bad JSON, ...).
    Format { path: String, message: String },
    /// Weights do not match a model: every problem found, one per line.
    Weights {
        source: String,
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
