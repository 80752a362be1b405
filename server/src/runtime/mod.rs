//! The runtimes that run the three graphs: tract (pure Rust, the default) and ONNX Runtime.
//!
//! A [`Runtime`] is built once per process from a verified model directory; it loads every graph
//! once. ORT keeps one session per graph with symbolic batch and sequence axes; tract optimises
//! one plan per set of axis sizes it meets (`tract_plans`), the batch-1 ones at load. Per-call
//! state (tract states, ORT sessions) lives in pools and is reused.

mod ort_lib;
mod ort_rt;
mod pool;
mod tract_plans;
mod tract_rt;

pub use ort_lib::{find_ort_library, OrtLibrarySource};
pub use ort_rt::OrtRuntime;
pub use pool::{Pool, PoolGuard};
pub use tract_rt::TractRuntime;

use crate::model::ModelFiles;
use crate::tensor::Tensor;
use std::path::PathBuf;

/// Which runtime runs the graphs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RuntimeKind {
    Tract,
    Ort,
}

impl RuntimeKind {
    pub fn name(self) -> &'static str {
        match self {
            RuntimeKind::Tract => "tract",
            RuntimeKind::Ort => "ort",
        }
    }
}

impl std::str::FromStr for RuntimeKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tract" => Ok(RuntimeKind::Tract),
            "ort" | "onnxruntime" => Ok(RuntimeKind::Ort),
            other => Err(format!("unknown runtime {other:?} (tract or ort)")),
        }
    }
}

/// A runtime failure: a graph that does not load, or a run that fails.
#[derive(Debug, thiserror::Error)]
#[error("{graph}: {message}")]
pub struct RuntimeError {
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

/// The encoder's inputs for a batch: `lidar_bev` [b, C, H, W], `camera` [b, 3, Hc, Wc] where the
/// model takes one, `status` [b, 8].
#[derive(Debug, Clone)]
pub struct EncoderInput {
    pub lidar_bev: Tensor,
    pub camera: Option<Tensor>,
    pub status: Tensor,
}

/// The encoder's outputs: `ego_token` [b, d] and, with cross-attention, the memory key and value
/// [b, heads, n_env, d_head] of every decoder layer.
#[derive(Debug, Clone)]
pub struct Encoded {
    pub ego_token: Tensor,
    pub memory: Vec<(Tensor, Tensor)>,
}

impl Encoded {
    /// The same encoding repeated for `n` samples (from a batch of 1).
    pub fn repeat_batch(&self, n: usize) -> Encoded {
        Encoded {
            ego_token: self.ego_token.repeat_batch(n),
            memory: self
                .memory
                .iter()
                .map(|(k, v)| (k.repeat_batch(n), v.repeat_batch(n)))
                .collect(),
        }
    }

    pub fn batch(&self) -> usize {
        self.ego_token.batch()
    }
}

/// One plan's decoder: the encoding bound once, the KV cache carried from step to step inside
/// the runtime's own tensors (each step's `present` becomes the next step's `past` as is).
pub trait StepDecoder {
    /// Runs one step for the whole batch: `states` holds one (x, y, v, θ) per row. Returns the
    /// logits, [batch × 8192] row-major, valid until the next call.
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError>;

    /// How many steps the cache holds.
    fn past_len(&self) -> usize;
}

/// Runs the graphs of one model.
pub trait Runtime: Send + Sync + 'static {
    fn kind(&self) -> RuntimeKind;

    /// Runs `encoder.onnx`.
    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError>;

    /// A decoder over `encoded` with an empty cache.
    fn decoder<'a>(&'a self, encoded: &Encoded) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError>;

    /// Runs `decoder_full.onnx` over `states` [b, L, 4]: logits [b, L, 8192], no cache.
    fn decode_full(&self, encoded: &Encoded, states: &Tensor) -> Result<Tensor, RuntimeError>;
}

/// How to build a runtime.
#[derive(Debug, Clone)]
pub struct RuntimeOptions {
    pub kind: RuntimeKind,
    /// Threads inside one graph run (1: parallelism comes from concurrent requests).
    pub intra_threads: usize,
    /// Prepared states / sessions per graph, made at start.
    pub prepared: usize,
    /// The ONNX Runtime shared library (`--ort-lib`).
    pub ort_lib: Option<PathBuf>,
}

impl Default for RuntimeOptions {
    fn default() -> Self {
        RuntimeOptions {
            kind: RuntimeKind::Tract,
            intra_threads: 1,
            prepared: 1,
            ort_lib: None,
        }
    }
}

/// Loads the model's graphs into the chosen runtime.
pub fn load(model: &ModelFiles, options: &RuntimeOptions) -> Result<Box<dyn Runtime>, RuntimeError> {
    match options.kind {
        RuntimeKind::Tract => Ok(Box::new(TractRuntime::load(model, options)?)),
        RuntimeKind::Ort => Ok(Box::new(OrtRuntime::load(model, options)?)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse() {
        assert_eq!("tract".parse::<RuntimeKind>(), Ok(RuntimeKind::Tract));
        assert_eq!("ort".parse::<RuntimeKind>(), Ok(RuntimeKind::Ort));
        assert!("burn".parse::<RuntimeKind>().is_err());
        assert_eq!(RuntimeKind::Ort.name(), "ort");
    }

    #[test]
    fn encoded_repeats() {
        let e = Encoded {
            ego_token: Tensor::new(vec![1, 2], vec![1.0, 2.0]).unwrap(),
            memory: vec![(Tensor::zeros(vec![1, 2, 3, 4]), Tensor::zeros(vec![1, 2, 3, 4]))],
        };
        let r = e.repeat_batch(5);
        assert_eq!(r.batch(), 5);
        assert_eq!(r.memory[0].1.shape, vec![5, 2, 3, 4]);
    }
}
