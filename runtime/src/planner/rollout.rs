//! The plan loop's bookkeeping: every sample's state, random stream and candidate, and the
//! decoder rows they share. Samples of one scene whose actions so far are the same have the same
//! state and the same KV cache, so they share one decoder row; when their actions part, each
//! action taken gets a row of its own, continuing the row they shared.

use super::{ms, BatchShare, PlanError, PlanOutput, PlanTiming, Planner, RowSharing, SceneTask};
use crate::candidate::Candidate;
use rand_chacha::ChaCha8Rng;
use std::ops::Range;
use std::time::Instant;
use tisa_core::actions::{ActionIndex, JOINT_ACTIONS};
use tisa_core::kinematics::{step, EgoState};
use tisa_core::sampling::{sample_rng, Sampler, Sampling};

/// The samples of one scene while the loop runs.
struct SceneRows {
    /// Its samples (indices of `Rollout::states`).
    rows: Range<usize>,
    /// Its decoder rows.
    shared: Range<usize>,
    stopped: Option<PlanError>,
    sampling_ms: f64,
}

/// One decoder row: the samples that share it, all in the same state.
#[derive(Debug, Clone)]
struct SharedRow {
    state: EgoState,
    /// Its samples, as a range of `Rollout::order`.
    members: Range<usize>,
}

/// Every sample's state, random stream and candidate, grouped by scene, and the decoder rows.
pub(super) struct Rollout {
    scenes: Vec<SceneRows>,
    states: Vec<EgoState>,
    rngs: Vec<ChaCha8Rng>,
    candidates: Vec<Candidate>,
    shared: Vec<SharedRow>,
    /// The samples in decoder-row order (row order within one).
    order: Vec<usize>,
    sharing: RowSharing,
    /// Scratch for the samples' choices, and for a greedy first sample's.
    sampler: Sampler,
    greedy: Sampler,
}

/// The decoder rows being formed for the next step.
#[derive(Default)]
struct NextRows {
    shared: Vec<SharedRow>,
    order: Vec<usize>,
    /// The row of this step each continues.
    parents: Vec<usize>,
    /// For the samples of one row of this step: each distinct action with its row in `shared`,
    /// and each sample's index into it.
    children: Vec<(ActionIndex, usize)>,
    child_of: Vec<usize>,
}

