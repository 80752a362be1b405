//! The ONNX Runtime runtime (`ort`, the shared library loaded at run time): one environment per
//! process, sessions made once per graph and pooled, the KV cache passed from output to input as
//! ORT values.

mod graph;
mod library;

pub use graph::OrtGraph;
pub use library::{find_ort_library, OrtLibrarySource};

use crate::encoding::{is_identity, Encoded, EncoderInput};
use crate::error::RuntimeError;
use crate::pool::PoolGuard;
use crate::runtime::{GraphBytes, Runtime, RuntimeOptions, StepDecoder};
use crate::tensor::Tensor as HostTensor;
use graph::{f32_view, from_ort, ort_view, to_ort};
use ort::session::{Session, SessionInputValue};
use ort::value::{DynValue, Tensor};
use tisa_core::graph::{self as contract, GraphContract, DECODER_FULL_FILE, ENCODER_FILE, STEP_FILE};
use tisa_core::ModelConfig;

pub struct OrtRuntime {
    config: ModelConfig,
    memory_names: Vec<String>,
    past_names: Vec<String>,
    encoder: OrtGraph,
    step: OrtGraph,
    full: OrtGraph,
}

fn load_graph(
    contract: &GraphContract,
    bytes: &[u8],
    options: &RuntimeOptions,
    prepared: usize,
) -> Result<OrtGraph, RuntimeError> {
    OrtGraph::load(contract.file, bytes, &contract.output_names(), options, prepared)
}

impl OrtRuntime {
    pub fn load(graphs: &GraphBytes<'_>, options: &RuntimeOptions) -> Result<OrtRuntime, RuntimeError> {
        let cfg = graphs.config;
        let prepared = options.prepared.max(1);
        Ok(OrtRuntime {
            config: cfg.clone(),
            memory_names: contract::memory_names(cfg),
            past_names: contract::past_names(cfg),
            encoder: load_graph(&GraphContract::encoder(cfg), graphs.encoder, options, prepared)?,
            step: load_graph(&GraphContract::step(cfg), graphs.step, options, prepared)?,
            full: load_graph(&GraphContract::decoder_full(cfg), graphs.decoder_full, options, 1)?,
        })
    }

    fn memory_values(&self, encoded: &Encoded) -> Result<Vec<(&str, DynValue)>, RuntimeError> {
        if self.memory_names.len() != encoded.memory.len() * 2 {
            return Err(RuntimeError::new(
                STEP_FILE,
                format!(
                    "{} memory tensors, the graph takes {}",
                    encoded.memory.len() * 2,
                    self.memory_names.len()
                ),
            ));
        }
        let values = encoded.memory.iter().flat_map(|(k, v)| [k, v]);
        self.memory_names
            .iter()
            .zip(values)
            .map(|(n, t)| Ok((n.as_str(), to_ort(STEP_FILE, t)?)))
            .collect()
    }
}

impl Runtime for OrtRuntime {
    fn name(&self) -> &'static str {
        "ort"
    }

    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError> {
        let g = ENCODER_FILE;
        // Views of the request's buffers: the raster is the largest input, and ORT only reads it.
        let lidar = ort_view(g, &input.lidar_bev)?;
        let status = ort_view(g, &input.status)?;
        let camera = match (&input.camera, self.config.camera.is_some()) {
            (Some(c), true) => Some(ort_view(g, c)?),
            (None, true) => return Err(RuntimeError::new(g, "the model takes a camera image")),
            _ => None,
        };
        let mut inputs: Vec<(&str, SessionInputValue<'_>)> =
            vec![(contract::LIDAR_BEV, lidar.into()), (contract::STATUS, status.into())];
        if let Some(c) = camera {
            inputs.push((contract::CAMERA, c.into()));
        }
        let mut session = self.encoder.sessions.take()?;
        let out = self.encoder.run_with(&mut session, inputs)?;
        let ego_token = from_ort(g, &out[0])?;
        let memory = out[1..]
            .chunks(2)
            .map(|kv| Ok((from_ort(g, &kv[0])?, from_ort(g, &kv[1])?)))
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
        let empty = HostTensor::zeros(vec![batch, self.config.n_heads, 0, self.config.d_head()]);
        let past = self
            .past_names
            .iter()
            .map(|_| to_ort(STEP_FILE, &empty))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Box::new(OrtDecoder {
            graph: &self.step,
            session: self.step.sessions.take()?,
            ego: to_ort(STEP_FILE, &encoded.ego_token)?,
            memory: self.memory_values(encoded)?,
            past_names: &self.past_names,
            past,
            batch,
            past_len: 0,
            logits: None,
        }))
    }

    fn decode_full(&self, encoded: &Encoded, states: &HostTensor) -> Result<HostTensor, RuntimeError> {
        let g = DECODER_FULL_FILE;
        let ego = to_ort(g, &encoded.ego_token)?;
        let st = to_ort(g, states)?;
        let memory = self.memory_values(encoded)?;
        let mut inputs: Vec<(&str, SessionInputValue<'_>)> =
            vec![(contract::EGO_TOKEN, (&ego).into()), (contract::STATES, (&st).into())];
        inputs.extend(memory.iter().map(|(n, v)| (*n, v.into())));
        let mut session = self.full.sessions.take()?;
        let out = self.full.run_with(&mut session, inputs)?;
        from_ort(g, &out[0])
    }
}

struct OrtDecoder<'a> {
    graph: &'a OrtGraph,
    session: PoolGuard<'a, Session, RuntimeError>,
    ego: DynValue,
    memory: Vec<(&'a str, DynValue)>,
    past_names: &'a [String],
    /// The previous step's presents, fed back as they are.
    past: Vec<DynValue>,
    batch: usize,
    past_len: usize,
    logits: Option<DynValue>,
}

impl StepDecoder for OrtDecoder<'_> {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        let g = STEP_FILE;
        if states.len() != self.batch {
            return Err(RuntimeError::new(
                g,
                format!("{} states for a batch of {}", states.len(), self.batch),
            ));
        }
        let flat: Vec<f32> = states.iter().flatten().copied().collect();
        let st = Tensor::from_array((vec![self.batch, 4], flat))
            .map_err(|e| RuntimeError::new(g, e.to_string()))?
            .into_dyn();
        let mut inputs: Vec<(&str, SessionInputValue<'_>)> =
            Vec::with_capacity(2 + self.memory.len() + self.past.len());
        inputs.push((contract::EGO_TOKEN, (&self.ego).into()));
        inputs.push((contract::STATE, (&st).into()));
        inputs.extend(self.memory.iter().map(|(n, v)| (*n, v.into())));
        inputs.extend(
            self.past_names
                .iter()
                .zip(&self.past)
                .map(|(n, v)| (n.as_str(), v.into())),
        );
        let mut out = self.graph.run_with(&mut self.session, inputs)?;
        self.past = out.split_off(1);
        self.past_len += 1;
        self.logits = out.pop();
        match &self.logits {
            Some(l) => Ok(f32_view(g, l)?.1),
            None => Err(RuntimeError::new(g, "no logits")),
        }
    }

    fn past_len(&self) -> usize {
        self.past_len
    }
}
