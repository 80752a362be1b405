//! `trainer dpo`: multi-objective post-training (paper §III-D, Eq. 3) and its naive baseline.
//!
//! The policy starts from the imitation run's latest checkpoint, which is also the frozen
//! reference π_ref: the candidates of the preference file were sampled from it and carry its
//! sequence log-probabilities, so the reference needs no forward pass here (the file is refused
//! unless it was sampled from exactly these weights). Each step takes `batch_scenes` preference
//! scenes, encodes each scene once, teacher-forces its winners and losers through the decoder,
//! and minimises the group DPO loss. With `freeze_backbone` the sensor backbones and their batch
//! norms stay as imitation left them (batch norm in inference mode), so the policy equals the
//! reference exactly at step 0 and preferences shape the planning layers only.
//!
//! This file holds the run (its record, its start and resume); the pairing rule and settings are
//! in `config`, the preference sets in `pairs`, a step's host batches and their loader in
//! `batches`, its forward and backward passes in `gradients`, Eq. 3 in `loss`, what a step and a
//! log line are (the objective of the step loop it shares with imitation, `step_loop`) in
//! `objective`; the `trainer` binary draws the curves.
//!
//! ```text
//! RUN2/
//!   config.json, latest, checkpoints/   as an imitation run (loadable by eval and the exporter)
//!   dpo.json                            DpoRun: base run, reference checkpoint, prefs, config
//!   dpo-metrics.jsonl                   DpoRecord per logged step; val PDMS every val_every
//!   dpo-loss.png, dpo-val-pdms.png      the curves (drawn by the `trainer` binary)
//! ```

mod batches;
mod config;
mod gradients;
pub mod loss;
mod objective;
mod pairs;

use batches::{StepLoader, StepStream};
pub use config::{DpoConfig, Pairing};
use gradients::{adamw, freeze_backbones, StepStats};
use objective::{validate, Dpo};
use pairs::preference_items;
pub use pairs::PairingStats;

use crate::checkpoint::{
    self, latest_checkpoint, read_run_config, read_state, write_run_config, CheckpointError, RunConfig, MODEL_FILE,
};
use crate::data::{DataError, ExampleSource};
use crate::eval::EvalError;
use crate::metrics::{read_records, MetricsWriter, StepRecord};
use crate::prefs::store::{read_prefs, PrefsMeta, SceneCandidates, StoreError};
use crate::schedule::CosineSchedule;
use crate::step_loop::{fresh_state, run_steps, Cadence, Optimised};
use crate::watch::{Unit, Watcher};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::sync::Arc;
use tisa_scenes::PdmSummary;

pub const DPO_FILE: &str = "dpo.json";
pub const DPO_METRICS_FILE: &str = "dpo-metrics.jsonl";
pub const DPO_LOSS_CURVE: &str = "dpo-loss.png";
pub const DPO_VAL_CURVE: &str = "dpo-val-pdms.png";
pub const DPO_FORMAT_VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum DpoError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error("{0}")]
    Config(String),
    #[error("DPO diverged at step {step}: loss {loss}")]
    Diverged { step: usize, loss: f64 },
    #[error("a compute thread failed: {0}")]
    Thread(String),
}

/// What a DPO run was started from (`RUN2/dpo.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpoRun {
    pub format_version: u32,
    /// The imitation run and its checkpoint: the initial policy and the reference.
    pub from: String,
    pub reference_checkpoint: String,
    pub reference_weights_sha256: String,
    pub prefs: String,
    pub val_data: Option<String>,
    pub config: DpoConfig,
}

/// One line of `dpo-metrics.jsonl`: training means since the previous line, and/or val PDMS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpoRecord {
    pub step: usize,
    pub epoch: u64,
    pub lr: f64,
    pub loss: Option<f64>,
    /// The winners' per-token NLL (in the loss only with `winner_nll_weight` > 0).
    #[serde(default)]
    pub winner_nll: Option<f64>,
    /// Mean margin E_w[log ratio] − E_l[log ratio] and the fraction of scenes where it is > 0.
    pub margin: Option<f64>,
    pub accuracy: Option<f64>,
    /// Mean log π_θ/π_ref of the winners and of the losers.
    pub winner_log_ratio: Option<f64>,
    pub loser_log_ratio: Option<f64>,
    pub scenes_per_s: Option<f64>,
    pub elapsed_s: f64,
    pub val: Option<PdmSummary>,
}

impl DpoRecord {
    /// The validation of the reference itself, before any step.
    fn at_start(elapsed_s: f64, val: PdmSummary) -> DpoRecord {
        DpoRecord {
            step: 0,
            epoch: 0,
            lr: 0.0,
            loss: None,
            winner_nll: None,
            margin: None,
            accuracy: None,
            winner_log_ratio: None,
            loser_log_ratio: None,
            scenes_per_s: None,
            elapsed_s,
            val: Some(val),
        }
    }

