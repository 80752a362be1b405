//! `tisa-bench`: what the benchmarks and the load generator share: finding the model, loading it
//! into a runtime, and deterministic inputs of the model's shapes.

pub mod burn_step;
pub mod floor;
pub mod inputs;
pub mod latency;
pub mod load;

use std::path::PathBuf;
use tisa_server::model::ModelFiles;
use tisa_server::runtime::{self, Runtime, RuntimeKind, RuntimeOptions};

/// The model to measure: `TISA_BENCH_MODEL`, else `models/default` at the workspace root.
pub fn model_dir() -> PathBuf {
    match std::env::var_os("TISA_BENCH_MODEL") {
        Some(p) => PathBuf::from(p),
        None => PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default"),
    }
}

/// Loads the model, or says why not (the benches print it and measure nothing).
pub fn load_model() -> Result<ModelFiles, String> {
    let dir = model_dir();
    ModelFiles::load(&dir).map_err(|e| {
        format!(
            "no model to measure at {} ({e}); set TISA_BENCH_MODEL=DIR",
            dir.display()
        )
    })
}

/// The runtimes available here: tract always, ORT when its library is found.
pub fn runtimes(model: &ModelFiles) -> Vec<Box<dyn Runtime>> {
    let mut v = Vec::new();
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let opts = RuntimeOptions {
            kind,
            ..Default::default()
        };
        match runtime::load(model, &opts) {
            Ok(rt) => v.push(rt),
            Err(e) => eprintln!("skipping {}: {e}", kind.name()),
        }
    }
    v
}
