//! Running a graph in ONNX Runtime through `ort`, with the shared library loaded at run time
//! (`ORT_DYLIB_PATH`, or the PyPI `onnxruntime` wheel in the workspace's `.venv`).

use super::{io_names, ordered, Named, RuntimeError, TensorF32};
use ort::session::Session;
use ort::value::Tensor;
use std::path::PathBuf;
use std::sync::OnceLock;

const WHEEL_LIBRARY: &str = "lib/python3.11/site-packages/onnxruntime/capi/libonnxruntime.so.1.31.1";

fn fail(e: impl std::fmt::Display) -> RuntimeError {
    RuntimeError::Failed {
        runtime: "onnxruntime",
        message: e.to_string(),
    }
}

/// Where the ONNX Runtime shared library is: `ORT_DYLIB_PATH` if set, else the workspace's
/// `.venv` (beside the current directory or this crate). Errors when none exists.
pub fn ort_library_path() -> Result<PathBuf, RuntimeError> {
    let mut tried = Vec::new();
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        tried.push(format!("ORT_DYLIB_PATH={}", p.display()));
    }
    let mut candidates = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        candidates.push(cwd.join(".venv").join(WHEEL_LIBRARY));
    }
    candidates.push(
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join(".venv")
            .join(WHEEL_LIBRARY),
    );
    for c in candidates {
        if c.is_file() {
            return Ok(c);
        }
        tried.push(c.display().to_string());
    }
    Err(RuntimeError::OrtLibraryMissing {
        tried: tried.join(", "),
    })
}

static ENVIRONMENT: OnceLock<Result<ort::environment::Environment, String>> = OnceLock::new();

/// The process's one ONNX Runtime environment, created on first use.
fn environment() -> Result<&'static ort::environment::Environment, RuntimeError> {
    let env = ENVIRONMENT.get_or_init(|| {
        let path = ort_library_path().map_err(|e| e.to_string())?;
        let builder = ort::init_from(&path).map_err(|e| format!("cannot load {}: {e}", path.display()))?;
        builder
            .with_name("tisa-exporter")
            .with_telemetry(false)
            .build()
            .map_err(|e| e.to_string())
    });
    env.as_ref().map_err(|m| fail(m.clone()))
}

/// A loaded ONNX Runtime session.
pub struct OrtModel {
    session: Session,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl OrtModel {
    /// Loads a serialised model (one intra-op thread: results do not depend on the machine).
    pub fn load(bytes: &[u8]) -> Result<OrtModel, RuntimeError> {
        let (inputs, outputs) = io_names(bytes)?;
        let env = environment()?;
        let session = Session::builder(env)
            .map_err(fail)?
            .with_intra_threads(1)
            .map_err(fail)?
            .commit_from_memory(bytes)
            .map_err(fail)?;
        Ok(OrtModel {
            session,
            inputs,
            outputs,
        })
    }

    /// Runs with named inputs; returns the outputs in the graph's order.
    pub fn run(&mut self, given: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
        let mut values = Vec::with_capacity(self.inputs.len());
        for (name, t) in self.inputs.iter().zip(ordered(&self.inputs, given)?) {
            let shape: Vec<i64> = t.shape.iter().map(|&d| d as i64).collect();
            let v = Tensor::from_array((shape, t.data.clone())).map_err(fail)?;
            values.push((name.clone(), v));
        }
        let out = self.session.run(values).map_err(fail)?;
        self.outputs
            .iter()
            .map(|name| {
                let v = out.get(name).ok_or_else(|| fail(format!("output {name} missing")))?;
                let (shape, data) = v.try_extract_tensor::<f32>().map_err(fail)?;
                let shape = shape.iter().map(|&d| d.max(0) as usize).collect();
                Ok((
                    name.clone(),
                    TensorF32 {
                        shape,
                        data: data.to_vec(),
                    },
                ))
            })
            .collect()
    }
}
