//! Imitation training: teacher forcing on the label-inferred actions, CE + the auxiliary losses
//! (map segmentation, detection), AdamW with a warm-up + cosine schedule, the batch split over
//! `threads` forks of the model (gradients summed), checkpoints and automatic resume.
//!
//! Determinism: the weights come from the seed, the data order from the seed and the epoch, the
//! gradient of a thread's share does not depend on timing, and two shares add the same either
//! way round, so a run killed and resumed ends bit-identical to an uninterrupted one (with one
//! or two threads; with more, batch-norm statistics are averaged in an unspecified order).

use crate::batch::HostBatch;
use crate::checkpoint::{
    self, config_diff, latest_checkpoint, read_run_config, read_state, save_checkpoint, write_run_config,
    CheckpointError, DataPosition, RunConfig, TrainState,
};
use crate::config::Preset;
use crate::curves;
use crate::data::{BatchStream, DataError, ExampleSource, Loader};
use crate::loss::{AuxWeights, LossNorm};
use crate::metrics::{MetricsRecord, MetricsWriter};
use crate::model::{ModelError, TisaPlanner};
use crate::schedule::CosineSchedule;
use crate::set_loss::SetLossWeights;
use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer, MultiGradientsParams};
use burn::tensor::Device;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;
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
    /// Show the progress bar.
    pub progress: bool,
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
    }
}

fn scalar(t: burn::tensor::Tensor<1>) -> f64 {
    t.into_scalar::<f32>() as f64
}

fn adamw(train: &crate::config::TrainConfig) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(train.weight_decay as f32)
        .with_epsilon(1e-8)
        .with_grad_clipping(train.grad_clip_norm.map(|n| GradientClippingConfig::Norm(n as f32)))
        .init()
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
    let batch = host.to_device(range, device);
    let losses = fork.forward_train(&batch, norm, weights);
    let stats = StepStats {
        total: scalar(losses.total.clone()),
        ce: scalar(losses.ce),
        seg: losses.seg.map(scalar).unwrap_or(0.0),
        det: losses.det.map(|d| [scalar(d.total), scalar(d.class), scalar(d.boxes)]),
        correct: losses.correct.into_scalar::<i64>(),
    };
    let grads = GradientsParams::from_grads(losses.total.backward(), &fork);
    (grads, stats)
}

/// Gradients of the whole batch from `threads` forks, and the summed scalars.
fn batch_gradients(
    model: &TisaPlanner,
    host: &HostBatch,
    threads: usize,
    weights: AuxWeights,
    device: &Device,
) -> Result<(MultiGradientsParams, StepStats), TrainError> {
    let norm = LossNorm {
        tokens: (host.size * host.steps) as f64,
        seg_cells: host.seg_cells(),
        det: host.det_norm(model.config().detection_queries, &SetLossWeights::DETR),
    };
    let ranges = shares(host.size, threads);
    let results: Vec<(GradientsParams, StepStats)> = if ranges.len() == 1 {
        vec![share_gradients(
            model.clone().fork(device),
            host,
            ranges[0].clone(),
            norm,
            weights,
            device,
        )]
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = ranges
                .iter()
                .map(|r| {
                    let fork = model.clone().fork(device);
                    let r = r.clone();
                    scope.spawn(move || share_gradients(fork, host, r, norm, weights, device))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .map_err(|e| TrainError::Thread(format!("{:?}", e.downcast_ref::<String>())))
                })
                .collect::<Result<Vec<_>, _>>()
        })?
    };
    let mut multi = MultiGradientsParams::default();
    let mut stats = StepStats::default();
    for (grads, s) in results {
        stats += s;
        multi.grads.push((grads, device.clone()));
    }
    Ok((multi, stats))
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

/// The progress bar template of optimiser steps.
pub(crate) const STEPS_TEMPLATE: &str = "{elapsed_precise} [{bar:30}] {pos}/{len} {msg} (eta {eta})";

/// The progress bar template of scenes (preference mining, evaluation).
pub(crate) const SCENES_TEMPLATE: &str = "{elapsed_precise} [{bar:30}] {pos}/{len} scenes {msg} (eta {eta})";