    /// The means over the `steps` steps of `window` (none when it holds no step); the step,
    /// time and validation are the caller's.
    fn of_window(window: &StepStats, steps: usize) -> DpoRecord {
        let has = steps > 0;
        let per_step = |sum: f64| has.then(|| sum / steps as f64);
        let per = |sum: f64, n: usize| has.then(|| sum / n.max(1) as f64);
        DpoRecord {
            step: 0,
            epoch: 0,
            lr: 0.0,
            loss: per_step(window.loss),
            winner_nll: per_step(window.winner_nll),
            margin: per(window.margin_sum, window.scenes),
            accuracy: per(window.positive as f64, window.scenes),
            winner_log_ratio: per(window.winner_ratio_sum, window.winners),
            loser_log_ratio: per(window.loser_ratio_sum, window.losers),
            scenes_per_s: None,
            elapsed_s: 0.0,
            val: None,
        }
    }
}

impl StepRecord for DpoRecord {
    fn step(&self) -> usize {
        self.step
    }
}

/// Options of one `trainer dpo` invocation.
#[derive(Clone, Default)]
pub struct DpoOptions {
    /// Validation scenes (greedy PDMS every `val_every` steps); none: no validation.
    pub val: Option<(String, Arc<dyn ExampleSource>)>,
    /// Stop after this many steps without a final checkpoint, as if killed.
    pub stop_after: Option<usize>,
    /// Who is told how far the run is and of each checkpoint.
    pub watch: Watcher,
}

#[derive(Debug, Clone, Serialize)]
pub struct DpoReport {
    pub resumed_from: Option<usize>,
    pub steps_done: usize,
    pub total_steps: usize,
    pub pairing: PairingStats,
    pub final_loss: f64,
    pub elapsed_s: f64,
    pub scenes_per_s: f64,
    pub last_val: Option<PdmSummary>,
}

/// Post-trains `from` (an imitation run) on the preferences in `prefs_dir` into `run_dir`, or
/// resumes `run_dir`. `train_source` renders the scenes the preferences index.
pub fn train_dpo(
    run_dir: &Path,
    from: &Path,
    prefs_dir: &Path,
    train_source: Arc<dyn ExampleSource>,
    cfg: &DpoConfig,
    opts: &DpoOptions,
) -> Result<DpoReport, DpoError> {
    cfg.validate().map_err(DpoError::Config)?;
    let (meta, records) = read_prefs(prefs_dir)?;
    let Reference {
        base,
        checkpoint: base_ckpt,
        weights_sha256: base_sha,
    } = reference_of(from, prefs_dir, &meta, train_source.len())?;
    let run = DpoRun {
        format_version: DPO_FORMAT_VERSION,
        from: from.display().to_string(),
        reference_checkpoint: base_ckpt.display().to_string(),
        reference_weights_sha256: base_sha,
        prefs: prefs_dir.display().to_string(),
        val_data: opts.val.as_ref().map(|(name, _)| name.clone()),
        config: cfg.clone(),
    };
    open_dpo_run(run_dir, &run, &base)?;

    let expert = meta.sampling.expert_index();
    let (items, pairing) = preference_sets(&records, cfg, expert, base.model.horizon.dt, prefs_dir)?;
    let device = Device::flex().autodiff();
    let run = start_or_resume(run_dir, &base, &base_ckpt, cfg, items.len(), &device)?;
    let run = Optimised {
        model: if cfg.freeze_backbone {
            freeze_backbones(run.model)
        } else {
            run.model
        },
        ..run
    };
    let total = run.state.schedule.total_steps;
    let mut metrics = MetricsWriter::<DpoRecord>::open(&run_dir.join(DPO_METRICS_FILE), run.state.step)?;
    let mut last_val = None;
    let validated_at_start = read_dpo_metrics(run_dir)?
        .iter()
        .any(|r| r.step == 0 && r.val.is_some());
    if run.state.step == 0 && !validated_at_start {
        if let Some((_, val)) = &opts.val {
            let summary = validate(&run.model, val.as_ref(), cfg, 0)?;
            last_val = Some(summary);
            metrics.write(&DpoRecord::at_start(run.state.elapsed_s, summary))?;
        }
    }
    let stream = StepStream {
        items: Arc::new(items),
        source: train_source,
        model: base.model.clone(),
        batch: cfg.batch_scenes,
        threads: cfg.threads,
        seed: run.state.seed,
        position: run.state.data,
        order: Vec::new(),
    };
    let mut dpo = Dpo {
        loader: StepLoader::spawn(stream, 2),
        cfg,
        device,
        metrics,
        val: opts.val.as_ref().map(|(_, source)| source.clone()),
        last_val,
    };
    opts.watch.start(total, run.state.step, Unit::Steps);
    let cadence = Cadence {
        checkpoint_every: cfg.checkpoint_every,
        stop_after: opts.stop_after,
    };
    let resumed_from = run.resumed_from;
    let (_, end) = run_steps(run_dir, run, &mut dpo, &cadence, &*opts.watch)?;
    opts.watch.finish();
    Ok(DpoReport {
        resumed_from,
        steps_done: end.steps_done,
        total_steps: total,
        pairing,
        final_loss: end.last_loss,
        elapsed_s: end.elapsed_s,
        scenes_per_s: end.rate(),
        last_val: dpo.last_val,
    })
}

