//! The tract runtime: the three graphs of the contract, each typed and decluttered once with its
//! batch and sequence axes symbolic, then run by plans specialised to the axis sizes of each call
//! (`plans`), each with a pool of states reused by every call.

mod graph;
mod plans;

pub use graph::TractGraph;
pub use plans::SpecialisedPlans;

use crate::encoding::{Encoded, EncoderInput, RowEncodings};
use crate::error::RuntimeError;
use crate::runtime::{GraphBytes, Runtime, RuntimeOptions, StepDecoder};
use crate::tensor::{gather_rows, Tensor as HostTensor};
use graph::{f32_slice, from_tract, to_tract};
use tisa_core::actions::JOINT_ACTIONS;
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
        let encodings = RowEncodings::new(encoded, rows).map_err(|m| RuntimeError::new(STEP_FILE, m))?;
        let selected = encodings.selected().map_err(|m| RuntimeError::new(STEP_FILE, m))?;
        let batch = rows.len();
        let empty = TValue::from(
            Tensor::zero::<f32>(&[batch, self.config.n_heads, 0, self.config.d_head()])
                .map_err(|e| RuntimeError::new(STEP_FILE, format!("{e:#}")))?,
        );
        let mut inputs = vec![to_tract(STEP_FILE, &selected.ego_token)?, empty.clone()];
        inputs.extend(self.memory_values(&selected)?);
        let past_at = inputs.len();
        inputs.extend(std::iter::repeat_n(empty, 2 * self.config.decoder_layers));
        Ok(Box::new(TractDecoder {
            runtime: self,
            inputs,
            past_at,
            encodings,
            rows: batch,
            batch,
            reserved: 0,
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

/// Plans a step graph must be able to hold to pad regrouped batches to powers of two: each
/// power up to 256 at each of 8 past lengths, with room to spare.
const PLANS_FOR_POWERS: usize = 96;

/// The batch a step of `rows` rows runs at after a regroup, padded with copies of the last row
/// whose logits are not read. tract specialises a plan per batch size and past length and holds
/// a bounded number of them per graph (`capacity`), so a regrouped batch must not meet a new size
/// per count of distinct prefixes. Where the graph holds many plans (a small model), the next
/// power of two (or the batch running, when it holds the rows and is no larger), at most the
/// plan's sample count `reserved`; else one row alone or `reserved`, the sizes a sampled plan met
/// before its rows were shared.
fn padded_batch(rows: usize, running: usize, reserved: usize, capacity: usize) -> usize {
    let most = rows.max(reserved);
    if rows <= 1 {
        1
    } else if capacity < PLANS_FOR_POWERS {
        most
    } else if running >= rows && running <= rows.next_power_of_two() {
        running
    } else {
        rows.next_power_of_two().min(most)
    }
}

struct TractDecoder<'a> {
    runtime: &'a TractRuntime,
    /// The step graph's inputs in contract order; the past slots are replaced by each step's
    /// presents (shared, not copied).
    inputs: Vec<TValue>,
    past_at: usize,
    /// The encoding row of each row, padding included.
    encodings: RowEncodings,
    /// The rows the caller steps.
    rows: usize,
    /// The rows the graph runs: `rows` and the padding after them.
    batch: usize,
    /// The most rows later regroups ask for ([`StepDecoder::reserve`]).
    reserved: usize,
    past_len: usize,
    logits: Option<TValue>,
    state_buf: Vec<f32>,
}

impl TractDecoder<'_> {
    /// The ego token and memory inputs from the rows' encodings (after a regroup changed them).
    fn bind_encodings(&mut self) -> Result<(), RuntimeError> {
        let encoded = self.encodings.selected().map_err(|m| RuntimeError::new(STEP_FILE, m))?;
        self.inputs[0] = to_tract(STEP_FILE, &encoded.ego_token)?;
        let memory = self.runtime.memory_values(&encoded)?;
        for (slot, value) in self.inputs[2..self.past_at].iter_mut().zip(memory) {
            *slot = value;
        }
        Ok(())
    }
}

impl StepDecoder for TractDecoder<'_> {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        let g = STEP_FILE;
        if states.len() != self.rows {
            return Err(RuntimeError::new(
                g,
                format!("{} states for a batch of {}", states.len(), self.rows),
            ));
        }
        self.state_buf.clear();
        self.state_buf.extend(states.iter().flatten());
        if let Some(last) = states.last() {
            for _ in self.rows..self.batch {
                self.state_buf.extend(last);
            }
        }
        self.inputs[1] = TValue::from(
            Tensor::from_shape(&[self.batch, 4], &self.state_buf)
                .map_err(|e| RuntimeError::new(g, format!("{e:#}")))?,
        );
        let mut out = self.runtime.step.run(&self.inputs)?;
        let presents = out.split_off(1);
        for (slot, present) in self.inputs[self.past_at..].iter_mut().zip(presents) {
            *slot = present;
        }
        self.past_len += 1;
        self.logits = out.pop();
        match &self.logits {
            Some(l) => {
                let all = f32_slice(g, l)?;
                all.get(..self.rows * JOINT_ACTIONS)
                    .ok_or_else(|| RuntimeError::new(g, format!("{} logits for {} rows", all.len(), self.rows)))
            }
            None => Err(RuntimeError::new(g, "no logits")),
        }
    }

    fn regroup(&mut self, parents: &[usize]) -> Result<(), RuntimeError> {
        let g = STEP_FILE;
        if let Some(&p) = parents.iter().find(|&&p| p >= self.rows) {
            return Err(RuntimeError::new(g, format!("row {p} of a decoder of {}", self.rows)));
        }
        let capacity = self.runtime.step.plan_capacity();
        let batch = padded_batch(parents.len(), self.batch, self.reserved, capacity);
        let mut padded = parents.to_vec();
        if let Some(&last) = parents.last() {
            padded.resize(batch, last);
        }
        for slot in &mut self.inputs[self.past_at..] {
            *slot = gather_tract_rows(g, slot, &padded)?;
        }
        if self.encodings.regroup(&padded).map_err(|m| RuntimeError::new(g, m))? {
            self.bind_encodings()?;
        }
        self.rows = parents.len();
        self.batch = padded.len();
        Ok(())
    }

    fn reserve(&mut self, rows: usize) -> Result<(), RuntimeError> {
        self.reserved = rows;
        Ok(())
    }

    fn past_len(&self) -> usize {
        self.past_len
    }
}

