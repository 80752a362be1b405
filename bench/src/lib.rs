//! `tisa-bench`: what the benchmarks and the load generator share: finding the model, loading it
//! into a runtime (tract, ORT, or burn behind the same trait), and deterministic inputs of the
//! model's shapes.

pub mod floor;
pub mod inputs;
pub mod latency;
pub mod load;

use std::path::PathBuf;
use tisa_core::ModelConfig;
use tisa_runtime::{ModelFiles, Runtime};
use tisa_trainer::TisaPlanner;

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
    tisa_runtime::load_each(&model.graphs(), 1)
        .into_iter()
        .filter_map(|(kind, rt)| rt.map_err(|e| eprintln!("skipping {}: {e}", kind.name())).ok())
        .collect()
}

/// The trainer's model of `config` at its initial weights (latency does not depend on the
/// weights), on burn's `flex` CPU backend: measured through `tisa_trainer::infer::BurnRuntime`,
/// the reference every export is checked against.
pub fn burn_model(config: &ModelConfig) -> Result<TisaPlanner, String> {
    TisaPlanner::new(config, &tisa_trainer::infer::inference_device(), 0).map_err(|e| format!("burn: {e}"))
}
