//! The tract runtime: each graph typed and decluttered once with its batch and sequence axes
//! symbolic, then run by plans specialised to the axis sizes of each call (`tract_plans`), each
//! with a pool of states reused by every call.

use super::tract_plans::{SpecialisedPlans, State};
use super::{Encoded, EncoderInput, Runtime, RuntimeError, RuntimeKind, RuntimeOptions, StepDecoder};
use crate::model::{GraphNames, ModelFiles};
use crate::tensor::Tensor as PlainTensor;
use tract_onnx::prelude::*;

/// One graph and the mapping between the contract's tensor order and the graph's.
struct TractGraph {
    name: &'static str,
    /// `input_order[k]`: which contract input feeds the graph's input k.
    input_order: Vec<usize>,
    /// `output_at[j]`: the graph's output position of contract output j.
    output_at: Vec<usize>,
    plans: SpecialisedPlans,
}

impl TractGraph {
    fn load(
        name: &'static str,
        bytes: &[u8],
        inputs: &[String],
        outputs: &[String],
        prepared: usize,
    ) -> Result<TractGraph, RuntimeError> {
        let err = |e: TractError| RuntimeError::new(name, format!("{e:#}"));
        // tract is built without its multithreaded matmul: one graph run uses one thread, and
        // parallelism comes from concurrent requests (`RuntimeOptions::intra_threads` is ORT's).
        let graph = tract_onnx::onnx()
            .model_for_read(&mut std::io::Cursor::new(bytes))
            .and_then(|m| m.into_typed())
            .and_then(|m| m.into_decluttered())
            .map_err(err)?;
        let mut input_order = Vec::new();
        for outlet in graph.input_outlets().map_err(err)? {
            let n = &graph.node(outlet.node).name;
            let k = inputs
                .iter()
                .position(|i| i == n)
                .ok_or_else(|| RuntimeError::new(name, format!("unexpected graph input {n:?}")))?;
            input_order.push(k);
        }
        if input_order.len() != inputs.len() {
            return Err(RuntimeError::new(
                name,
                format!("graph has {} inputs, the contract {}", input_order.len(), inputs.len()),
            ));
        }
        let graph_outputs: Vec<String> = graph
            .output_outlets()
            .map_err(err)?
            .iter()
            .map(|o| {
                graph
                    .outlet_label(*o)
                    .map(str::to_string)
                    .unwrap_or_else(|| graph.node(o.node).name.clone())
            })
            .collect();
        let mut output_at = Vec::new();
        for o in outputs {
            let j = graph_outputs.iter().position(|g| g == o).ok_or_else(|| {
                RuntimeError::new(name, format!("graph has no output {o:?} (outputs: {graph_outputs:?})"))
            })?;
            output_at.push(j);
        }
        Ok(TractGraph {
            name,
            input_order,
            output_at,
            plans: SpecialisedPlans::new(name, graph, prepared)?,
        })
    }

    /// Runs on inputs in the contract's order; returns outputs in the contract's order.
    fn run(&self, inputs: &[TValue]) -> Result<Vec<TValue>, RuntimeError> {
        let ordered: TVec<TValue> = self.input_order.iter().map(|&k| inputs[k].clone()).collect();
        let shapes: Vec<&[usize]> = ordered.iter().map(|t| t.shape()).collect();
        let plan = self.plans.get(&self.plans.sizes_of(&shapes)?)?;
        let mut state = plan.state()?;
        let mut out = State::run(&mut state, ordered).map_err(|e| RuntimeError::new(self.name, format!("{e:#}")))?;
        let mut taken: Vec<Option<TValue>> = out.drain(..).map(Some).collect();
        self.output_at
            .iter()
            .map(|&j| {
                taken
                    .get_mut(j)
                    .and_then(Option::take)
                    .ok_or_else(|| RuntimeError::new(self.name, "output missing"))
            })
            .collect()
    }
}

pub struct TractRuntime {
    names: GraphNames,
    heads: usize,
    d_head: usize,
    encoder: TractGraph,
    step: TractGraph,
    full: TractGraph,
}

fn to_tract(name: &'static str, t: &PlainTensor) -> Result<TValue, RuntimeError> {
    Tensor::from_shape(&t.shape, &t.data)
        .map(TValue::from)
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))
}

