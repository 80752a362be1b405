//! The optimiser loop that imitation (`train`) and DPO (`dpo`) share: resume from the run's
//! latest checkpoint or start it, then step by step load a batch, take the gradients of its
//! shares on forks of the model (one thread each), apply AdamW at the schedule's rate, log on
//! the objective's cadence and checkpoint on the run's, telling the watcher ([`Watch`]) how far
//! it is and when a checkpoint is written. What a step computes and what a log
//! line holds belong to the objective ([`Objective`]); everything about when and in what order
//! is here, once, so that a resumed run of either kind ends as an uninterrupted one.

use crate::checkpoint::{
    self, latest_checkpoint, read_state, save_checkpoint, CheckpointError, DataPosition, TrainState,
};
use crate::model::TisaPlanner;
use crate::schedule::CosineSchedule;
use crate::watch::{RunKind, Watch};
use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer, MultiGradientsParams};
use burn::tensor::Device;
use std::path::Path;
use std::time::Instant;
use tisa_core::ModelConfig;

/// AdamW as both kinds of run use it (ε 1e-8, optional clipping of the gradient norm).
pub(crate) fn adamw(weight_decay: f64, grad_clip_norm: Option<f64>) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(weight_decay as f32)
        .with_epsilon(1e-8)
        .with_grad_clipping(grad_clip_norm.map(|n| GradientClippingConfig::Norm(n as f32)))
        .init()
}

/// The gradients of each share on its own fork of `model` — one thread per share, the calling
/// thread when there is one — ready for `step_multi`, and what `f` measured on each share.
pub(crate) fn fork_gradients<S: Sync, T: Send>(
    model: &TisaPlanner,
    shares: &[S],
    device: &Device,
    f: impl Fn(TisaPlanner, &S) -> (GradientsParams, T) + Sync,
) -> Result<(MultiGradientsParams, Vec<T>), String> {
    let results: Vec<(GradientsParams, T)> = if let [share] = shares {
        vec![f(model.clone().fork(device), share)]
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = shares
                .iter()
                .map(|share| {
                    let fork = model.clone().fork(device);
                    let f = &f;
                    scope.spawn(move || f(fork, share))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().map_err(|e| format!("{:?}", e.downcast_ref::<String>())))
                .collect::<Result<Vec<_>, _>>()
        })?
    };
    let mut multi = MultiGradientsParams::default();
    let mut measured = Vec::with_capacity(results.len());
    for (grads, m) in results {
        multi.grads.push((grads, device.clone()));
        measured.push(m);
    }
    Ok((multi, measured))
}

/// A run being optimised: its weights, optimiser and state, and the step it resumed from.
pub(crate) struct Optimised {
    pub model: TisaPlanner,
    pub optimizer: ModuleOptimizer,
    pub state: TrainState,
    pub resumed_from: Option<usize>,
}

impl Optimised {
    /// The run in `run_dir` at its latest checkpoint, or, when it has none, `start()`'s initial
    /// weights and state with a fresh `optimizer`.
    pub(crate) fn resume_or_start<E: From<CheckpointError>>(
        run_dir: &Path,
        model: &ModelConfig,
        device: &Device,
        optimizer: ModuleOptimizer,
        start: impl FnOnce() -> Result<(TisaPlanner, TrainState), E>,
    ) -> Result<Optimised, E> {
        if let Some(ckpt) = latest_checkpoint(run_dir)? {
            let state = read_state(&ckpt)?;
            let weights = checkpoint::load_weights(&ckpt, model, device)?;
            let optimizer = checkpoint::load_optimizer(&ckpt, &state, optimizer)?;
            let resumed_from = Some(state.step);
            return Ok(Optimised {
                model: weights,
                optimizer,
                state,
                resumed_from,
            });
        }
        let (model, state) = start()?;
        Ok(Optimised {
            model,
            optimizer,
            state,
            resumed_from: None,
        })
    }
}

/// The state of a run before its first step: `schedule`, the data at its start, `seed`.
pub(crate) fn fresh_state(schedule: CosineSchedule, seed: u64, config_hash: String) -> TrainState {
    TrainState {
        step: 0,
        schedule,
        data: DataPosition::default(),
        seed,
        config_hash,
        examples_seen: 0,
        filtered_skipped: 0,
        elapsed_s: 0.0,
        files: Default::default(),
    }
}

/// One step's batch as the objective loaded it.
pub(crate) struct StepBatch<B> {
    pub batch: B,
    /// Where the data stands after this batch (saved with the checkpoint).
    pub next: DataPosition,
    /// Training examples in it (samples or preference scenes), and filtered ones skipped.
    pub examples: usize,
    pub filtered: u64,
}

/// Where the loop stands when the objective logs.
pub(crate) struct LogPoint {
    /// The step just taken, of the schedule's `total`.
    pub step: usize,
    pub total: usize,
    pub epoch: u64,
    pub lr: f64,
    /// Examples per second over this invocation.
    pub rate: f64,
    /// Training time of the run, resumed invocations included.
    pub elapsed_s: f64,
}

