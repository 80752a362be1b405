//! One ONNX graph in ONNX Runtime: sessions made once and pooled, run with named inputs, outputs
//! returned in the caller's order. The process has one ORT environment, made on first use from
//! the library [`find_ort_library`](super::find_ort_library) resolves.

use super::library::find_ort_library;
use crate::error::RuntimeError;
use crate::pool::Pool;
use crate::runtime::RuntimeOptions;
use crate::tensor::Tensor as HostTensor;
use ort::environment::Environment;
use ort::session::builder::GraphOptimizationLevel;
use ort::session::{Session, SessionInputValue};
use ort::value::{DynValue, Tensor, TensorRef};
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

/// The process's ONNX Runtime environment and the library it came from. ORT allows one per
/// process, so every runtime, the server's and the exporter's parity check alike, shares it; the
/// first load decides the library (a later `--ort-lib` cannot change it).
static ENVIRONMENT: OnceLock<Result<(Environment, PathBuf), String>> = OnceLock::new();

fn environment(options: &RuntimeOptions) -> Result<&'static Environment, RuntimeError> {
    let result = ENVIRONMENT.get_or_init(|| {
        let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
        let env_var = std::env::var("ORT_DYLIB_PATH").ok();
        let (path, _) = find_ort_library(options.ort_lib.as_deref(), env_var.as_deref(), &cwd)?;
        let builder =
            ort::init_from(&path).map_err(|e| format!("cannot load ONNX Runtime from {}: {e}", path.display()))?;
        let env = builder
            .with_name("tisa-runtime")
            .with_telemetry(false)
            .build()
            .map_err(|e| format!("ONNX Runtime environment: {e}"))?;
        Ok((env, path))
    });
    match result {
        Ok((env, _)) => Ok(env),
        Err(e) => Err(RuntimeError::new("onnxruntime", e)),
    }
}

pub struct OrtGraph {
    pub(super) name: &'static str,
    outputs: Vec<String>,
    pub(super) sessions: Pool<Session, RuntimeError>,
}

impl OrtGraph {
    /// Loads `bytes` with `prepared` sessions (at least one, so that a graph ORT cannot load
    /// fails now); every name of `outputs` must be a graph output.
    pub fn load(
        name: &'static str,
        bytes: &[u8],
        outputs: &[&str],
        options: &RuntimeOptions,
        prepared: usize,
    ) -> Result<OrtGraph, RuntimeError> {
        let env = environment(options)?;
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
        let sessions = Pool::new(prepared.max(1), factory)?;
        {
            let s = sessions.take()?;
            for o in outputs {
                if !s.outputs().iter().any(|x| x.name() == *o) {
                    return Err(RuntimeError::new(name, format!("graph has no output {o:?}")));
                }
            }
        }
        Ok(OrtGraph {
            name,
            outputs: outputs.iter().map(|o| o.to_string()).collect(),
            sessions,
        })
    }

    /// Loads any graph with its own outputs, in its own order (tools that build graphs of their
    /// own, such as the backbone probe). Returns the output names too.
    pub fn load_as_is(
        name: &'static str,
        bytes: &[u8],
        options: &RuntimeOptions,
    ) -> Result<(OrtGraph, Vec<String>), RuntimeError> {
        let mut g = OrtGraph::load(name, bytes, &[], options, 1)?;
        let names: Vec<String> = g
            .sessions
            .take()?
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        g.outputs = names.clone();
        Ok((g, names))
    }

    /// Runs `inputs` (name, value) on `session`; returns the outputs in the caller's order.
    pub(super) fn run_with(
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

    /// Runs named host tensors on a pooled session; returns host tensors in the caller's order.
    pub fn run_host(&self, inputs: &[(&str, &HostTensor)]) -> Result<Vec<HostTensor>, RuntimeError> {
        let values = inputs
            .iter()
            .map(|(n, t)| Ok((*n, to_ort(self.name, t)?)))
            .collect::<Result<Vec<_>, RuntimeError>>()?;
        let mut session = self.sessions.take()?;
        let out = self.run_with(&mut session, values.iter().map(|(n, v)| (*n, v.into())).collect())?;
        out.iter().map(|v| from_ort(self.name, v)).collect()
    }
}

pub(super) fn to_ort(name: &'static str, t: &HostTensor) -> Result<DynValue, RuntimeError> {
    Tensor::from_array((t.shape.clone(), t.data.clone()))
        .map(|t| t.into_dyn())
        .map_err(|e| RuntimeError::new(name, e.to_string()))
}

/// A view of `t` that ORT reads in place, without the copy [`to_ort`] makes.
pub(super) fn ort_view<'t>(name: &'static str, t: &'t HostTensor) -> Result<TensorRef<'t, f32>, RuntimeError> {
    TensorRef::from_array_view((t.shape.clone(), &t.data[..])).map_err(|e| RuntimeError::new(name, e.to_string()))
}

pub(super) fn f32_view<'v>(name: &'static str, v: &'v DynValue) -> Result<(Vec<usize>, &'v [f32]), RuntimeError> {
    let (shape, data) = v
        .try_extract_tensor::<f32>()
        .map_err(|e| RuntimeError::new(name, e.to_string()))?;
    Ok((shape.iter().map(|&d| d.max(0) as usize).collect(), data))
}

pub(super) fn from_ort(name: &'static str, v: &DynValue) -> Result<HostTensor, RuntimeError> {
    let (shape, data) = f32_view(name, v)?;
    Ok(HostTensor {
        shape,
        data: data.to_vec(),
    })
}
