//! The ONNX Runtime runtime (`ort`, loaded dynamically): one environment per process, sessions
//! made once per graph and pooled, the KV cache passed from output to input as ORT values.

use super::pool::{Pool, PoolGuard};
use super::{find_ort_library, Encoded, EncoderInput, Runtime, RuntimeError, RuntimeKind, RuntimeOptions, StepDecoder};
use crate::model::{GraphNames, ModelFiles};
use crate::tensor::Tensor as PlainTensor;
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{Session, SessionInputValue};
use ort::value::{DynValue, Tensor};
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

/// The process's ONNX Runtime environment and the library it came from (ORT allows one).
static ENVIRONMENT: OnceLock<Result<(Environment, PathBuf), String>> = OnceLock::new();

fn environment(options: &RuntimeOptions) -> Result<&'static Environment, RuntimeError> {
    let result = ENVIRONMENT.get_or_init(|| {
        let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
        let env_var = std::env::var("ORT_DYLIB_PATH").ok();
        let (path, _) = find_ort_library(options.ort_lib.as_deref(), env_var.as_deref(), &cwd)?;
        let builder =
            ort::init_from(&path).map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", path.display()))?;
        let env = builder
            .with_name("tisa-server")
            .build()
            .map_err(|e| format!("ONNX Runtime environment: {e}"))?;
        Ok((env, path))
    });
    match result {
        Ok((env, _)) => Ok(env),
        Err(e) => Err(RuntimeError::new("onnxruntime", e)),
    }
}

struct OrtGraph {
    name: &'static str,
    outputs: Vec<String>,
    sessions: Pool<Session, RuntimeError>,
}

impl OrtGraph {
    fn load(
        name: &'static str,
        bytes: &[u8],
        outputs: &[String],
        env: &'static Environment,
        options: &RuntimeOptions,
        prepared: usize,
    ) -> Result<OrtGraph, RuntimeError> {
        let bytes = Arc::new(bytes.to_vec());
        let threads = options.intra_threads.max(1);
        let factory = move || -> Result<Session, RuntimeError> {
            let err = |e: ort::Error<ort::session::builder::SessionBuilder>| RuntimeError::new(name, e.to_string());
            Session::builder(env)
                .map_err(|e| RuntimeError::new(name, e.to_string()))?
                .with_optimization_level(GraphOptimizationLevel::Level3)
                .map_err(err)?
                .with_intra_threads(threads)
                .map_err(err)?
                .commit_from_memory(&bytes)
                .map_err(|e| RuntimeError::new(name, e.to_string()))
        };
        // Always make one now, so that a graph ORT cannot load fails at start.
        let sessions = Pool::new(prepared.max(1), factory)?;
        {
            let s = sessions.take()?;
            for o in outputs {
                if !s.outputs().iter().any(|x| x.name() == o) {
                    return Err(RuntimeError::new(name, format!("graph has no output {o:?}")));
                }
            }
        }
        Ok(OrtGraph {
            name,
            outputs: outputs.to_vec(),
            sessions,
        })
    }

    /// Runs `inputs` (name, value) on `session`; returns the outputs in the contract's order.
    fn run_with(
        &self,
        session: &mut Session,
        inputs: Vec<(&str, SessionInputValue<'_>)>,
    ) -> Result<Vec<DynValue>, RuntimeError> {
        let mut out = session
            .run(inputs)
            .map_err(|e| RuntimeError::new(self.name, e.to_string()))?;
        self.outputs
            .iter()
            .map(|o| {
                out.remove(o.as_str())
                    .ok_or_else(|| RuntimeError::new(self.name, format!("no output {o:?}")))
            })
            .collect()
    }
}

pub struct OrtRuntime {
    names: GraphNames,
    heads: usize,
    d_head: usize,
    encoder: OrtGraph,
    step: OrtGraph,
    full: OrtGraph,
}

fn to_ort(name: &'static str, t: &PlainTensor) -> Result<DynValue, RuntimeError> {
    Tensor::from_array((t.shape.clone(), t.data.clone()))
        .map(|t| t.into_dyn())
        .map_err(|e| RuntimeError::new(name, e.to_string()))
}

fn f32_view<'v>(name: &'static str, v: &'v DynValue) -> Result<(Vec<usize>, &'v [f32]), RuntimeError> {
    let (shape, data) = v
        .try_extract_tensor::<f32>()
        .map_err(|e| RuntimeError::new(name, e.to_string()))?;
    Ok((shape.iter().map(|&d| d.max(0) as usize).collect(), data))
}

fn from_ort(name: &'static str, v: &DynValue) -> Result<PlainTensor, RuntimeError> {
    let (shape, data) = f32_view(name, v)?;
    Ok(PlainTensor {
        shape,
        data: data.to_vec(),
    })
}

