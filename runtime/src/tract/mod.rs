//! The tract runtime: the three graphs of the contract, each typed and decluttered once with its
//! batch and sequence axes symbolic, then run by plans specialised to the axis sizes of each call
//! (`plans`), each with a pool of states reused by every call.

mod graph;
mod plans;

pub use graph::TractGraph;
pub use plans::SpecialisedPlans;

use crate::encoding::{is_identity, Encoded, EncoderInput};
use crate::error::RuntimeError;
use crate::runtime::{GraphBytes, Runtime, RuntimeOptions, StepDecoder};
use crate::tensor::Tensor as HostTensor;
use graph::{f32_slice, from_tract, to_tract};
use tisa_core::graph::{GraphContract, DECODER_FULL_FILE, ENCODER_FILE, STEP_FILE};
use tisa_core::ModelConfig;
use tract_onnx::prelude::*;

pub struct TractRuntime {
    config: ModelConfig,
    encoder: TractGraph,
    step: TractGraph,
    full: TractGraph,
}

/// Loads one graph of the contract.
fn load_graph(contract: &GraphContract, bytes: &[u8], prepared: usize) -> Result<TractGraph, RuntimeError> {
    TractGraph::load(
        contract.file,
        bytes,
        &contract.input_names(),
        &contract.output_names(),
        prepared,
    )
}

impl TractRuntime {
    pub fn load(graphs: &GraphBytes<'_>, options: &RuntimeOptions) -> Result<TractRuntime, RuntimeError> {
        let cfg = graphs.config;
        let prepared = options.prepared.max(1);
        let rt = TractRuntime {
            config: cfg.clone(),
            encoder: load_graph(&GraphContract::encoder(cfg), graphs.encoder, prepared)?,
            step: load_graph(&GraphContract::step(cfg), graphs.step, prepared)?,
            full: load_graph(&GraphContract::decoder_full(cfg), graphs.decoder_full, 1)?,
        };
        rt.warm_up()?;
        Ok(rt)
    }

    /// Plans one batch-1 scene of zeros, so that the batch-1 plans of the encoder and of every
    /// step exist before the first call (and a graph that cannot run fails the load).
    fn warm_up(&self) -> Result<(), RuntimeError> {
        let encoded = self.encode(&EncoderInput::zeros(&self.config, 1))?;
        let mut decoder = self.decoder(&encoded, &[0])?;
        for _ in 0..self.config.horizon.steps {
            decoder.step(&[[0.0; 4]])?;
        }
        Ok(())
    }

    fn memory_values(&self, encoded: &Encoded) -> Result<Vec<TValue>, RuntimeError> {
        let expected = tisa_core::graph::memory_names(&self.config).len();
        if encoded.memory.len() * 2 != expected {
            return Err(RuntimeError::new(
                STEP_FILE,
                format!(
                    "{} memory tensors, the graph takes {expected}",
                    encoded.memory.len() * 2
                ),
            ));
        }
        let mut v = Vec::with_capacity(expected);
        for (k, val) in &encoded.memory {
            v.push(to_tract(STEP_FILE, k)?);
            v.push(to_tract(STEP_FILE, val)?);
        }
        Ok(v)
    }
}

impl Runtime for TractRuntime {
    fn name(&self) -> &'static str {
        "tract"
    }

    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError> {
        let g = ENCODER_FILE;
        let mut inputs = vec![to_tract(g, &input.lidar_bev)?];
        if self.config.camera.is_some() {
            let cam = input
                .camera
                .as_ref()
                .ok_or_else(|| RuntimeError::new(g, "the model takes a camera image"))?;
            inputs.push(to_tract(g, cam)?);
        }
        inputs.push(to_tract(g, &input.status)?);
        let out = self.encoder.run(&inputs)?;
        let ego_token = from_tract(g, &out[0])?;
        let memory = out[1..]
            .chunks(2)
            .map(|kv| Ok((from_tract(g, &kv[0])?, from_tract(g, &kv[1])?)))
            .collect::<Result<Vec<_>, RuntimeError>>()?;
        Ok(Encoded { ego_token, memory })
    }

    fn decoder<'a>(&'a self, encoded: &Encoded, rows: &[usize]) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
        let picked;
        let encoded = if is_identity(rows, encoded.batch()) {
            encoded
        } else {
            picked = encoded.select_rows(rows).map_err(|m| RuntimeError::new(STEP_FILE, m))?;
            &picked
        };
        let batch = encoded.batch();
        let empty = TValue::from(
            Tensor::zero::<f32>(&[batch, self.config.n_heads, 0, self.config.d_head()])
                .map_err(|e| RuntimeError::new(STEP_FILE, format!("{e:#}")))?,
        );
        let mut inputs = vec![to_tract(STEP_FILE, &encoded.ego_token)?, empty.clone()];
        inputs.extend(self.memory_values(encoded)?);
        let past_at = inputs.len();
        inputs.extend(std::iter::repeat_n(empty, 2 * self.config.decoder_layers));
        Ok(Box::new(TractDecoder {
            graph: &self.step,
            inputs,
            past_at,
            batch,
            past_len: 0,
            logits: None,
            state_buf: Vec::new(),
        }))
    }

    fn decode_full(&self, encoded: &Encoded, states: &HostTensor) -> Result<HostTensor, RuntimeError> {
        let g = DECODER_FULL_FILE;
        let mut inputs = vec![to_tract(g, &encoded.ego_token)?, to_tract(g, states)?];
        inputs.extend(self.memory_values(encoded)?);
        let out = self.full.run(&inputs)?;
        from_tract(g, &out[0])
    }
}

struct TractDecoder<'a> {
    graph: &'a TractGraph,
    /// The step graph's inputs in contract order; the past slots are replaced by each step's
    /// presents (shared, not copied).
    inputs: Vec<TValue>,
    past_at: usize,
    batch: usize,
    past_len: usize,
    logits: Option<TValue>,
    state_buf: Vec<f32>,
}

impl StepDecoder for TractDecoder<'_> {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        let g = STEP_FILE;
        if states.len() != self.batch {
            return Err(RuntimeError::new(
                g,
                format!("{} states for a batch of {}", states.len(), self.batch),
            ));
        }
        self.state_buf.clear();
        self.state_buf.extend(states.iter().flatten());
        self.inputs[1] = TValue::from(
            Tensor::from_shape(&[self.batch, 4], &self.state_buf)
                .map_err(|e| RuntimeError::new(g, format!("{e:#}")))?,
        );
        let mut out = self.graph.run(&self.inputs)?;
        let presents = out.split_off(1);
        for (slot, present) in self.inputs[self.past_at..].iter_mut().zip(presents) {
            *slot = present;
        }
        self.past_len += 1;
        self.logits = out.pop();
        match &self.logits {
            Some(l) => f32_slice(g, l),
            None => Err(RuntimeError::new(g, "no logits")),
        }
    }

    fn past_len(&self) -> usize {
        self.past_len
    }
}