fn from_tract(name: &'static str, t: &TValue) -> Result<PlainTensor, RuntimeError> {
    let data = f32_slice(name, t)?.to_vec();
    Ok(PlainTensor {
        shape: t.shape().to_vec(),
        data,
    })
}

fn f32_slice<'t>(name: &'static str, t: &'t TValue) -> Result<&'t [f32], RuntimeError> {
    let view = t
        .try_as_plain_ram()
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))?;
    view.as_slice::<f32>()
        .map_err(|e| RuntimeError::new(name, format!("{e:#}")))
}

impl TractRuntime {
    pub fn load(model: &ModelFiles, options: &RuntimeOptions) -> Result<TractRuntime, RuntimeError> {
        let n = &model.names;
        let prepared = options.prepared.max(1);
        let rt = TractRuntime {
            names: n.clone(),
            heads: model.manifest.config.n_heads,
            d_head: model.manifest.config.d_head(),
            encoder: TractGraph::load(
                "encoder.onnx",
                &model.encoder,
                &n.encoder_inputs(),
                &n.encoder_outputs(),
                prepared,
            )?,
            step: TractGraph::load("step.onnx", &model.step, &n.step_inputs(), &n.step_outputs(), prepared)?,
            full: TractGraph::load(
                "decoder_full.onnx",
                &model.decoder_full,
                &n.full_inputs(),
                &n.full_outputs(),
                1,
            )?,
        };
        rt.warm_up(model)?;
        Ok(rt)
    }

    /// Plans one batch-1 scene of zeros, so that the batch-1 plans of the encoder and of every
    /// step exist before the first request (and a graph that cannot run fails the load).
    fn warm_up(&self, model: &ModelFiles) -> Result<(), RuntimeError> {
        let shapes = crate::inputs::input_shapes(model);
        let with_batch = |s: &[usize]| {
            let mut shape = vec![1];
            shape.extend(s);
            PlainTensor::zeros(shape)
        };
        let encoded = self.encode(&EncoderInput {
            lidar_bev: with_batch(&shapes.lidar_bev),
            camera: shapes.camera.as_deref().map(with_batch),
            status: PlainTensor::zeros(vec![1, tisa_core::STATUS_DIM]),
        })?;
        let mut decoder = self.decoder(&encoded)?;
        for _ in 0..model.manifest.horizon.steps {
            decoder.step(&[[0.0; 4]])?;
        }
        Ok(())
    }

    fn memory_values(&self, encoded: &Encoded) -> Result<Vec<TValue>, RuntimeError> {
        let mut v = Vec::with_capacity(encoded.memory.len() * 2);
        for (k, val) in &encoded.memory {
            v.push(to_tract("step.onnx", k)?);
            v.push(to_tract("step.onnx", val)?);
        }
        if v.len() != self.names.memory().len() {
            return Err(RuntimeError::new(
                "step.onnx",
                format!(
                    "{} memory tensors, the graph takes {}",
                    v.len(),
                    self.names.memory().len()
                ),
            ));
        }
        Ok(v)
    }
}

impl Runtime for TractRuntime {
    fn kind(&self) -> RuntimeKind {
        RuntimeKind::Tract
    }

    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError> {
        let g = "encoder.onnx";
        let mut inputs = vec![to_tract(g, &input.lidar_bev)?];
        if self.names.camera {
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

    fn decoder<'a>(&'a self, encoded: &Encoded) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
        let batch = encoded.batch();
        let empty = TValue::from(
            Tensor::zero::<f32>(&[batch, self.heads, 0, self.d_head])
                .map_err(|e| RuntimeError::new("step.onnx", format!("{e:#}")))?,
        );
        let mut inputs = vec![to_tract("step.onnx", &encoded.ego_token)?, empty.clone()];
        inputs.extend(self.memory_values(encoded)?);
        let past_at = inputs.len();
        inputs.extend(std::iter::repeat_n(empty, 2 * self.names.layers));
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

    fn decode_full(&self, encoded: &Encoded, states: &PlainTensor) -> Result<PlainTensor, RuntimeError> {
        let g = "decoder_full.onnx";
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
        let g = "step.onnx";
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
