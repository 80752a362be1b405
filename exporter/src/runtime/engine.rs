//! One interface over the three ways to run the model: burn (the reference), tract and ONNX
//! Runtime (the exported graphs). Inputs and outputs are named as in the graphs.

use super::{BurnModel, Named, OrtModel, RuntimeError, TensorF32, TractModel};

/// The exported graphs loaded in one runtime.
pub struct Graphs<M> {
    pub encoder: M,
    pub step: M,
    pub decoder_full: M,
}

pub enum Engine<'m> {
    Burn(BurnModel<'m>),
    Tract(Graphs<TractModel>),
    Ort(Graphs<OrtModel>),
}

impl Engine<'_> {
    pub fn name(&self) -> &'static str {
        match self {
            Engine::Burn(_) => "burn",
            Engine::Tract(_) => "tract",
            Engine::Ort(_) => "onnxruntime",
        }
    }

    /// Loads the three graphs in tract.
    pub fn tract(encoder: &[u8], step: &[u8], decoder_full: &[u8]) -> Result<Engine<'static>, RuntimeError> {
        Ok(Engine::Tract(Graphs {
            encoder: TractModel::load(encoder)?,
            step: TractModel::load(step)?,
            decoder_full: TractModel::load(decoder_full)?,
        }))
    }

    /// Loads the three graphs in ONNX Runtime.
    pub fn ort(encoder: &[u8], step: &[u8], decoder_full: &[u8]) -> Result<Engine<'static>, RuntimeError> {
        Ok(Engine::Ort(Graphs {
            encoder: OrtModel::load(encoder)?,
            step: OrtModel::load(step)?,
            decoder_full: OrtModel::load(decoder_full)?,
        }))
    }

    pub fn encode(&mut self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        match self {
            Engine::Burn(m) => m.encode(given),
            Engine::Tract(g) => g.encoder.run(given),
            Engine::Ort(g) => g.encoder.run(given),
        }
    }

    pub fn step(&mut self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        match self {
            Engine::Burn(m) => m.step(given),
            Engine::Tract(g) => g.step.run(given),
            Engine::Ort(g) => g.step.run(given),
        }
    }

    pub fn decode_full(&mut self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        match self {
            Engine::Burn(m) => m.decode_full(given),
            Engine::Tract(g) => g.decoder_full.run(given),
            Engine::Ort(g) => g.decoder_full.run(given),
        }
    }
}

/// The tensor called `name` in `named`.
pub fn find<'a>(named: &'a [(String, TensorF32)], name: &str) -> Result<&'a TensorF32, RuntimeError> {
    named
        .iter()
        .find(|(k, _)| k == name)
        .map(|(_, t)| t)
        .ok_or_else(|| RuntimeError::Failed {
            runtime: "engine",
            message: format!("no tensor named {name}"),
        })
}
