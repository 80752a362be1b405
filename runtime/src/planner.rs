//! The plan loop, the one every runtime is driven by (tract and ONNX Runtime in the server, the
//! bench and the exporter's parity check; burn in the trainer's evaluation and preference mining).
//!
//! The encoder runs once over a batch of scenes; each scene's samples share its encoding; then T
//! single steps run with the KV cache over all rows at once. Each step's logits give an action
//! per row (greedy or sampled, `tisa_core::sampling`), `tisa_core` kinematics (f64) give the next
//! state, whose f32 form is the next step's `state` input. Sample i of a scene draws from
//! `sample_rng(seed, i)`, so a seed gives the same candidates in every runtime whose logits agree.
//! After the last step a [`Select`] picks each scene's plan among its candidates.
//!
//! Samples whose actions so far are the same have the same inputs at the next step, so they
//! share one decoder row ([`StepDecoder::regroup`] gathers the KV cache as they part): the first
//! step runs once per scene, and later steps once per distinct prefix. Each sample still draws
//! from its own stream, from its prefix's logits.
//!
//! The random draws do not depend on the batch, but a runtime's numbers may: ORT's rows are
//! bit-identical at any batch size and position, tract's can differ in the last bits with the
//! row's position (its matmul kernels treat edge rows differently), which is why the server
//! batches requests only where its start-up probe finds them exact.

use crate::candidate::{Candidate, MostLikely, Select};
use crate::encoding::{is_identity, EncoderInput};
use crate::error::RuntimeError;
use crate::runtime::{Runtime, StepDecoder};
use rollout::Rollout;
use std::time::Instant;
use tisa_core::actions::{ActionBins, JOINT_ACTIONS};
use tisa_core::kinematics::EgoState;
use tisa_core::manifest::Manifest;
use tisa_core::sampling::Sampling;
use tisa_core::trajectory::Horizon;

/// How to plan one scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanSpec {
    /// The speed that starts the rollout (m/s, ≥ 0).
    pub initial_speed: f64,
    pub samples: usize,
    pub sampling: Sampling,
    pub seed: u64,
    /// Decode the first sample greedily whatever `sampling` says, so that the greedy plan is
    /// always among the candidates (a selection that scores them can then never lose it). The
    /// other samples keep their own random streams, as without it.
    pub greedy_first: bool,
}

impl PlanSpec {
    /// One greedy plan from `initial_speed`.
    pub fn greedy(initial_speed: f64) -> PlanSpec {
        PlanSpec {
            initial_speed,
            samples: 1,
            sampling: Sampling::Greedy,
            seed: 0,
            greedy_first: false,
        }
    }

    /// The sampling of the `i`-th sample of this plan.
    pub fn sampling_of(&self, i: usize) -> Sampling {
        if self.greedy_first && i == 0 {
            Sampling::Greedy
        } else {
            self.sampling
        }
    }

    /// The candidates this plan samples: the most decoder rows it takes (rows whose actions so
    /// far agree share one).
    pub fn rows(&self) -> usize {
        self.samples.max(1)
    }
}

/// Whether the samples of a scene whose actions so far agree share one decoder row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RowSharing {
    /// One row per distinct prefix of actions: the loop's way.
    #[default]
    ByPrefix,
    /// One row per sample at every step: the same candidates (where a runtime's rows do not
    /// depend on the batch) at the cost of a row per sample; the reference the shared loop is
    /// checked and measured against.
    PerSample,
}

fn never() -> bool {
    false
}

/// One scene of a batch: how to plan it, how to choose its plan, and whether its caller has
/// given up (polled before every step).
#[derive(Clone, Copy)]
pub struct SceneTask<'a> {
    pub spec: &'a PlanSpec,
    pub select: &'a dyn Select,
    pub cancelled: &'a dyn Fn() -> bool,
}

impl<'a> SceneTask<'a> {
    /// The most likely candidate as the plan, never cancelled.
    pub fn new(spec: &'a PlanSpec) -> SceneTask<'a> {
        SceneTask {
            spec,
            select: &MostLikely,
            cancelled: &never,
        }
    }
}

/// Milliseconds spent in each stage. In a batch the encoder and the steps are the batch's (shared
/// by its scenes); the sampling is this scene's rows only.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanTiming {
    pub encoder_ms: f64,
    pub steps_ms: Vec<f64>,
    /// Choosing actions and kinematics, all steps together.
    pub sampling_ms: f64,
    pub total_ms: f64,
}

/// The encoder and decoder calls a plan shared: how many scenes, how many decoder rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchShare {
    pub requests: usize,
    pub rows: usize,
}

/// One scene's plan.
#[derive(Debug, Clone)]
pub struct PlanOutput {
    pub candidates: Vec<Candidate>,
    /// The candidate the scene's [`Select`] chose.
    pub best: usize,
    pub timing: PlanTiming,
    pub batch: BatchShare,
}

#[derive(Debug, Clone, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("the model produced {0}")]
    BadOutput(String),
    #[error("cancelled after {0} steps")]
    Cancelled(usize),
    #[error("choosing the plan among the candidates: {0}")]
    Select(String),
    #[error("{0}")]
    Input(String),
}

