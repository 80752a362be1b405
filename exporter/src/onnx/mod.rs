//! Writing ONNX: the opset rules, the graph builder and one emitter per operator.

pub mod builder;
pub mod ops;
pub mod opset;

pub use builder::{encode_model, Attr, Dim, Elem, GraphBuilder, ModelMeta, Value};
pub use opset::{Opset, DEFAULT_OPSET, MAX_OPSET, MIN_OPSET};

/// Why a graph could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    #[error("operator {op} needs opset {needed} or later, but opset {opset} was asked for{}", if context.is_empty() { String::new() } else { format!(" ({context})") })]
    OpsetTooLow {
        op: String,
        needed: i64,
        opset: i64,
        context: String,
    },
    #[error(
        "opset {opset} is newer than this exporter's operator signatures (it writes opsets {}..={max})",
        MIN_OPSET
    )]
    OpsetUnknown { opset: i64, max: i64 },
    #[error("name {0:?} is used twice in the graph")]
    DuplicateName(String),
    #[error("shape error: {0}")]
    Shape(String),
}