/// The reference policy: the imitation run's config and latest checkpoint, checked to be the
/// weights the preferences were sampled from, over data that holds every scene they index.
struct Reference {
    base: RunConfig,
    checkpoint: std::path::PathBuf,
    weights_sha256: String,
}

fn reference_of(from: &Path, prefs_dir: &Path, meta: &PrefsMeta, scenes: usize) -> Result<Reference, DpoError> {
    let base = read_run_config(from)?;
    let checkpoint =
        latest_checkpoint(from)?.ok_or_else(|| CheckpointError::NoCheckpoint(from.display().to_string()))?;
    let weights_sha256 = read_state(&checkpoint)?
        .files
        .get(MODEL_FILE)
        .cloned()
        .unwrap_or_default();
    if meta.reference.weights_sha256 != weights_sha256 || meta.reference.config_hash != base.config_hash {
        return Err(DpoError::Config(format!(
            "{} was sampled from {} ({}, weights {}), not from {}'s latest checkpoint {} (weights {weights_sha256}): the reference policy must be the one that drew the candidates",
            prefs_dir.display(),
            meta.reference.run,
            meta.reference.checkpoint,
            meta.reference.weights_sha256,
            from.display(),
            checkpoint.display()
        )));
    }
    if meta.data.scenes > scenes {
        return Err(DpoError::Config(format!(
            "{} indexes {} scenes but the data has {scenes}",
            prefs_dir.display(),
            meta.data.scenes,
        )));
    }
    Ok(Reference {
        base,
        checkpoint,
        weights_sha256,
    })
}

/// The preference sets of the pairing rule, and what the pairing found; an error where the
/// rule needs the expert's plan and the file has none, or no scene gives a preference.
fn preference_sets(
    records: &[SceneCandidates],
    cfg: &DpoConfig,
    expert: Option<usize>,
    dt: f64,
    prefs_dir: &Path,
) -> Result<(Vec<pairs::PreferenceItem>, PairingStats), DpoError> {
    if cfg.pairing.needs_expert() && expert.is_none() {
        return Err(DpoError::Config(format!(
            "the pairing makes the expert a winner, but {} stores no expert plan (`trainer prefs --include-expert`)",
            prefs_dir.display()
        )));
    }
    let (items, pairing) = preference_items(records, &cfg.pairing, expert, dt);
    if items.is_empty() {
        return Err(DpoError::Config(format!(
            "no scene of {} gives a {} preference (are the candidates all alike?)",
            prefs_dir.display(),
            cfg.pairing.name()
        )));
    }
    Ok((items, pairing))
}

/// The policy, its optimiser and the run's state, from the run's latest checkpoint, or fresh from
/// the reference with the cosine schedule over `items` preference scenes.
fn start_or_resume(
    run_dir: &Path,
    base: &RunConfig,
    reference: &Path,
    cfg: &DpoConfig,
    items: usize,
    device: &Device,
) -> Result<Optimised, DpoError> {
    Optimised::resume_or_start(run_dir, &base.model, device, adamw(cfg), || {
        let steps_per_epoch = items as f64 / cfg.batch_scenes as f64;
        let schedule = CosineSchedule::new(
            cfg.lr,
            cfg.lr_floor,
            cfg.steps,
            cfg.warmup_epochs,
            steps_per_epoch,
            cfg.max_warmup_fraction,
        );
        let model = checkpoint::load_weights(reference, &base.model, device)?;
        Ok::<_, DpoError>((model, fresh_state(schedule, cfg.seed, base.config_hash.clone())))
    })
}

fn open_dpo_run(run_dir: &Path, run: &DpoRun, base: &RunConfig) -> Result<(), DpoError> {
    let path = run_dir.join(DPO_FILE);
    let io = |source: std::io::Error| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    };
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(io)?;
        let found: DpoRun = serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        if &found != run {
            let show = |r: &DpoRun| serde_json::to_string(r).unwrap_or_default();
            return Err(CheckpointError::ConfigMismatch {
                path: path.display().to_string(),
                differences: vec![format!("started as {}, now asked {}", show(&found), show(run))],
            }
            .into());
        }
        return Ok(());
    }
    std::fs::create_dir_all(run_dir).map_err(io)?;
    write_run_config(
        run_dir,
        &RunConfig::new(base.model.clone(), base.train.clone(), run.prefs.clone()),
    )?;
    let text = serde_json::to_string_pretty(run).map_err(|e| DpoError::Config(e.to_string()))?;
    std::fs::write(&path, text).map_err(io)?;
    Ok(())
}

/// Reads a DPO run's metrics.
pub fn read_dpo_metrics(run_dir: &Path) -> Result<Vec<DpoRecord>, CheckpointError> {
    read_records(&run_dir.join(DPO_METRICS_FILE))
}

#[cfg(test)]
mod tests;
