//! Why a graph could not be built.

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BuildError {
    #[error("operator {op} needs opset {needed} or later, but opset {opset} was asked for{}", if context.is_empty() { String::new() } else { format!(" ({context})") })]
    OpsetTooLow {
        op: String,
        needed: i64,
        opset: i64,
        context: String,
    },
    #[error("opset {opset} is newer than this exporter's operator signatures (it writes opsets {min}..={max})")]
    OpsetUnknown { opset: i64, min: i64, max: i64 },
    #[error("name {0:?} is used twice in the graph")]
    DuplicateName(String),
    #[error("shape error: {0}")]
    Shape(String),
}
