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
//! The random draws do not depend on the batch, but a runtime's numbers may: ORT's rows are
//! bit-identical at any batch size and position, tract's can differ in the last bits with the
//! row's position (its matmul kernels treat edge rows differently), which is why the server
//! batches requests only where its start-up probe finds them exact.

use crate::candidate::{Candidate, MostLikely, Select};
use crate::encoding::EncoderInput;
use crate::error::RuntimeError;
use crate::runtime::{Runtime, StepDecoder};
use rand_chacha::ChaCha8Rng;
use std::ops::Range;
use std::time::Instant;
use tisa_core::actions::{ActionBins, ActionIndex, JOINT_ACTIONS};
use tisa_core::kinematics::{step, EgoState};
use tisa_core::manifest::Manifest;
use tisa_core::sampling::{sample_rng, Sampler, Sampling};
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

    /// The decoder rows this plan takes: one per sample.
    pub fn rows(&self) -> usize {
        self.samples.max(1)
    }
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

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// The rows of one scene while the loop runs.
struct SceneRows {
    rows: Range<usize>,
    stopped: Option<PlanError>,
    sampling_ms: f64,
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
        self.plan_scenes_observed(runtime, input, tasks, &mut |_, _| {})
    }

    /// [`Planner::plan_scenes`], showing `observe(k, logits)` the logits of every row after step k
    /// (the parity check compares them across runtimes).
    pub fn plan_scenes_observed(
        &self,
        runtime: &dyn Runtime,
        input: &EncoderInput,
        tasks: &[SceneTask<'_>],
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
        let rows: Vec<usize> = tasks
            .iter()
            .enumerate()
            .flat_map(|(scene, t)| std::iter::repeat_n(scene, t.spec.rows()))
            .collect();
        let mut decoder = runtime.decoder(&encoded, &rows)?;
        let timing = PlanTiming {
            encoder_ms: ms(t_enc),
            ..Default::default()
        };
        self.decode(&mut *decoder, tasks, timing, start, observe)
    }

    /// The step loop over every row: the rows of `tasks[0]` first, then those of `tasks[1]`, and
    /// so on. A scene that is cancelled or whose logits are not finite stops being sampled (its
    /// rows still run with the others); the loop ends when all have stopped.
    fn decode(
        &self,
        decoder: &mut dyn StepDecoder,
        tasks: &[SceneTask<'_>],
        mut timing: PlanTiming,
        start: Instant,
        observe: &mut dyn FnMut(usize, &[f32]),
    ) -> Result<Vec<Result<PlanOutput, PlanError>>, PlanError> {
        let steps = self.horizon.steps;
        let mut rollout = Rollout::new(tasks, steps);
        let n = rollout.states.len();
        let mut inputs: Vec<[f32; 4]> = Vec::with_capacity(n);
        let mut sampler = Sampler::new();
        for k in 0..steps {
            rollout.poll_cancelled(tasks, k);
            if rollout.scenes.iter().all(|s| s.stopped.is_some()) {
                break;
            }
            inputs.clear();
            inputs.extend(rollout.states.iter().map(EgoState::to_input));
            let t_step = Instant::now();
            let logits = decoder.step(&inputs)?;
            timing.steps_ms.push(ms(t_step));
            if logits.len() != n * JOINT_ACTIONS {
                return Err(PlanError::BadOutput(format!(
                    "{} logits for {n} rows of {JOINT_ACTIONS}",
                    logits.len()
                )));
            }
            observe(k, logits);
            rollout.advance(self, tasks, k, logits, &mut sampler)?;
        }
        timing.total_ms = ms(start);
        Ok(rollout.into_plans(tasks, timing))
    }
}

/// Every row's state, random stream and candidate while the plan loop runs, grouped by scene.
struct Rollout {
    scenes: Vec<SceneRows>,
    states: Vec<EgoState>,
    rngs: Vec<ChaCha8Rng>,
    candidates: Vec<Candidate>,
}

impl Rollout {
    /// Each task's rows at its initial speed, sample i of a task drawing from `sample_rng(seed, i)`.
    fn new(tasks: &[SceneTask<'_>], steps: usize) -> Rollout {
        let mut scenes = Vec::with_capacity(tasks.len());
        let mut states = Vec::new();
        let mut rngs = Vec::new();
        for t in tasks {
            let first = states.len();
            states.extend(std::iter::repeat_n(
                EgoState::initial(t.spec.initial_speed),
                t.spec.rows(),
            ));
            rngs.extend((0..t.spec.rows()).map(|i| sample_rng(t.spec.seed, i as u64)));
            scenes.push(SceneRows {
                rows: first..states.len(),
                stopped: None,
                sampling_ms: 0.0,
            });
        }
        let candidates = states.iter().map(|s| Candidate::starting(*s, steps)).collect();
        Rollout {
            scenes,
            states,
            rngs,
            candidates,
        }
    }

    /// Stops the scenes whose callers have given up before step `k`.
    fn poll_cancelled(&mut self, tasks: &[SceneTask<'_>], k: usize) {
        for (t, scene) in tasks.iter().zip(&mut self.scenes) {
            if scene.stopped.is_none() && (t.cancelled)() {
                scene.stopped = Some(PlanError::Cancelled(k));
            }
        }
    }

    /// Step `k`'s action for every row of the scenes still sampled, from its row of `logits`,
    /// and the state it leads to.
    fn advance(
        &mut self,
        planner: &Planner,
        tasks: &[SceneTask<'_>],
        k: usize,
        logits: &[f32],
        sampler: &mut Sampler,
    ) -> Result<(), PlanError> {
        for (t, scene) in tasks.iter().zip(&mut self.scenes) {
            if scene.stopped.is_some() {
                continue;
            }
            let t_choose = Instant::now();
            for i in scene.rows.clone() {
                let row = &logits[i * JOINT_ACTIONS..(i + 1) * JOINT_ACTIONS];
                // Branch-free, so it vectorises; it also brings the row into cache for the sampler.
                if !row.iter().fold(true, |ok, l| ok & l.is_finite()) {
                    scene.stopped = Some(PlanError::BadOutput(format!("non-finite logits at step {k}")));
                    break;
                }
                let sampling = t.spec.sampling_of(i - scene.rows.start);
                let choice = sampler.choose(row, sampling, &mut self.rngs[i]);
                let index = ActionIndex::new(choice.index)
                    .ok_or_else(|| PlanError::BadOutput(format!("action {} outside the vocabulary", choice.index)))?;
                let action = planner.bins.action(index);
                self.states[i] = step(&self.states[i], action, planner.horizon.dt);
                let c = &mut self.candidates[i];
                c.log_prob += choice.log_prob;
                c.states.push(self.states[i]);
                c.actions.push(action);
                c.action_indices.push(index);
            }
            scene.sampling_ms += ms(t_choose);
        }
        Ok(())
    }

    /// Each scene's plan: the candidate its [`Select`] chose, or why it has none.
    fn into_plans(self, tasks: &[SceneTask<'_>], timing: PlanTiming) -> Vec<Result<PlanOutput, PlanError>> {
        let batch = BatchShare {
            requests: tasks.len(),
            rows: self.states.len(),
        };
        let mut rest = self.candidates.into_iter();
        tasks
            .iter()
            .zip(self.scenes)
            .map(|(t, scene)| {
                let candidates: Vec<Candidate> = rest.by_ref().take(scene.rows.len()).collect();
                if let Some(e) = scene.stopped {
                    return Err(e);
                }
                let best = t.select.select(&candidates).map_err(PlanError::Select)?;
                if best >= candidates.len() {
                    return Err(PlanError::Select(format!(
                        "candidate {best} chosen among {}",
                        candidates.len()
                    )));
                }
                Ok(PlanOutput {
                    best,
                    candidates,
                    timing: PlanTiming {
                        sampling_ms: scene.sampling_ms,
                        ..timing.clone()
                    },
                    batch,
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests;