/// Rows `rows` of `t` along axis 0, in that order.
fn gather_tract_rows(name: &'static str, t: &TValue, rows: &[usize]) -> Result<TValue, RuntimeError> {
    let mut shape = t.shape().to_vec();
    let batch = shape.first().copied().unwrap_or(1);
    let data = gather_rows(f32_slice(name, t)?, batch, rows).map_err(|m| RuntimeError::new(name, m))?;
    if let Some(b) = shape.first_mut() {
        *b = rows.len();
    }
    Tensor::from_shape(&shape, &data)
        .map(TValue::from)
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))
}

#[cfg(test)]
mod tests {
    use super::padded_batch;

    #[test]
    fn regrouped_batches_meet_few_sizes() {
        // A graph that holds many plans: powers of two up to the sample count.
        assert_eq!(padded_batch(1, 1, 128, 200), 1);
        assert_eq!(padded_batch(14, 1, 128, 200), 16);
        assert_eq!(padded_batch(40, 16, 128, 200), 64);
        assert_eq!(padded_batch(78, 64, 128, 200), 128);
        assert_eq!(padded_batch(78, 64, 100, 200), 100);
        assert_eq!(padded_batch(100, 128, 128, 200), 128);
        assert_eq!(padded_batch(3, 128, 128, 200), 4);
        // One that holds few (a large model): one row, or every sample.
        assert_eq!(padded_batch(1, 1, 128, 16), 1);
        assert_eq!(padded_batch(0, 8, 128, 16), 1);
        assert_eq!(padded_batch(14, 1, 128, 16), 128);
        // A regroup nobody announced runs at most as it is.
        assert_eq!(padded_batch(14, 1, 0, 16), 14);
        assert_eq!(padded_batch(14, 1, 0, 200), 14);
    }
}