/// What every plan of one model shares: its action bins and horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct Planner {
    pub bins: ActionBins,
    pub horizon: Horizon,
}

pub(crate) fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

impl Planner {
    /// The bins and horizon a model was exported with.
    pub fn of(manifest: &Manifest) -> Planner {
        Planner {
            bins: manifest.actions.clone(),
            horizon: manifest.horizon,
        }
    }

    /// Plans one scene (`input` of batch 1) and returns its plan.
    pub fn plan(
        &self,
        runtime: &dyn Runtime,
        input: &EncoderInput,
        task: SceneTask<'_>,
    ) -> Result<PlanOutput, PlanError> {
        self.plan_scenes(runtime, input, &[task])?
            .pop()
            .unwrap_or_else(|| Err(PlanError::BadOutput("no plan".into())))
    }

    /// Plans the scenes of `input` (one per row, `tasks[b]` for row b) with one encoder call and
    /// one decoder over all their samples (each scene's rows contiguous, in order). A scene whose
    /// rows go wrong (cancelled, non-finite logits, no selection) fails alone; `Err` is a failure
    /// of the whole batch (the runtime's).
    pub fn plan_scenes(
        &self,
        runtime: &dyn Runtime,
        input: &EncoderInput,
        tasks: &[SceneTask<'_>],
    ) -> Result<Vec<Result<PlanOutput, PlanError>>, PlanError> {
        self.plan_scenes_observed(runtime, input, tasks, RowSharing::ByPrefix, &mut |_, _| {})
    }

    /// [`Planner::plan_scenes`] with the rows shared as `sharing` says, showing
    /// `observe(k, logits)` the logits of every decoder row after step k (the parity check
    /// compares them across runtimes).
    pub fn plan_scenes_observed(
        &self,
        runtime: &dyn Runtime,
        input: &EncoderInput,
        tasks: &[SceneTask<'_>],
        sharing: RowSharing,
        observe: &mut dyn FnMut(usize, &[f32]),
    ) -> Result<Vec<Result<PlanOutput, PlanError>>, PlanError> {
        let start = Instant::now();
        if input.batch() != tasks.len() {
            return Err(PlanError::Input(format!(
                "{} scenes in the input for {} tasks",
                input.batch(),
                tasks.len()
            )));
        }
        let t_enc = Instant::now();
        let encoded = runtime.encode(input)?;
        if encoded.batch() != tasks.len() {
            return Err(PlanError::BadOutput(format!(
                "an encoding of {} rows for {} scenes",
                encoded.batch(),
                tasks.len()
            )));
        }
        let rollout = Rollout::new(tasks, self.horizon.steps, sharing);
        let mut decoder = runtime.decoder(&encoded, &rollout.encoding_rows())?;
        decoder.reserve(tasks.iter().map(|t| t.spec.rows()).sum())?;
        let timing = PlanTiming {
            encoder_ms: ms(t_enc),
            ..Default::default()
        };
        self.decode(&mut *decoder, tasks, rollout, timing, start, observe)
    }

    /// The step loop over every row: the rows of `tasks[0]` first, then those of `tasks[1]`, and
    /// so on. Rows of a scene whose actions so far are the same share one decoder row (all of a
    /// scene's rows at the first step), so a step runs once per distinct prefix, not per sample.
    /// A scene that is cancelled or whose logits are not finite stops being sampled (its rows
    /// leave the decoder at the next step); the loop ends when all have stopped.
    fn decode(
        &self,
        decoder: &mut dyn StepDecoder,
        tasks: &[SceneTask<'_>],
        mut rollout: Rollout,
        mut timing: PlanTiming,
        start: Instant,
        observe: &mut dyn FnMut(usize, &[f32]),
    ) -> Result<Vec<Result<PlanOutput, PlanError>>, PlanError> {
        let steps = self.horizon.steps;
        let mut inputs: Vec<[f32; 4]> = Vec::new();
        for k in 0..steps {
            rollout.poll_cancelled(tasks, k);
            if rollout.all_stopped() {
                break;
            }
            inputs.clear();
            inputs.extend(rollout.decoder_states().map(EgoState::to_input));
            let t_step = Instant::now();
            let logits = decoder.step(&inputs)?;
            timing.steps_ms.push(ms(t_step));
            if logits.len() != inputs.len() * JOINT_ACTIONS {
                return Err(PlanError::BadOutput(format!(
                    "{} logits for {} rows of {JOINT_ACTIONS}",
                    logits.len(),
                    inputs.len()
                )));
            }
            observe(k, logits);
            let parents = rollout.advance(self, tasks, k, logits)?;
            if k + 1 < steps && !rollout.all_stopped() && !is_identity(&parents, inputs.len()) {
                decoder.regroup(&parents)?;
            }
        }
        timing.total_ms = ms(start);
        Ok(rollout.into_plans(tasks, timing))
    }
}

mod rollout;
#[cfg(test)]
mod tests;
