//! Imitation training: teacher forcing on the label-inferred actions, CE + the auxiliary losses
//! (map segmentation, detection), AdamW with a warm-up + cosine schedule, the batch split over
//! `threads` forks of the model (gradients summed), checkpoints and automatic resume — the
//! objective here, the loop in `step_loop`, shared with DPO.
//!
//! Determinism: the weights come from the seed, the data order from the seed and the epoch, the
//! gradient of a thread's share does not depend on timing, and two shares add the same either
//! way round, so a run killed and resumed ends bit-identical to an uninterrupted one (with one
//! or two threads; with more, batch-norm statistics are averaged in an unspecified order).

use crate::batch::HostBatch;
use crate::checkpoint::{self, config_diff, read_run_config, write_run_config, CheckpointError, RunConfig};
use crate::config::Preset;
use crate::data::{BatchStream, DataError, ExampleSource, Loader};
use crate::loss::{AuxWeights, LossNorm};
use crate::metrics::{MetricsRecord, MetricsWriter};
use crate::model::{ModelError, TisaPlanner};
use crate::schedule::CosineSchedule;
use crate::set_loss::SetLossWeights;
use crate::step_loop::{
    self, fork_gradients, fresh_state, run_steps, Cadence, LogPoint, Objective, Optimised, StepBatch,
};
use crate::watch::{RunKind, Unit, Watcher};
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer, MultiGradientsParams};
use burn::tensor::Device;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tisa_core::manifest::config_hash;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error("{0}")]
    Config(String),
    #[error("training diverged at step {step}: loss {loss}")]
    Diverged { step: usize, loss: f64 },
    #[error("a compute thread failed: {0}")]
    Thread(String),
}

#[derive(Debug, Clone, Default)]
pub struct TrainOptions {
    /// Total optimiser steps of the run (default: the preset's).
    pub steps: Option<usize>,
    /// Stop after this many steps without a final checkpoint, as if the process were killed.
    pub stop_after: Option<usize>,
    /// Who is told how far the run is and of each checkpoint.
    pub watch: Watcher,
    /// Override the preset's compute threads.
    pub threads: Option<usize>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    pub run_dir: PathBuf,
    pub resumed_from: Option<usize>,
    pub steps_done: usize,
    pub total_steps: usize,
    pub final_loss: f64,
    /// Training samples per second over this invocation (data loading included).
    pub samples_per_s: f64,
    pub elapsed_s: f64,
    pub examples_seen: u64,
    pub filtered_skipped: u64,
}

/// Scalars of one step, summed over the threads (or over the steps of a logging window).
#[derive(Debug, Clone, Copy, Default)]
struct StepStats {
    total: f64,
    ce: f64,
    seg: f64,
    /// The detection set loss and its class and box terms, when the head is trained.
    det: Option<[f64; 3]>,
    correct: i64,
    /// Action tokens teacher-forced.
    tokens: usize,
}

impl std::ops::AddAssign for StepStats {
    fn add_assign(&mut self, other: StepStats) {
        self.total += other.total;
        self.ce += other.ce;
        self.seg += other.seg;
        self.det = match (self.det, other.det) {
            (Some(a), Some(b)) => Some([a[0] + b[0], a[1] + b[1], a[2] + b[2]]),
            (a, b) => a.or(b),
        };
        self.correct += other.correct;
        self.tokens += other.tokens;
    }
}