impl Rollout {
    /// Each task's samples at its initial speed, sample i of a task drawing from
    /// `sample_rng(seed, i)`; one decoder row per scene (per sample if `sharing` says so).
    pub(super) fn new(tasks: &[SceneTask<'_>], steps: usize, sharing: RowSharing) -> Rollout {
        let mut scenes = Vec::with_capacity(tasks.len());
        let mut states = Vec::new();
        let mut rngs = Vec::new();
        let mut shared = Vec::with_capacity(tasks.len());
        for t in tasks {
            let first = states.len();
            let initial = EgoState::initial(t.spec.initial_speed);
            states.extend(std::iter::repeat_n(initial, t.spec.rows()));
            rngs.extend((0..t.spec.rows()).map(|i| sample_rng(t.spec.seed, i as u64)));
            let first_shared = shared.len();
            let one_row = |members| SharedRow {
                state: initial,
                members,
            };
            match sharing {
                RowSharing::ByPrefix => shared.push(one_row(first..states.len())),
                RowSharing::PerSample => shared.extend((first..states.len()).map(|i| one_row(i..i + 1))),
            }
            scenes.push(SceneRows {
                rows: first..states.len(),
                shared: first_shared..shared.len(),
                stopped: None,
                sampling_ms: 0.0,
            });
        }
        let candidates = states.iter().map(|s| Candidate::starting(*s, steps)).collect();
        Rollout {
            scenes,
            order: (0..states.len()).collect(),
            states,
            rngs,
            candidates,
            shared,
            sharing,
            sampler: Sampler::new(),
            greedy: Sampler::new(),
        }
    }

    /// The scene (the encoder's row) of each decoder row.
    pub(super) fn encoding_rows(&self) -> Vec<usize> {
        let mut rows = vec![0; self.shared.len()];
        for (s, scene) in self.scenes.iter().enumerate() {
            rows[scene.shared.clone()].fill(s);
        }
        rows
    }

    /// Stops the scenes whose callers have given up before step `k`.
    pub(super) fn poll_cancelled(&mut self, tasks: &[SceneTask<'_>], k: usize) {
        for (t, scene) in tasks.iter().zip(&mut self.scenes) {
            if scene.stopped.is_none() && (t.cancelled)() {
                scene.stopped = Some(PlanError::Cancelled(k));
            }
        }
    }

    pub(super) fn all_stopped(&self) -> bool {
        self.scenes.iter().all(|s| s.stopped.is_some())
    }

    /// The state of each decoder row: the next step's inputs.
    pub(super) fn decoder_states(&self) -> impl Iterator<Item = &EgoState> {
        self.shared.iter().map(|r| &r.state)
    }

    /// Step `k`'s action for every sample of the scenes still sampled, from its decoder row of
    /// `logits`, and the state it leads to. Returns the next step's decoder rows as the rows of
    /// this step they continue (what [`crate::StepDecoder::regroup`] takes).
    pub(super) fn advance(
        &mut self,
        planner: &Planner,
        tasks: &[SceneTask<'_>],
        k: usize,
        logits: &[f32],
    ) -> Result<Vec<usize>, PlanError> {
        let mut next = NextRows::default();
        for (s, t) in tasks.iter().enumerate() {
            if self.scenes[s].stopped.is_some() {
                continue;
            }
            let t_choose = Instant::now();
            let start = (next.shared.len(), next.order.len(), next.parents.len());
            for r in self.scenes[s].shared.clone() {
                let row = &logits[r * JOINT_ACTIONS..(r + 1) * JOINT_ACTIONS];
                // Branch-free, so it vectorises; it also brings the row into cache for the sampler.
                if !row.iter().fold(true, |ok, l| ok & l.is_finite()) {
                    self.scenes[s].stopped = Some(PlanError::BadOutput(format!("non-finite logits at step {k}")));
                    next.shared.truncate(start.0);
                    next.order.truncate(start.1);
                    next.parents.truncate(start.2);
                    break;
                }
                let scene_start = self.scenes[s].rows.start;
                self.choose_for_members(planner, t, scene_start, r, row, &mut next)?;
                // The samples of each new row together, in row order.
                let members = &self.order[self.shared[r].members.clone()];
                for (c, &(_, child)) in next.children.iter().enumerate() {
                    let first = next.order.len();
                    let of_child = members.iter().zip(&next.child_of).filter(|&(_, &of)| of == c);
                    next.order.extend(of_child.map(|(&i, _)| i));
                    next.shared[child].members = first..next.order.len();
                }
            }
            let scene = &mut self.scenes[s];
            scene.shared = if scene.stopped.is_some() {
                start.0..start.0
            } else {
                start.0..next.shared.len()
            };
            scene.sampling_ms += ms(t_choose);
        }
        self.shared = next.shared;
        self.order = next.order;
        Ok(next.parents)
    }

    /// Chooses the action of every sample sharing decoder row `r` (whose logits are `row`; the
    /// scene's samples start at `scene_start`) and advances it; `next` gets a row for each
    /// distinct action, in `children` and `child_of` which action each sample took.
    fn choose_for_members(
        &mut self,
        planner: &Planner,
        t: &SceneTask<'_>,
        scene_start: usize,
        r: usize,
        row: &[f32],
        next: &mut NextRows,
    ) -> Result<(), PlanError> {
        next.children.clear();
        next.child_of.clear();
        // The row's weights are computed once for all its samples that use the scene's sampling
        // (all but a greedy first sample).
        let members = self.shared[r].members.clone();
        let own = |i: usize| t.spec.sampling_of(i - scene_start) == t.spec.sampling;
        let draws = self.order[members.clone()]
            .iter()
            .any(|&i| own(i))
            .then(|| self.sampler.prepare(row, t.spec.sampling));
        for m in members {
            let i = self.order[m];
            let choice = match &draws {
                Some(d) if own(i) => d.choose(&mut self.rngs[i]),
                _ => self.greedy.choose(row, Sampling::Greedy, &mut self.rngs[i]),
            };
            let index = ActionIndex::new(choice.index)
                .ok_or_else(|| PlanError::BadOutput(format!("action {} outside the vocabulary", choice.index)))?;
            let action = planner.bins.action(index);
            self.states[i] = step(&self.states[i], action, planner.horizon.dt);
            let c = &mut self.candidates[i];
            c.log_prob += choice.log_prob;
            c.states.push(self.states[i]);
            c.actions.push(action);
            c.action_indices.push(index);
            let same_action = next.children.iter().position(|&(a, _)| a == index);
            let child = match same_action.filter(|_| self.sharing == RowSharing::ByPrefix) {
                Some(c) => c,
                None => {
                    next.children.push((index, next.shared.len()));
                    next.shared.push(SharedRow {
                        state: self.states[i],
                        members: 0..0,
                    });
                    next.parents.push(r);
                    next.children.len() - 1
                }
            };
            next.child_of.push(child);
        }
        Ok(())
    }

    /// Each scene's plan: the candidate its [`crate::Select`] chose, or why it has none.
    pub(super) fn into_plans(self, tasks: &[SceneTask<'_>], timing: PlanTiming) -> Vec<Result<PlanOutput, PlanError>> {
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
