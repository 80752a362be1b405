//! The ONNX Runtime runtime (`ort`, the shared library loaded at run time): one environment per
//! process, sessions made once per graph and pooled, the KV cache passed from output to input as
//! ORT values.

mod decoder;
mod graph;
mod library;

pub use graph::OrtGraph;
pub use library::{find_ort_library, OrtLibrarySource};

use crate::encoding::{Encoded, EncoderInput, RowEncodings};
use crate::error::RuntimeError;
use crate::runtime::{GraphBytes, Runtime, RuntimeOptions, StepDecoder};
use crate::tensor::Tensor as HostTensor;
use decoder::{BoundEncoding, OrtDecoder};
use graph::{from_ort, ort_view, to_ort};
use ort::session::SessionInputValue;
use ort::value::DynValue;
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

    /// The encoding holds the memory tensors the step graph takes.
    fn check_memory(&self, encoded: &Encoded) -> Result<(), RuntimeError> {
        if self.memory_names.len() == encoded.memory.len() * 2 {
            return Ok(());
        }
        Err(RuntimeError::new(
            STEP_FILE,
            format!(
                "{} memory tensors, the graph takes {}",
                encoded.memory.len() * 2,
                self.memory_names.len()
            ),
        ))
    }

    fn memory_values(&self, encoded: &Encoded) -> Result<Vec<(&str, DynValue)>, RuntimeError> {
        self.check_memory(encoded)?;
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
        self.check_memory(encoded)?;
        let encodings = RowEncodings::new(encoded, rows).map_err(|m| RuntimeError::new(STEP_FILE, m))?;
        let bound = BoundEncoding::new(&encodings)?;
        let empty = HostTensor::zeros(vec![rows.len(), self.config.n_heads, 0, self.config.d_head()]);
        let past = self
            .past_names
            .iter()
            .map(|_| to_ort(STEP_FILE, &empty))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Box::new(OrtDecoder {
            graph: &self.step,
            session: self.step.sessions.take()?,
            memory_names: &self.memory_names,
            past_names: &self.past_names,
            encodings,
            bound,
            past,
            rows: rows.len(),
            reserved: 0,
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
