//! Writing ONNX: the opset rules, the graph builder and one emitter per operator.

pub mod builder;
pub mod error;
pub mod ops;
pub mod opset;

pub use builder::{encode_model, Attr, Dim, Elem, GraphBuilder, ModelMeta, Value};
pub use error::BuildError;
pub use opset::{Opset, DEFAULT_OPSET, MAX_OPSET, MIN_OPSET};