impl OrtRuntime {
    pub fn load(model: &ModelFiles, options: &RuntimeOptions) -> Result<OrtRuntime, RuntimeError> {
        let env = environment(options)?;
        let n = &model.names;
        let prepared = options.prepared.max(1);
        Ok(OrtRuntime {
            names: n.clone(),
            heads: model.manifest.config.n_heads,
            d_head: model.manifest.config.d_head(),
            encoder: OrtGraph::load(
                "encoder.onnx",
                &model.encoder,
                &n.encoder_outputs(),
                env,
                options,
                prepared,
            )?,
            step: OrtGraph::load("step.onnx", &model.step, &n.step_outputs(), env, options, prepared)?,
            full: OrtGraph::load(
                "decoder_full.onnx",
                &model.decoder_full,
                &n.full_outputs(),
                env,
                options,
                1,
            )?,
        })
    }

    fn memory_values(&self, encoded: &Encoded) -> Result<Vec<(String, DynValue)>, RuntimeError> {
        let names = self.names.memory();
        if names.len() != encoded.memory.len() * 2 {
            return Err(RuntimeError::new(
                "step.onnx",
                format!(
                    "{} memory tensors, the graph takes {}",
                    encoded.memory.len() * 2,
                    names.len()
                ),
            ));
        }
        let values = encoded.memory.iter().flat_map(|(k, v)| [k, v]);
        names
            .into_iter()
            .zip(values)
            .map(|(n, t)| Ok((n, to_ort("step.onnx", t)?)))
            .collect()
    }
}

impl Runtime for OrtRuntime {
    fn kind(&self) -> RuntimeKind {
        RuntimeKind::Ort
    }

    fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError> {
        let g = "encoder.onnx";
        let lidar = to_ort(g, &input.lidar_bev)?;
        let status = to_ort(g, &input.status)?;
        let camera = match (&input.camera, self.names.camera) {
            (Some(c), true) => Some(to_ort(g, c)?),
            (None, true) => return Err(RuntimeError::new(g, "the model takes a camera image")),
            _ => None,
        };
        let mut inputs: Vec<(&str, SessionInputValue<'_>)> = vec![
            (crate::model::LIDAR_BEV, (&lidar).into()),
            (crate::model::STATUS, (&status).into()),
        ];
        if let Some(c) = &camera {
            inputs.push((crate::model::CAMERA, c.into()));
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

    fn decoder<'a>(&'a self, encoded: &Encoded) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
        let batch = encoded.batch();
        let g = "step.onnx";
        let empty = || to_ort(g, &PlainTensor::zeros(vec![batch, self.heads, 0, self.d_head]));
        let past_names: Vec<String> = (0..self.names.layers)
            .flat_map(|i| [GraphNames::past_key(i), GraphNames::past_value(i)])
            .collect();
        let past = past_names.iter().map(|_| empty()).collect::<Result<Vec<_>, _>>()?;
        Ok(Box::new(OrtDecoder {
            graph: &self.step,
            session: self.step.sessions.take()?,
            ego: to_ort(g, &encoded.ego_token)?,
            memory: self.memory_values(encoded)?,
            past_names,
            past,
            batch,
            past_len: 0,
            logits: None,
        }))
    }

    fn decode_full(&self, encoded: &Encoded, states: &PlainTensor) -> Result<PlainTensor, RuntimeError> {
        let g = "decoder_full.onnx";
        let ego = to_ort(g, &encoded.ego_token)?;
        let st = to_ort(g, states)?;
        let memory = self.memory_values(encoded)?;
        let mut inputs: Vec<(&str, SessionInputValue<'_>)> = vec![
            (crate::model::EGO_TOKEN, (&ego).into()),
            (crate::model::STATES, (&st).into()),
        ];
        inputs.extend(memory.iter().map(|(n, v)| (n.as_str(), v.into())));
        let mut session = self.full.sessions.take()?;
        let out = self.full.run_with(&mut session, inputs)?;
        from_ort(g, &out[0])
    }
}

struct OrtDecoder<'a> {
    graph: &'a OrtGraph,
    session: PoolGuard<'a, Session, RuntimeError>,
    ego: DynValue,
    memory: Vec<(String, DynValue)>,
    past_names: Vec<String>,
    /// The previous step's presents, fed back as they are.
    past: Vec<DynValue>,
    batch: usize,
    past_len: usize,
    logits: Option<DynValue>,
}

impl StepDecoder for OrtDecoder<'_> {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        let g = "step.onnx";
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
        inputs.push((crate::model::EGO_TOKEN, (&self.ego).into()));
        inputs.push((crate::model::STATE, (&st).into()));
        inputs.extend(self.memory.iter().map(|(n, v)| (n.as_str(), v.into())));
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
