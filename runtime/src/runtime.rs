//! What the plan loop asks of a way to run the model: encode a batch of scenes once, then step a
//! decoder that carries its own KV cache. tract and ONNX Runtime implement it over the exported
//! graphs (this crate), burn over the trainer's model (`tisa_trainer::infer`), so the same loop,
//! the same sampling and the same kinematics plan in all three.

use crate::encoding::{Encoded, EncoderInput};
use crate::error::RuntimeError;
use crate::tensor::Tensor;

/// One plan's decoder: the encoding bound once, the KV cache carried from step to step inside the
/// runtime's own tensors (each step's `present` becomes the next step's `past` as it is).
pub trait StepDecoder {
    /// Runs one step for every row: `states` holds one (x, y, v, θ) per row. Returns the logits,
    /// [rows × 8192] row-major, valid until the next call.
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError>;

    /// From the next step on, row j continues row `parents[j]` of the last step (its cache and
    /// the encoding row it read), so `parents.len()` rows run; a row may be continued by several
    /// or by none. The plan loop calls it so that rows whose actions agree so far run once, and
    /// to drop the rows of scenes it has stopped sampling.
    fn regroup(&mut self, parents: &[usize]) -> Result<(), RuntimeError>;

    /// Says that later regroups ask for at most `rows` rows, so that a decoder can size what it
    /// repeats per row once instead of growing it (ORT's encoding buffers). Changes no result.
    fn reserve(&mut self, rows: usize) -> Result<(), RuntimeError> {
        let _ = rows;
        Ok(())
    }

    /// How many steps the cache holds.
    fn past_len(&self) -> usize;
}

/// Runs the model's three graphs (or, for burn, the model itself).
pub trait Runtime: Send + Sync {
    /// The runtime's name in replies, metrics and parity records: `tract`, `ort`, `burn`.
    fn name(&self) -> &'static str;

    /// Encodes a batch of scenes (`encoder.onnx`).
    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError>;

    /// A decoder with an empty cache whose row i continues row `rows[i]` of `encoded` (a scene's
    /// samples share its encoding; the runtime repeats it in its own tensors).
    fn decoder<'a>(&'a self, encoded: &Encoded, rows: &[usize]) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError>;

    /// Runs `decoder_full.onnx` over `states` [b, L, 4]: logits [b, L, 8192], no cache.
    fn decode_full(&self, encoded: &Encoded, states: &Tensor) -> Result<Tensor, RuntimeError>;
}

/// Which runtime runs the exported graphs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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

/// How to build a runtime.
#[derive(Debug, Clone)]
pub struct RuntimeOptions {
    pub kind: RuntimeKind,
    /// Threads inside one graph run (ORT; tract runs a graph on one thread). 1: parallelism
    /// comes from concurrent plans, and results do not depend on the machine.
    pub intra_threads: usize,
    /// Prepared states (tract) / sessions (ORT) per graph, made at load.
    pub prepared: usize,
    /// The ONNX Runtime shared library (`--ort-lib`); else `ORT_DYLIB_PATH`, else a `.venv`.
    pub ort_lib: Option<std::path::PathBuf>,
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

/// The serialised graphs of one model and the config they were built from.
#[derive(Debug, Clone, Copy)]
pub struct GraphBytes<'a> {
    pub config: &'a tisa_core::ModelConfig,
    pub encoder: &'a [u8],
    pub step: &'a [u8],
    pub decoder_full: &'a [u8],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_parse() {
        assert_eq!("tract".parse::<RuntimeKind>(), Ok(RuntimeKind::Tract));
        assert_eq!("ort".parse::<RuntimeKind>(), Ok(RuntimeKind::Ort));
        assert!("burn".parse::<RuntimeKind>().unwrap_err().contains("tract or ort"));
        assert_eq!(RuntimeKind::Ort.name(), "ort");
    }
}