fn scalar(t: burn::tensor::Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

fn adamw(train: &crate::config::TrainConfig) -> ModuleOptimizer {
    step_loop::adamw(train.weight_decay, train.grad_clip_norm)
}

/// Splits `n` examples into `parts` contiguous ranges (the first ones one larger).
pub(crate) fn shares(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    let parts = parts.clamp(1, n.max(1));
    let (base, extra) = (n / parts, n % parts);
    let mut start = 0;
    (0..parts)
        .map(|i| {
            let len = base + usize::from(i < extra);
            let r = start..start + len;
            start += len;
            r
        })
        .collect()
}

/// One share's forward and backward on a fork of the model.
fn share_gradients(
    fork: TisaPlanner,
    host: &HostBatch,
    range: std::ops::Range<usize>,
    norm: LossNorm,
    weights: AuxWeights,
    device: &Device,
) -> (GradientsParams, StepStats) {
    let tokens = range.len() * host.steps;
    let batch = host.to_device(range, device);
    let losses = fork.forward_train(&batch, norm, weights);
    let stats = StepStats {
        total: scalar(losses.total.clone()),
        ce: scalar(losses.ce),
        seg: losses.seg.map(scalar).unwrap_or(0.0),
        det: losses.det.map(|d| [scalar(d.total), scalar(d.class), scalar(d.boxes)]),
        correct: losses.correct.into_scalar::<i64>(),
        tokens,
    };
    let grads = GradientsParams::from_grads(losses.total.backward(), &fork);
    (grads, stats)
}

/// Imitation as the step loop's objective: teacher-forced batches from the loader, CE + the
/// auxiliary losses, a `MetricsRecord` every `log_every` steps.
struct Imitation {
    loader: Loader,
    threads: usize,
    weights: AuxWeights,
    device: Device,
    metrics: MetricsWriter<MetricsRecord>,
    log_every: usize,
}

impl Objective for Imitation {
    type Batch = HostBatch;
    type Stats = StepStats;
    type Error = TrainError;
    const EXAMPLES: &'static str = "samples";
    const RUN: RunKind = RunKind::Imitation;

    fn next_batch(&mut self) -> Result<StepBatch<HostBatch>, TrainError> {
        let loaded = self.loader.next()?;
        Ok(StepBatch {
            examples: loaded.batch.size,
            batch: loaded.batch,
            next: loaded.next,
            filtered: loaded.filtered,
        })
    }

    fn gradients(
        &self,
        model: &TisaPlanner,
        host: &HostBatch,
    ) -> Result<(MultiGradientsParams, StepStats), TrainError> {
        let norm = LossNorm {
            tokens: (host.size * host.steps) as f64,
            seg_cells: host.seg_cells(),
            det: host.det_norm(model.config().detection_queries, &SetLossWeights::DETR),
        };
        let (weights, device) = (self.weights, &self.device);
        let (grads, measured) = fork_gradients(model, &shares(host.size, self.threads), device, |fork, range| {
            share_gradients(fork, host, range.clone(), norm, weights, device)
        })
        .map_err(TrainError::Thread)?;
        let mut stats = StepStats::default();
        for s in measured {
            stats += s;
        }
        Ok((grads, stats))
    }

    fn loss(stats: &StepStats) -> f64 {
        stats.total
    }

    fn diverged(step: usize, loss: f64) -> TrainError {
        TrainError::Diverged { step, loss }
    }

    fn after_update(&self, model: &TisaPlanner) {
        // Folds the threads' batch-norm statistics into the shared running state.
        let _ = model.valid();
    }

    fn logs_at(&self, step: usize, total: usize) -> bool {
        step.is_multiple_of(self.log_every) || step == total
    }

    fn log(&mut self, _model: &TisaPlanner, at: &LogPoint, sums: &StepStats, steps: usize) -> Result<(), TrainError> {
        let n = steps.max(1) as f64;
        let det = sums.det.map(|d| d.map(|v| v / n));
        self.metrics.write(&MetricsRecord {
            step: at.step,
            epoch: at.epoch,
            lr: at.lr,
            loss: sums.total / n,
            ce: sums.ce / n,
            seg: sums.seg / n,
            det: det.map(|d| d[0]),
            det_class: det.map(|d| d[1]),
            det_box: det.map(|d| d[2]),
            token_accuracy: sums.correct as f64 / sums.tokens.max(1) as f64,
            samples_per_s: at.rate,
            elapsed_s: at.elapsed_s,
        })?;
        Ok(())
    }
}

/// Checks an existing run against what this invocation asks for; returns the run config.
fn open_run(run_dir: &Path, preset: &Preset, data: &str) -> Result<RunConfig, TrainError> {
    if run_dir.join(checkpoint::CONFIG_FILE).exists() {
        let run = read_run_config(run_dir)?;
        let mut differences = config_diff(&run.model, &preset.model);
        if run.train != preset.train {
            differences.push(format!(
                "train: {} ≠ {}",
                serde_json::to_string(&run.train).unwrap_or_default(),
                serde_json::to_string(&preset.train).unwrap_or_default()
            ));
        }
        if !differences.is_empty() {
            return Err(CheckpointError::ConfigMismatch {
                path: run_dir.display().to_string(),
                differences,
            }
            .into());
        }
        Ok(run)
    } else {
        let run = RunConfig::new(preset.model.clone(), preset.train.clone(), data.to_string());
        write_run_config(run_dir, &run)?;
        Ok(run)
    }
}

/// Trains (or resumes) the run in `run_dir` on `source`; `data` names the data for the record.
pub fn train(
    run_dir: &Path,
    preset: &Preset,
    data: &str,
    source: Arc<dyn ExampleSource>,
    opts: &TrainOptions,
) -> Result<TrainReport, TrainError> {
    preset.model.validate().map_err(TrainError::Config)?;
    preset.train.validate().map_err(TrainError::Config)?;
    let run_config = open_run(run_dir, preset, data)?;
    let run = &run_config;
    let tc = &run.train;
    let threads = opts.threads.unwrap_or(tc.threads).max(1);
    let device = Device::flex().autodiff();
    let hash = config_hash(&run.model);

    let run = Optimised::resume_or_start(run_dir, &run.model, &device, adamw(tc), || {
        let total = opts.steps.unwrap_or(tc.steps);
        let steps_per_epoch = source.len() as f64 / tc.batch_size as f64;
        let schedule = CosineSchedule::new(
            tc.lr,
            tc.lr_floor,
            total,
            tc.warmup_epochs,
            steps_per_epoch,
            tc.max_warmup_fraction,
        );
        let model = TisaPlanner::new(&run.model, &device, tc.seed)?;
        Ok::<_, TrainError>((model, fresh_state(schedule, tc.seed, hash.clone())))
    })?;
    let state = &run.state;
    if let Some(steps) = opts.steps {
        if steps != state.schedule.total_steps {
            return Err(TrainError::Config(format!(
                "the run's schedule has {} steps; resume without --steps or with --steps {}",
                state.schedule.total_steps, state.schedule.total_steps
            )));
        }
    }
    let total = state.schedule.total_steps;
    let stream = BatchStream::new(source, run_config.model.clone(), tc.batch_size, state.seed, state.data)?
        .with_status_dropout(tc.status_dropout)
        .with_status_dropout_states(tc.status_dropout_states)
        .with_seg_pooling(tc.seg_pooling);
    let mut imitation = Imitation {
        loader: Loader::spawn(stream, 3),
        threads,
        weights: AuxWeights {
            seg: tc.seg_weight,
            det: tc.det_weight,
        },
        device,
        metrics: MetricsWriter::open(&run_dir.join(checkpoint::METRICS_FILE), state.step)?,
        log_every: tc.log_every,
    };
    opts.watch.start(total, state.step, Unit::Steps);
    let cadence = Cadence {
        checkpoint_every: tc.checkpoint_every,
        stop_after: opts.stop_after,
    };
    let resumed_from = run.resumed_from;
    let (run, end) = run_steps(run_dir, run, &mut imitation, &cadence, &*opts.watch)?;
    opts.watch.finish();
    Ok(TrainReport {
        run_dir: run_dir.to_path_buf(),
        resumed_from,
        steps_done: end.steps_done,
        total_steps: total,
        final_loss: end.last_loss,
        samples_per_s: end.rate(),
        elapsed_s: end.elapsed_s,
        examples_seen: run.state.examples_seen,
        filtered_skipped: run.state.filtered_skipped,
    })
}

#[cfg(test)]
mod tests;
