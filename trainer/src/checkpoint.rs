//! Run directories and checkpoints.
//!
//! ```text
//! RUN/
//!   config.json                      RunConfig: model config, training config, data dir, hash
//!   latest                           name of the newest complete checkpoint ("step-00000200")
//!   checkpoints/step-00000200/
//!     model.bpk                      burnpack: every parameter and BN statistic, by module path
//!     optimizer.bpk                  burnpack: AdamW moments and step counts, by parameter id
//!     state.json                     TrainState: step, schedule, data position, RNG seed,
//!                                    config hash, SHA-256 of the two .bpk files
//!   metrics.jsonl                    one JSON object per logged step
//!   loss.png                         the loss curve (drawn by the `trainer` binary)
//! ```
//! A checkpoint is written into `step-N.tmp/`, renamed, and only then named by `latest`, so a
//! run killed at any moment resumes from the last complete one. A file whose SHA-256 differs
//! from its `state.json`, or a checkpoint whose config differs from the run's, is refused.

use crate::config::TrainConfig;
use crate::model::{ModelError, TisaPlanner};
use crate::schedule::CosineSchedule;
use burn::optim::ModuleOptimizer;
use burn::store::{BurnpackStore, ModuleSnapshot};
use burn::tensor::{Bytes, Device};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tisa_core::manifest::{config_hash, sha256_hex};
use tisa_core::ModelConfig;

pub const RUN_FORMAT_VERSION: u32 = 1;
pub const CONFIG_FILE: &str = "config.json";
pub const LATEST_FILE: &str = "latest";
pub const CHECKPOINTS_DIR: &str = "checkpoints";
pub const MODEL_FILE: &str = "model.bpk";
pub const OPTIMIZER_FILE: &str = "optimizer.bpk";
pub const STATE_FILE: &str = "state.json";
pub const METRICS_FILE: &str = "metrics.jsonl";
pub const LOSS_CURVE_FILE: &str = "loss.png";

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("cannot access {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path} is corrupt: {message}")]
    Corrupt { path: String, message: String },
    #[error("{path} does not match the config: {}", differences.join("; "))]
    ConfigMismatch { path: String, differences: Vec<String> },
    #[error("{0} has no checkpoint yet")]
    NoCheckpoint(String),
    #[error(transparent)]
    Model(#[from] ModelError),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    }
}

fn corrupt(path: &Path, message: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Corrupt {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// What a run was started with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub format_version: u32,
    pub model: ModelConfig,
    pub train: TrainConfig,
    /// The training data directory.
    pub data: String,
    /// SHA-256 of the canonical JSON of `model` (as `tisa_core::manifest::config_hash`).
    pub config_hash: String,
}

impl RunConfig {
    pub fn new(model: ModelConfig, train: TrainConfig, data: String) -> Self {
        let config_hash = config_hash(&model);
        Self {
            format_version: RUN_FORMAT_VERSION,
            model,
            train,
            data,
            config_hash,
        }
    }
}

/// Where the data stream stands: the epoch and the position in that epoch's permutation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct DataPosition {
    pub epoch: u64,
    pub cursor: usize,
}

/// Everything besides the weights that a resumed run needs to continue bit-identically.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainState {
    /// Optimiser steps done.
    pub step: usize,
    pub schedule: CosineSchedule,
    /// The next batch starts here.
    pub data: DataPosition,
    /// The seed of the data order (per-epoch ChaCha8 streams) and of the initial weights.
    pub seed: u64,
    pub config_hash: String,
    pub examples_seen: u64,
    pub filtered_skipped: u64,
    pub elapsed_s: f64,
    /// SHA-256 of the files of the checkpoint.
    pub files: BTreeMap<String, String>,
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), CheckpointError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| corrupt(path, e))?;
    std::fs::write(path, text + "\n").map_err(io(path))
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, CheckpointError> {
    let text = std::fs::read_to_string(path).map_err(io(path))?;
    serde_json::from_str(&text).map_err(|e| corrupt(path, e))
}