/// What differs between imitation and DPO: the batches, the loss and its gradients, what a
/// step measures and what a log line holds.
pub(crate) trait Objective {
    type Batch;
    /// What a step measures; summed over the steps since the last log line.
    type Stats: Copy + Default + std::ops::AddAssign;
    type Error: From<CheckpointError>;
    /// Names the examples in the progress status ("samples", "scenes").
    const EXAMPLES: &'static str;
    /// The kind of run, for the watcher's checkpoint (which curves it draws).
    const RUN: RunKind;

    fn next_batch(&mut self) -> Result<StepBatch<Self::Batch>, Self::Error>;
    fn gradients(
        &self,
        model: &TisaPlanner,
        batch: &Self::Batch,
    ) -> Result<(MultiGradientsParams, Self::Stats), Self::Error>;
    fn loss(stats: &Self::Stats) -> f64;
    fn diverged(step: usize, loss: f64) -> Self::Error;
    /// Runs after each update (imitation folds the forks' batch-norm statistics here).
    fn after_update(&self, _model: &TisaPlanner) {}
    /// Whether the step just taken (`step` of `total`) writes a log line.
    fn logs_at(&self, step: usize, total: usize) -> bool;
    /// Writes the log line of the `steps` steps summed in `window`.
    fn log(
        &mut self,
        model: &TisaPlanner,
        at: &LogPoint,
        window: &Self::Stats,
        steps: usize,
    ) -> Result<(), Self::Error>;
}

/// When the loop checkpoints and where it stops.
pub(crate) struct Cadence {
    pub checkpoint_every: usize,
    /// Stop before this step without a final checkpoint, as if the process were killed.
    pub stop_after: Option<usize>,
}

/// What one invocation of the loop did.
pub(crate) struct LoopEnd {
    pub steps_done: usize,
    /// The last step's loss (NaN when no step ran).
    pub last_loss: f64,
    pub examples: u64,
    pub elapsed_s: f64,
}

impl LoopEnd {
    pub(crate) fn rate(&self) -> f64 {
        self.examples as f64 / self.elapsed_s.max(1e-9)
    }
}

/// Steps `run` to the end of its schedule (or `cadence.stop_after`), checkpointing in
/// `run_dir`; returns the run as it ends.
pub(crate) fn run_steps<O: Objective>(
    run_dir: &Path,
    run: Optimised,
    objective: &mut O,
    cadence: &Cadence,
    watch: &dyn Watch,
) -> Result<(Optimised, LoopEnd), O::Error> {
    let Optimised {
        mut model,
        mut optimizer,
        mut state,
        resumed_from,
    } = run;
    let total = state.schedule.total_steps;
    let first_step = state.step;
    let elapsed_before = state.elapsed_s;
    let started = Instant::now();
    let mut examples = 0u64;
    let mut last_loss = f64::NAN;
    let (mut window, mut window_steps) = (O::Stats::default(), 0usize);

    while state.step < total {
        if cadence.stop_after.is_some_and(|n| state.step >= n) {
            break;
        }
        let loaded = objective.next_batch()?;
        let lr = state.schedule.lr(state.step);
        let (grads, stats) = objective.gradients(&model, &loaded.batch)?;
        let loss = O::loss(&stats);
        if !loss.is_finite() {
            return Err(O::diverged(state.step, loss));
        }
        model = optimizer.step_multi(lr, model, grads);
        objective.after_update(&model);
        state.step += 1;
        state.data = loaded.next;
        state.examples_seen += loaded.examples as u64;
        state.filtered_skipped += loaded.filtered;
        examples += loaded.examples as u64;
        last_loss = loss;
        window += stats;
        window_steps += 1;

        let elapsed = started.elapsed().as_secs_f64();
        let rate = examples as f64 / elapsed.max(1e-9);
        watch.progress(
            state.step,
            &format!("loss {loss:.4} lr {lr:.2e} {rate:.1} {}/s", O::EXAMPLES),
        );
        if objective.logs_at(state.step, total) {
            let at = LogPoint {
                step: state.step,
                total,
                epoch: state.data.epoch,
                lr,
                rate,
                elapsed_s: elapsed_before + started.elapsed().as_secs_f64(),
            };
            objective.log(&model, &at, &window, window_steps)?;
            (window, window_steps) = (O::Stats::default(), 0);
        }
        if state.step % cadence.checkpoint_every == 0 || state.step == total {
            state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
            save_checkpoint(run_dir, &model, &optimizer, &state, 2)?;
            watch.checkpoint(run_dir, O::RUN);
        }
    }
    let end = LoopEnd {
        steps_done: state.step - first_step,
        last_loss,
        examples,
        elapsed_s: started.elapsed().as_secs_f64(),
    };
    let run = Optimised {
        model,
        optimizer,
        state,
        resumed_from,
    };
    Ok((run, end))
}
