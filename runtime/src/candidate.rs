//! A planned trajectory, and the choice of the one to drive among a scene's candidates.
//!
//! The loop samples candidates; which of them becomes the plan is a separate step ([`Select`]),
//! so that a selection that looks beyond the policy's own likelihood (scoring the candidates
//! against the scene) plugs in without touching the loop. Today's choice is [`MostLikely`].

use tisa_core::actions::ActionIndex;
use tisa_core::kinematics::{Action, EgoState};
use tisa_core::trajectory::Trajectory;

/// One planned trajectory: the actions chosen at each of the T steps and the states they lead to.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The state at t, in its own frame: the origin at the initial speed.
    pub initial: EgoState,
    pub action_indices: Vec<ActionIndex>,
    /// The bin values of `action_indices`.
    pub actions: Vec<Action>,
    /// The state after each action, in the frame of t.
    pub states: Vec<EgoState>,
    /// Σ_k log softmax(logits_k)[action_k] at temperature 1: the policy's sequence log-probability.
    pub log_prob: f64,
}

impl Candidate {
    pub(crate) fn starting(initial: EgoState, steps: usize) -> Candidate {
        Candidate {
            initial,
            action_indices: Vec::with_capacity(steps),
            actions: Vec::with_capacity(steps),
            states: Vec::with_capacity(steps),
            log_prob: 0.0,
        }
    }

    /// The candidate as a trajectory at 0, Δt, …, T·Δt.
    pub fn trajectory(&self, dt: f64) -> Trajectory {
        Trajectory::from_states(&self.initial, &self.states, dt, self.actions.clone())
    }
}

/// Chooses the plan among one scene's candidates (called once per scene, after the last step).
pub trait Select: Sync {
    /// The index of the chosen candidate; `Err` says why none could be chosen.
    fn select(&self, candidates: &[Candidate]) -> Result<usize, String>;
}

/// The highest log-probability, the first on ties: with one greedy sample, the greedy plan.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MostLikely;

impl Select for MostLikely {
    fn select(&self, candidates: &[Candidate]) -> Result<usize, String> {
        let mut best = None::<usize>;
        for (i, c) in candidates.iter().enumerate() {
            if best.is_none_or(|b| c.log_prob > candidates[b].log_prob) {
                best = Some(i);
            }
        }
        best.ok_or_else(|| "no candidates to choose from".to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn with_log_prob(log_prob: f64) -> Candidate {
        Candidate {
            log_prob,
            ..Candidate::starting(EgoState::initial(5.0), 0)
        }
    }

    #[test]
    fn most_likely_is_the_highest_log_probability_first_on_ties() {
        let c = [with_log_prob(-3.0), with_log_prob(-1.0), with_log_prob(-1.0)];
        assert_eq!(MostLikely.select(&c), Ok(1));
        assert_eq!(MostLikely.select(&c[..1]), Ok(0));
        assert!(MostLikely.select(&[]).is_err());
    }

    #[test]
    fn a_candidate_is_a_trajectory_from_its_initial_state() {
        let mut c = with_log_prob(0.0);
        let action = Action {
            accel: 1.0,
            yaw_rate: 0.0,
        };
        c.actions.push(action);
        c.states.push(tisa_core::kinematics::step(&c.initial, action, 0.5));
        let t = c.trajectory(0.5);
        assert_eq!(t.timestamps, vec![0.0, 0.5]);
        assert_eq!(t.speeds, vec![5.0, 5.5]);
    }
}