/// Field-by-field differences between two model configs ("d_model: 32 ≠ 64").
pub fn config_diff(expected: &ModelConfig, found: &ModelConfig) -> Vec<String> {
    fn walk(prefix: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
        use serde_json::Value;
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let p = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(
                        &p,
                        x.get(k).unwrap_or(&Value::Null),
                        y.get(k).unwrap_or(&Value::Null),
                        out,
                    );
                }
            }
            _ if a != b => out.push(format!("{prefix}: {a} ≠ {b}")),
            _ => {}
        }
    }
    let mut out = Vec::new();
    match (serde_json::to_value(expected), serde_json::to_value(found)) {
        (Ok(a), Ok(b)) => walk("", &a, &b, &mut out),
        _ => out.push("configs cannot be compared".into()),
    }
    out
}

pub fn read_run_config(run_dir: &Path) -> Result<RunConfig, CheckpointError> {
    let path = run_dir.join(CONFIG_FILE);
    let cfg: RunConfig = read_json(&path)?;
    if cfg.format_version != RUN_FORMAT_VERSION {
        return Err(corrupt(
            &path,
            format!("format_version {} is not {RUN_FORMAT_VERSION}", cfg.format_version),
        ));
    }
    cfg.model.validate().map_err(|m| corrupt(&path, m))?;
    cfg.train.validate().map_err(|m| corrupt(&path, m))?;
    if cfg.config_hash != config_hash(&cfg.model) {
        return Err(corrupt(
            &path,
            "config_hash does not match the model config (edited by hand?)",
        ));
    }
    Ok(cfg)
}

pub fn write_run_config(run_dir: &Path, cfg: &RunConfig) -> Result<(), CheckpointError> {
    std::fs::create_dir_all(run_dir).map_err(io(run_dir))?;
    write_json(&run_dir.join(CONFIG_FILE), cfg)
}

pub fn checkpoint_name(step: usize) -> String {
    format!("step-{step:08}")
}

/// Writes a checkpoint atomically and points `latest` at it; keeps the newest `keep`.
pub fn save_checkpoint(
    run_dir: &Path,
    model: &TisaPlanner,
    optimizer: &ModuleOptimizer,
    state: &TrainState,
    keep: usize,
) -> Result<PathBuf, CheckpointError> {
    let root = run_dir.join(CHECKPOINTS_DIR);
    let name = checkpoint_name(state.step);
    let tmp = root.join(format!("{name}.tmp"));
    let dir = root.join(&name);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(io(&tmp))?;
    }
    std::fs::create_dir_all(&tmp).map_err(io(&tmp))?;

    let mut store = BurnpackStore::from_bytes(None).metadata("tisa_config_hash", state.config_hash.clone());
    model
        .save_into(&mut store)
        .map_err(|e| corrupt(&tmp.join(MODEL_FILE), e))?;
    let model_bytes = store.get_bytes().map_err(|e| corrupt(&tmp.join(MODEL_FILE), e))?;
    let optim_bytes = optimizer
        .into_bytes()
        .map_err(|e| corrupt(&tmp.join(OPTIMIZER_FILE), e))?;
    let mut state = state.clone();
    state.files.clear();
    for (file, bytes) in [(MODEL_FILE, &model_bytes[..]), (OPTIMIZER_FILE, &optim_bytes[..])] {
        let path = tmp.join(file);
        std::fs::write(&path, bytes).map_err(io(&path))?;
        state.files.insert(file.to_string(), sha256_hex(bytes));
    }
    write_json(&tmp.join(STATE_FILE), &state)?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(io(&dir))?;
    }
    std::fs::rename(&tmp, &dir).map_err(io(&dir))?;
    let latest_tmp = run_dir.join(format!("{LATEST_FILE}.tmp"));
    std::fs::write(&latest_tmp, format!("{name}\n")).map_err(io(&latest_tmp))?;
    std::fs::rename(&latest_tmp, run_dir.join(LATEST_FILE)).map_err(io(run_dir))?;

    // Prune older complete checkpoints.
    let mut names: Vec<String> = std::fs::read_dir(&root)
        .map_err(io(&root))?
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|n| n.starts_with("step-") && !n.ends_with(".tmp"))
        .collect();
    names.sort();
    let excess = names.len().saturating_sub(keep.max(1));
    for old in names.into_iter().take(excess) {
        if old != name {
            let p = root.join(old);
            std::fs::remove_dir_all(&p).map_err(io(&p))?;
        }
    }
    Ok(dir)
}

