//! Running exported graphs: a plain f32 tensor type, and the two runtimes the server uses —
//! tract (pure Rust) and ONNX Runtime (through `ort`, loading the shared library at run time).

pub mod burn_ref;
pub mod engine;
pub mod ort_rt;
pub mod tensor;
pub mod tract_rt;

pub use burn_ref::BurnModel;
pub use engine::{find, Engine};
pub use ort_rt::{ort_library_path, OrtModel};
pub use tensor::TensorF32;
pub use tract_rt::TractModel;

/// Named tensors, in a graph's input or output order.
pub type Named = Vec<(String, TensorF32)>;

/// Why a graph could not be loaded or run.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    #[error("{runtime}: {message}")]
    Failed { runtime: &'static str, message: String },
    #[error("graph input {0:?} was not given")]
    MissingInput(String),
    #[error("the graph bytes are not a valid ONNX model: {0}")]
    Decode(String),
    #[error("ONNX Runtime library not found (set ORT_DYLIB_PATH to libonnxruntime.so; tried {tried})")]
    OrtLibraryMissing { tried: String },
}

/// Reads the ordered input and output names of a serialised model.
pub(crate) fn io_names(bytes: &[u8]) -> Result<(Vec<String>, Vec<String>), RuntimeError> {
    use prost::Message;
    let m = tract_onnx::pb::ModelProto::decode(bytes).map_err(|e| RuntimeError::Decode(e.to_string()))?;
    let g = m
        .graph
        .ok_or_else(|| RuntimeError::Decode("the model has no graph".into()))?;
    Ok((
        g.input.into_iter().map(|v| v.name).collect(),
        g.output.into_iter().map(|v| v.name).collect(),
    ))
}

/// Picks the graph's inputs, in its order, out of `given`.
pub(crate) fn ordered<'a>(
    names: &[String],
    given: &'a [(String, TensorF32)],
) -> Result<Vec<&'a TensorF32>, RuntimeError> {
    names
        .iter()
        .map(|n| {
            given
                .iter()
                .find(|(k, _)| k == n)
                .map(|(_, t)| t)
                .ok_or_else(|| RuntimeError::MissingInput(n.clone()))
        })
        .collect()
}
