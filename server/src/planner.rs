//! The planning loop: the encoder once, then T single steps with the KV cache. Each step's logits
//! give an action (greedy or sampled, `tisa_core::sampling`), `tisa_core` kinematics (f64) give
//! the next state, whose f32 form is the next step's `state` input. Several samples run as one
//! batch; sample i draws from `sample_rng(seed, i)`, so a seed gives the same plan at any batch.

use crate::runtime::{EncoderInput, Runtime, RuntimeError};
use std::time::Instant;
use tisa_core::actions::{ActionBins, ActionIndex, JOINT_ACTIONS};
use tisa_core::kinematics::{step, Action, EgoState};
use tisa_core::sampling::{sample_rng, Sampler, Sampling};
use tisa_core::trajectory::Horizon;

/// What to plan: the encoder's inputs for one scene (batch 1) and how to choose actions.
#[derive(Debug, Clone)]
pub struct PlanSpec {
    pub input: EncoderInput,
    /// The speed that starts the rollout (m/s, ≥ 0).
    pub initial_speed: f64,
    pub samples: usize,
    pub sampling: Sampling,
    pub seed: u64,
}

/// One planned trajectory: the states after each of the T steps.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    pub states: Vec<EgoState>,
    pub actions: Vec<Action>,
    pub action_indices: Vec<usize>,
    /// Σ_k log softmax(logits_k)[action_k], at temperature 1.
    pub log_prob: f64,
}

/// Milliseconds spent in each stage.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanTiming {
    pub encoder_ms: f64,
    pub steps_ms: Vec<f64>,
    /// Choosing actions and kinematics, all steps together.
    pub sampling_ms: f64,
    pub total_ms: f64,
}

#[derive(Debug, Clone)]
pub struct PlanOutput {
    pub candidates: Vec<Candidate>,
    /// The candidate with the highest log-probability (the first on ties).
    pub best: usize,
    pub timing: PlanTiming,
}

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    #[error("the model produced {0}")]
    BadOutput(String),
    #[error("cancelled after {0} steps")]
    Cancelled(usize),
}

/// The fixed parts of every plan of one model.
#[derive(Debug, Clone)]
pub struct Planner {
    pub bins: ActionBins,
    pub horizon: Horizon,
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

impl Planner {
    /// Runs one plan. `cancelled` is polled before every step.
    pub fn plan(
        &self,
        runtime: &dyn Runtime,
        spec: &PlanSpec,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<PlanOutput, PlanError> {
        let start = Instant::now();
        let n = spec.samples.max(1);
        let t_enc = Instant::now();
        let encoded = runtime.encode(&spec.input)?;
        let encoded = if n > 1 { encoded.repeat_batch(n) } else { encoded };
        let mut timing = PlanTiming {
            encoder_ms: ms(t_enc),
            ..Default::default()
        };

        let mut decoder = runtime.decoder(&encoded)?;
        let mut states = vec![EgoState::initial(spec.initial_speed); n];
        let mut rngs: Vec<_> = (0..n).map(|i| sample_rng(spec.seed, i as u64)).collect();
        let steps = self.horizon.steps;
        let mut candidates: Vec<Candidate> = (0..n)
            .map(|_| Candidate {
                states: Vec::with_capacity(steps),
                actions: Vec::with_capacity(steps),
                action_indices: Vec::with_capacity(steps),
                log_prob: 0.0,
            })
            .collect();
        let mut inputs: Vec<[f32; 4]> = Vec::with_capacity(n);
        let mut sampler = Sampler::new();
        for k in 0..steps {
            if cancelled() {
                return Err(PlanError::Cancelled(k));
            }
            inputs.clear();
            inputs.extend(states.iter().map(EgoState::to_input));
            let t_step = Instant::now();
            let logits = decoder.step(&inputs)?;
            timing.steps_ms.push(ms(t_step));
            if logits.len() != n * JOINT_ACTIONS {
                return Err(PlanError::BadOutput(format!(
                    "{} logits for {n} rows of {JOINT_ACTIONS}",
                    logits.len()
                )));
            }
            let t_choose = Instant::now();
            for (i, row) in logits.chunks_exact(JOINT_ACTIONS).enumerate() {
                // Branch-free, so it vectorises; it also brings the row into cache for the sampler.
                if !row.iter().fold(true, |ok, l| ok & l.is_finite()) {
                    return Err(PlanError::BadOutput(format!("non-finite logits at step {k}")));
                }
                let choice = sampler.choose(row, spec.sampling, &mut rngs[i]);
                let index = choice.index;
                let action = self.bins.action(ActionIndex(index as u16));
                let c = &mut candidates[i];
                c.log_prob += choice.log_prob;
                states[i] = step(&states[i], action, self.horizon.dt);
                c.states.push(states[i]);
                c.actions.push(action);
                c.action_indices.push(index);
            }
            timing.sampling_ms += ms(t_choose);
        }
        let best = best_candidate(&candidates);
        timing.total_ms = ms(start);
        Ok(PlanOutput {
            candidates,
            best,
            timing,
        })
    }
}

/// The index of the highest log-probability, the first on ties.
pub fn best_candidate(candidates: &[Candidate]) -> usize {
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate() {
        if c.log_prob > candidates[best].log_prob {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(lp: f64) -> Candidate {
        Candidate {
            states: vec![],
            actions: vec![],
            action_indices: vec![],
            log_prob: lp,
        }
    }

    #[test]
    fn best_is_the_most_likely_first_on_ties() {
        assert_eq!(best_candidate(&[cand(-3.0), cand(-1.0), cand(-1.0)]), 1);
        assert_eq!(best_candidate(&[cand(-1.0)]), 0);
    }
}