/// The newest complete checkpoint of a run, if any.
pub fn latest_checkpoint(run_dir: &Path) -> Result<Option<PathBuf>, CheckpointError> {
    let latest = run_dir.join(LATEST_FILE);
    if !latest.exists() {
        return Ok(None);
    }
    let name = std::fs::read_to_string(&latest).map_err(io(&latest))?;
    let name = name.trim();
    if !name.starts_with("step-") || name.contains('/') || name.contains("..") {
        return Err(corrupt(&latest, format!("names {name:?}, not a checkpoint")));
    }
    Ok(Some(run_dir.join(CHECKPOINTS_DIR).join(name)))
}

/// Reads a checkpoint file and checks it against the SHA-256 in `state.json`.
fn read_verified(dir: &Path, state: &TrainState, file: &str) -> Result<Vec<u8>, CheckpointError> {
    let path = dir.join(file);
    let bytes = std::fs::read(&path).map_err(io(&path))?;
    let expected = state
        .files
        .get(file)
        .ok_or_else(|| corrupt(&dir.join(STATE_FILE), format!("no checksum for {file}")))?;
    let got = sha256_hex(&bytes);
    if &got != expected {
        return Err(corrupt(&path, format!("SHA-256 {got} is not the recorded {expected}")));
    }
    Ok(bytes)
}

pub fn read_state(checkpoint: &Path) -> Result<TrainState, CheckpointError> {
    read_json(&checkpoint.join(STATE_FILE))
}

/// Loads the weights of `checkpoint` into a model of `config` on `device`.
pub fn load_weights(checkpoint: &Path, config: &ModelConfig, device: &Device) -> Result<TisaPlanner, CheckpointError> {
    let state = read_state(checkpoint)?;
    let expected_hash = config_hash(config);
    if state.config_hash != expected_hash {
        return Err(CheckpointError::ConfigMismatch {
            path: checkpoint.display().to_string(),
            differences: vec![format!(
                "config hash {} ≠ the run config's {expected_hash}",
                state.config_hash
            )],
        });
    }
    let bytes = read_verified(checkpoint, &state, MODEL_FILE)?;
    let path = checkpoint.join(MODEL_FILE);
    let mut model = TisaPlanner::new(config, device, 0)?;
    let mut store = BurnpackStore::from_bytes(Some(Bytes::from_bytes_vec(bytes)));
    let result = model
        .load_from(&mut store)
        .map_err(|e| CheckpointError::ConfigMismatch {
            path: path.display().to_string(),
            differences: vec![e.to_string()],
        })?;
    if !result.unused.is_empty() || !result.missing.is_empty() || !result.errors.is_empty() {
        let mut differences: Vec<String> = result.missing.iter().map(|(p, _)| format!("missing {p}")).collect();
        differences.extend(result.unused.iter().map(|p| format!("unexpected {p}")));
        differences.extend(result.errors.iter().map(|e| e.to_string()));
        return Err(CheckpointError::ConfigMismatch {
            path: path.display().to_string(),
            differences,
        });
    }
    Ok(model)
}

/// The model of the newest checkpoint of a run, on `device`.
pub fn load_model_on(run_dir: &Path, device: &Device) -> Result<(ModelConfig, TisaPlanner), CheckpointError> {
    let run = read_run_config(run_dir)?;
    let checkpoint =
        latest_checkpoint(run_dir)?.ok_or_else(|| CheckpointError::NoCheckpoint(run_dir.display().to_string()))?;
    let model = load_weights(&checkpoint, &run.model, device)?;
    Ok((run.model, model))
}

/// The model of the newest checkpoint of a run on the flex CPU device (no autodiff): what the
/// exporter and the parity tests load.
pub fn load_model(run_dir: impl AsRef<Path>) -> Result<(ModelConfig, TisaPlanner), CheckpointError> {
    load_model_on(run_dir.as_ref(), &Device::flex())
}

/// The optimiser state of a checkpoint (checksummed).
pub fn load_optimizer(
    checkpoint: &Path,
    state: &TrainState,
    optimizer: ModuleOptimizer,
) -> Result<ModuleOptimizer, CheckpointError> {
    let bytes = read_verified(checkpoint, state, OPTIMIZER_FILE)?;
    optimizer
        .from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| corrupt(&checkpoint.join(OPTIMIZER_FILE), e))
}

#[cfg(test)]
mod tests;
