//! One emitter per ONNX operator. Each takes the builder and its operand values and returns the
//! result value; where an operator's signature depends on the opset, that choice lives in its
//! emitter alone.

pub mod logic;
pub mod math;
pub mod nn;
pub mod shape;

#[cfg(test)]
pub(crate) mod testing;

pub use logic::{greater, less, where_};
pub use math::{add, div, gemm, linear, matmul, mul, pow, relu, sqrt, sub};
pub use nn::{
    conv2d, fold_batch_norm, layer_norm, layer_norm_decomposed, layer_norm_native, max_pool, reduce_mean, softmax_last,
    BatchNormParams,
};
pub use shape::{cast, concat, gather, range, reshape, reshape_dynamic, shape_of, slice, transpose, unsqueeze};
