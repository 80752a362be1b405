//! DPO as the step loop's objective: a step's preference scenes from the loader, the group DPO
//! loss and its gradients, a `DpoRecord` every `log_every` steps and the greedy val PDMS every
//! `val_every`.

use super::batches::{LoadedStep, StepLoader};
use super::gradients::{step_gradients, StepStats};
use super::{DpoConfig, DpoError, DpoRecord};
use crate::data::ExampleSource;
use crate::eval::{evaluate_model, EvalOptions};
use crate::metrics::MetricsWriter;
use crate::model::TisaPlanner;
use crate::step_loop::{LogPoint, Objective, StepBatch};
use crate::watch::RunKind;
use burn::module::Module;
use burn::optim::MultiGradientsParams;
use burn::tensor::Device;
use std::sync::Arc;
use tisa_scenes::PdmSummary;

/// The greedy PDMS of `model` on the first `val_scenes` scenes of `source`.
pub(super) fn validate(
    model: &TisaPlanner,
    source: &dyn ExampleSource,
    cfg: &DpoConfig,
    step: usize,
) -> Result<PdmSummary, DpoError> {
    let report = evaluate_model(
        &model.valid(),
        "dpo",
        step,
        source,
        &EvalOptions {
            limit: Some(cfg.val_scenes),
            batch: 32,
            watch: Default::default(),
            pictures: None,
            imitation_metrics: false,
        },
    )?;
    report
        .pdm
        .ok_or_else(|| DpoError::Config("the validation data has no scenes to score".into()))
}

pub(super) struct Dpo<'a> {
    pub(super) loader: StepLoader,
    pub(super) cfg: &'a DpoConfig,
    pub(super) device: Device,
    pub(super) metrics: MetricsWriter<DpoRecord>,
    pub(super) val: Option<Arc<dyn ExampleSource>>,
    /// The last validation, at start or after a step.
    pub(super) last_val: Option<PdmSummary>,
}

impl Objective for Dpo<'_> {
    type Batch = LoadedStep;
    type Stats = StepStats;
    type Error = DpoError;
    const EXAMPLES: &'static str = "scenes";
    const RUN: RunKind = RunKind::Dpo;

    fn next_batch(&mut self) -> Result<StepBatch<LoadedStep>, DpoError> {
        let loaded = self.loader.next()?;
        Ok(StepBatch {
            next: loaded.next,
            examples: loaded.scenes,
            filtered: 0,
            batch: loaded,
        })
    }

    fn gradients(
        &self,
        model: &TisaPlanner,
        loaded: &LoadedStep,
    ) -> Result<(MultiGradientsParams, StepStats), DpoError> {
        step_gradients(model, loaded, self.cfg, &self.device)
    }

    fn loss(stats: &StepStats) -> f64 {
        stats.loss
    }

    fn diverged(step: usize, loss: f64) -> DpoError {
        DpoError::Diverged { step, loss }
    }

    fn logs_at(&self, step: usize, total: usize) -> bool {
        let validates = self.val.is_some() && (step.is_multiple_of(self.cfg.val_every) || step == total);
        step.is_multiple_of(self.cfg.log_every) || step == total || validates
    }

    fn log(&mut self, model: &TisaPlanner, at: &LogPoint, window: &StepStats, steps: usize) -> Result<(), DpoError> {
        let val = match &self.val {
            Some(source) if at.step.is_multiple_of(self.cfg.val_every) || at.step == at.total => {
                Some(validate(model, source.as_ref(), self.cfg, at.step)?)
            }
            _ => None,
        };
        if val.is_some() {
            self.last_val = val;
        }
        self.metrics.write(&DpoRecord {
            step: at.step,
            epoch: at.epoch,
            lr: at.lr,
            scenes_per_s: Some(at.rate),
            elapsed_s: at.elapsed_s,
            val,
            ..DpoRecord::of_window(window, steps)
        })?;
        Ok(())
    }
}