/// A bar at `done` of `total` drawn with `template` (indicatif's syntax), or a hidden one.
pub(crate) fn progress_bar(show: bool, total: usize, done: usize, template: &str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total as u64);
    if let Ok(style) = ProgressStyle::with_template(template).map(|s| s.progress_chars("=> ")) {
        bar.set_style(style);
    }
    bar.set_position(done as u64);
    bar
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
    let run = open_run(run_dir, preset, data)?;
    let tc = &run.train;
    let threads = opts.threads.unwrap_or(tc.threads).max(1);
    let device = Device::flex().autodiff();
    let hash = config_hash(&run.model);

    let (mut model, mut optimizer, mut state, resumed_from) = match latest_checkpoint(run_dir)? {
        Some(ckpt) => {
            let state = read_state(&ckpt)?;
            let model = checkpoint::load_weights(&ckpt, &run.model, &device)?;
            let optimizer = checkpoint::load_optimizer(&ckpt, &state, adamw(tc))?;
            let step = state.step;
            (model, optimizer, state, Some(step))
        }
        None => {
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
            let state = TrainState {
                step: 0,
                schedule,
                data: DataPosition::default(),
                seed: tc.seed,
                config_hash: hash.clone(),
                examples_seen: 0,
                filtered_skipped: 0,
                elapsed_s: 0.0,
                files: Default::default(),
            };
            (TisaPlanner::new(&run.model, &device, tc.seed)?, adamw(tc), state, None)
        }
    };
    if let Some(steps) = opts.steps {
        if steps != state.schedule.total_steps {
            return Err(TrainError::Config(format!(
                "the run's schedule has {} steps; resume without --steps or with --steps {}",
                state.schedule.total_steps, state.schedule.total_steps
            )));
        }
    }
    let total = state.schedule.total_steps;
    let stream = BatchStream::new(source, run.model.clone(), tc.batch_size, state.seed, state.data)?
        .with_status_dropout(tc.status_dropout)
        .with_status_dropout_states(tc.status_dropout_states)
        .with_seg_pooling(tc.seg_pooling);
    let loader = Loader::spawn(stream, 3);
    let mut metrics = MetricsWriter::<MetricsRecord>::open(&run_dir.join(checkpoint::METRICS_FILE), state.step)?;
    let bar = progress_bar(opts.progress, total, state.step, STEPS_TEMPLATE);
    let started = Instant::now();
    let elapsed_before = state.elapsed_s;
    let first_step = state.step;
    let mut samples = 0u64;
    let mut last_loss = f64::NAN;
    let weights = AuxWeights {
        seg: tc.seg_weight,
        det: tc.det_weight,
    };
    // Sums since the last metrics record: steps, their stats, their action tokens.
    let mut window = (0usize, StepStats::default(), 0usize);

    while state.step < total {
        if opts.stop_after.is_some_and(|n| state.step >= n) {
            break;
        }
        let loaded = loader.next()?;
        let lr = state.schedule.lr(state.step);
        let (grads, stats) = batch_gradients(&model, &loaded.batch, threads, weights, &device)?;
        if !stats.total.is_finite() {
            return Err(TrainError::Diverged {
                step: state.step,
                loss: stats.total,
            });
        }
        model = optimizer.step_multi(lr, model, grads);
        // Folds the threads' batch-norm statistics into the shared running state.
        let _ = model.valid();
        state.step += 1;
        state.data = loaded.next;
        state.examples_seen += loaded.batch.size as u64;
        state.filtered_skipped += loaded.filtered;
        samples += loaded.batch.size as u64;
        last_loss = stats.total;
        let tokens = loaded.batch.size * loaded.batch.steps;
        window.0 += 1;
        window.1 += stats;
        window.2 += tokens;

        let elapsed = started.elapsed().as_secs_f64();
        let rate = samples as f64 / elapsed.max(1e-9);
        bar.set_position(state.step as u64);
        bar.set_message(format!("loss {:.3} lr {:.2e} {:.1} samples/s", stats.total, lr, rate));
        if state.step % tc.log_every == 0 || state.step == total {
            let (steps, sums, tokens) = window;
            let n = steps.max(1) as f64;
            let det = sums.det.map(|d| d.map(|v| v / n));
            metrics.write(&MetricsRecord {
                step: state.step,
                epoch: state.data.epoch,
                lr,
                loss: sums.total / n,
                ce: sums.ce / n,
                seg: sums.seg / n,
                det: det.map(|d| d[0]),
                det_class: det.map(|d| d[1]),
                det_box: det.map(|d| d[2]),
                token_accuracy: sums.correct as f64 / tokens.max(1) as f64,
                samples_per_s: rate,
                elapsed_s: elapsed_before + elapsed,
            })?;
            window = Default::default();
        }
        if state.step % tc.checkpoint_every == 0 || state.step == total {
            state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
            save_checkpoint(run_dir, &model, &optimizer, &state, 2)?;
            // The curve is a picture for people; failing to draw it must not stop training.
            if let Err(e) = curves::plot_run(run_dir) {
                bar.println(format!("warning: loss curve not drawn: {e}"));
            }
        }
    }
    bar.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();
    Ok(TrainReport {
        run_dir: run_dir.to_path_buf(),
        resumed_from,
        steps_done: state.step - first_step,
        total_steps: total,
        final_loss: last_loss,
        samples_per_s: samples as f64 / elapsed.max(1e-9),
        elapsed_s: elapsed,
        examples_seen: state.examples_seen,
        filtered_skipped: state.filtered_skipped,
    })
}

#[cfg(test)]
mod tests;
