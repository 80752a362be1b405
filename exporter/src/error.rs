//! Everything that can stop an export, each with a message a user can act on.

use crate::onnx::BuildError;
use tisa_runtime::{ModelError, PlanError, RuntimeError};

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("cannot load the checkpoint {path}: {message}")]
    Checkpoint { path: String, message: String },
    #[error("invalid model config: {0}")]
    Config(String),
    #[error("the graph needs parameter {path:?} (shape {shape:?}), which the checkpoint does not have")]
    MissingParameter { path: String, shape: Vec<usize> },
    #[error("parameter {path:?} has shape {found:?} in the checkpoint, but the graph needs {expected:?}")]
    ShapeMismatch {
        path: String,
        expected: Vec<usize>,
        found: Vec<usize>,
    },
    #[error("parameter {path:?} holds non-finite values (NaN or infinity)")]
    NonFinite { path: String },
    #[error("the checkpoint has parameters that no graph uses: {}", paths.join(", "))]
    UnusedParameters { paths: Vec<String> },
    #[error("parameter {path:?} is stored as {dtype}, but the exporter reads only f32")]
    DType { path: String, dtype: String },
    #[error(transparent)]
    Build(#[from] BuildError),
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("planning: {0}")]
    Plan(#[from] PlanError),
    #[error("the model directory: {0}")]
    Model(#[from] ModelError),
    #[error("the graph contract: {0}")]
    Contract(String),
    #[error("cannot write {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("parity check failed: {0}")]
    Parity(String),
}

impl ExportError {
    pub fn io(path: &std::path::Path, source: std::io::Error) -> ExportError {
        ExportError::Io {
            path: path.display().to_string(),
            source,
        }
    }
}
