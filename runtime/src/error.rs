//! Why a graph could not be loaded or run.

/// A runtime failure: which graph (or runtime) failed, and how, in the runtime's own words.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{graph}: {message}")]
pub struct RuntimeError {
    /// The graph file (`step.onnx`), or the runtime where no single graph is at fault.
    pub graph: &'static str,
    pub message: String,
}

impl RuntimeError {
    pub fn new(graph: &'static str, message: impl std::fmt::Display) -> Self {
        RuntimeError {
            graph,
            message: message.to_string(),
        }
    }
}
