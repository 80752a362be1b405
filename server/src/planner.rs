//! The planning loop: the encoder once, then T single steps with the KV cache. Each step's logits
//! give an action (greedy or sampled, `tisa_core::sampling`), `tisa_core` kinematics (f64) give
//! the next state, whose f32 form is the next step's `state` input. Several samples run as one
//! batch; sample i draws from `sample_rng(seed, i)`, so the same request gives the same plan. Its
//! random draws do not depend on the batch either, but a runtime's numbers may: ORT's rows are
//! bit-identical at any batch size and position, tract's can differ in the last bits with the
//! row's position (its matmul kernels treat edge rows differently), which is why the server
//! batches requests only where the start-up probe (`invariance`) finds them exact.

use crate::runtime::{Encoded, EncoderInput, Runtime, RuntimeError};
use crate::tensor::Tensor;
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

impl PlanSpec {
    /// The decoder rows this plan takes: one per sample.
    pub fn rows(&self) -> usize {
        self.samples.max(1)
    }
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

/// Milliseconds spent in each stage. In a batch the encoder and the steps are the batch's (shared
/// by its requests); the sampling is this request's rows only.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlanTiming {
    pub encoder_ms: f64,
    pub steps_ms: Vec<f64>,
    /// Choosing actions and kinematics, all steps together.
    pub sampling_ms: f64,
    pub total_ms: f64,
}

/// The encoder and decoder calls a plan shared: how many requests, how many decoder rows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchShare {
    pub requests: usize,
    pub rows: usize,
}

#[derive(Debug, Clone)]
pub struct PlanOutput {
    pub candidates: Vec<Candidate>,
    /// The candidate with the highest log-probability (the first on ties).
    pub best: usize,
    pub timing: PlanTiming,
    pub batch: BatchShare,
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

impl PlanError {
    /// The same error for another request of the batch it failed.
    fn share(&self) -> PlanError {
        match self {
            PlanError::Runtime(e) => PlanError::Runtime(RuntimeError::new(e.graph, &e.message)),
            PlanError::BadOutput(m) => PlanError::BadOutput(m.clone()),
            PlanError::Cancelled(k) => PlanError::Cancelled(*k),
        }
    }
}

/// One request of a batched plan, with its own cancellation (polled before every step).
#[derive(Clone, Copy)]
pub struct BatchItem<'a> {
    pub spec: &'a PlanSpec,
    pub cancelled: &'a dyn Fn() -> bool,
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

/// The encoder inputs of several batch-1 requests, stacked along the batch axis.
fn stack_inputs(items: &[BatchItem<'_>]) -> Result<EncoderInput, String> {
    let mut lidar = Vec::with_capacity(items.len());
    let mut status = Vec::with_capacity(items.len());
    let mut cameras = Vec::with_capacity(items.len());
    for it in items {
        let input = &it.spec.input;
        let parts = [Some(&input.lidar_bev), Some(&input.status), input.camera.as_ref()];
        if parts.iter().flatten().any(|t| t.batch() != 1) {
            return Err("every request must be one scene".into());
        }
        lidar.push(&input.lidar_bev);
        status.push(&input.status);
        cameras.extend(input.camera.as_ref());
    }
    let camera = match cameras.len() {
        0 => None,
        c if c == items.len() => Some(Tensor::stack(&cameras)?),
        _ => return Err("some requests have a camera image and some not".into()),
    };
    Ok(EncoderInput {
        lidar_bev: Tensor::stack(&lidar)?,
        camera,
        status: Tensor::stack(&status)?,
    })
}

/// `encoded` with row i taken from row `rows[i]`.
fn gather_encoded(encoded: &Encoded, rows: &[usize]) -> Result<Encoded, String> {
    Ok(Encoded {
        ego_token: encoded.ego_token.gather_rows(rows)?,
        memory: encoded
            .memory
            .iter()
            .map(|(k, v)| Ok((k.gather_rows(rows)?, v.gather_rows(rows)?)))
            .collect::<Result<_, String>>()?,
    })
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
        let n = spec.rows();
        let t_enc = Instant::now();
        let encoded = runtime.encode(&spec.input)?;
        let encoded = if n > 1 { encoded.repeat_batch(n) } else { encoded };
        let timing = PlanTiming {
            encoder_ms: ms(t_enc),
            ..Default::default()
        };
        let item = BatchItem { spec, cancelled };
        let mut outs = self.decode(runtime, &encoded, &[item], timing, start)?;
        outs.pop()
            .unwrap_or_else(|| Err(PlanError::BadOutput("no plan".into())))
    }

    /// Runs several requests as one batch: one encoder call over their stacked scenes, one decoder
    /// over all their rows (each request's rows contiguous, in order), each row chosen with its
    /// own request's sampling and random stream, so each answer is the one [`Planner::plan`] gives.
    /// A request whose rows go wrong fails alone; a runtime failure fails them all.
    pub fn plan_batch(&self, runtime: &dyn Runtime, items: &[BatchItem<'_>]) -> Vec<Result<PlanOutput, PlanError>> {
        if let [one] = items {
            return vec![self.plan(runtime, one.spec, one.cancelled)];
        }
        let Ok(input) = stack_inputs(items) else {
            // Not stackable (cannot happen with validated requests of one model): one by one.
            return items
                .iter()
                .map(|it| self.plan(runtime, it.spec, it.cancelled))
                .collect();
        };
        let start = Instant::now();
        let all = |e: PlanError| items.iter().map(|_| Err(e.share())).collect();
        let t_enc = Instant::now();
        let encoded = match runtime.encode(&input) {
            Ok(e) => e,
            Err(e) => return all(e.into()),
        };
        let rows: Vec<usize> = items
            .iter()
            .enumerate()
            .flat_map(|(j, it)| std::iter::repeat_n(j, it.spec.rows()))
            .collect();
        let encoded = match gather_encoded(&encoded, &rows) {
            Ok(e) => e,
            Err(m) => return all(PlanError::BadOutput(format!("an encoding that does not split: {m}"))),
        };
        let timing = PlanTiming {
            encoder_ms: ms(t_enc),
            ..Default::default()
        };
        match self.decode(runtime, &encoded, items, timing, start) {
            Ok(outs) => outs,
            Err(e) => all(e),
        }
    }

    /// The step loop over every row of `encoded`: the rows of `items[0]` first, then those of
    /// `items[1]`, and so on. A request that is cancelled or whose logits are not finite stops
    /// being sampled (its rows still run with the others); the loop ends when all have stopped.
    fn decode(
        &self,
        runtime: &dyn Runtime,
        encoded: &Encoded,
        items: &[BatchItem<'_>],
        mut timing: PlanTiming,
        start: Instant,
    ) -> Result<Vec<Result<PlanOutput, PlanError>>, PlanError> {
        let mut ranges = Vec::with_capacity(items.len());
        let mut n = 0;
        for it in items {
            ranges.push(n..n + it.spec.rows());
            n += it.spec.rows();
        }
        if encoded.batch() != n {
            return Err(PlanError::BadOutput(format!(
                "an encoding of {} rows for {n} decoder rows",
                encoded.batch()
            )));
        }
        let mut decoder = runtime.decoder(encoded)?;
        let mut states = Vec::with_capacity(n);
        let mut rngs = Vec::with_capacity(n);
        for it in items {
            states.extend(std::iter::repeat_n(
                EgoState::initial(it.spec.initial_speed),
                it.spec.rows(),
            ));
            rngs.extend((0..it.spec.rows()).map(|i| sample_rng(it.spec.seed, i as u64)));
        }
        let steps = self.horizon.steps;
        let mut candidates: Vec<Candidate> = (0..n)
            .map(|_| Candidate {
                states: Vec::with_capacity(steps),
                actions: Vec::with_capacity(steps),
                action_indices: Vec::with_capacity(steps),
                log_prob: 0.0,
            })
            .collect();
        let mut stopped: Vec<Option<PlanError>> = items.iter().map(|_| None).collect();
        let mut sampling_ms = vec![0.0; items.len()];
        let mut inputs: Vec<[f32; 4]> = Vec::with_capacity(n);
        let mut sampler = Sampler::new();
        for k in 0..steps {
            for (it, stop) in items.iter().zip(&mut stopped) {
                if stop.is_none() && (it.cancelled)() {
                    *stop = Some(PlanError::Cancelled(k));
                }
            }
            if stopped.iter().all(Option::is_some) {
                break;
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
            for (j, it) in items.iter().enumerate() {
                if stopped[j].is_some() {
                    continue;
                }
                let t_choose = Instant::now();
                for i in ranges[j].clone() {
                    let row = &logits[i * JOINT_ACTIONS..(i + 1) * JOINT_ACTIONS];
                    // Branch-free, so it vectorises; it also brings the row into cache for the sampler.
                    if !row.iter().fold(true, |ok, l| ok & l.is_finite()) {
                        stopped[j] = Some(PlanError::BadOutput(format!("non-finite logits at step {k}")));
                        break;
                    }
                    let choice = sampler.choose(row, it.spec.sampling, &mut rngs[i]);
                    let index = choice.index;
                    let action = self.bins.action(ActionIndex(index as u16));
                    let c = &mut candidates[i];
                    c.log_prob += choice.log_prob;
                    states[i] = step(&states[i], action, self.horizon.dt);
                    c.states.push(states[i]);
                    c.actions.push(action);
                    c.action_indices.push(index);
                }
                sampling_ms[j] += ms(t_choose);
            }
        }
        timing.total_ms = ms(start);
        let batch = BatchShare {
            requests: items.len(),
            rows: n,
        };
        let mut rest = candidates.into_iter();
        let outs = ranges
            .iter()
            .zip(stopped)
            .zip(sampling_ms)
            .map(|((range, stop), sampling_ms)| {
                let candidates: Vec<Candidate> = rest.by_ref().take(range.len()).collect();
                match stop {
                    Some(e) => Err(e),
                    None => Ok(PlanOutput {
                        best: best_candidate(&candidates),
                        candidates,
                        timing: PlanTiming {
                            sampling_ms,
                            ..timing.clone()
                        },
                        batch,
                    }),
                }
            })
            .collect();
        Ok(outs)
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
    use crate::runtime::StepDecoder;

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

    /// A stand-in model whose rows are independent: the encoder's token is (speed, Σ BEV) of each
    /// scene; a step's logits peak where the token and the state put them, and are NaN for a scene
    /// with a negative speed (a request the model cannot plan).
    struct FakeRuntime;

    struct FakeDecoder {
        tokens: Vec<[f32; 2]>,
        logits: Vec<f32>,
        past: usize,
    }

    impl StepDecoder for FakeDecoder {
        fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
            if states.len() != self.tokens.len() {
                return Err(RuntimeError::new("fake", "batch"));
            }
            self.logits.clear();
            for (t, s) in self.tokens.iter().zip(states) {
                let peak = (t[0] * 300.0 + t[1] * 7.0 + s[0] * 50.0).rem_euclid(JOINT_ACTIONS as f32);
                self.logits.extend((0..JOINT_ACTIONS).map(|j| {
                    if t[0] < 0.0 {
                        f32::NAN
                    } else {
                        -((j as f32 - peak) / 40.0).powi(2)
                    }
                }));
            }
            self.past += 1;
            Ok(&self.logits)
        }

        fn past_len(&self) -> usize {
            self.past
        }
    }

    impl Runtime for FakeRuntime {
        fn kind(&self) -> crate::runtime::RuntimeKind {
            crate::runtime::RuntimeKind::Tract
        }

        fn encode(&self, input: &EncoderInput) -> Result<Encoded, RuntimeError> {
            let b = input.lidar_bev.batch();
            let width = input.lidar_bev.data.len() / b;
            let mut data = Vec::with_capacity(2 * b);
            for i in 0..b {
                data.push(input.status.data[i * 8 + 4]);
                data.push(input.lidar_bev.data[i * width..(i + 1) * width].iter().sum());
            }
            Ok(Encoded {
                ego_token: Tensor::new(vec![b, 2], data).map_err(|m| RuntimeError::new("fake", m))?,
                memory: vec![],
            })
        }

        fn decoder<'a>(&'a self, encoded: &Encoded) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
            let tokens = encoded.ego_token.data.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
            Ok(Box::new(FakeDecoder {
                tokens,
                logits: vec![],
                past: 0,
            }))
        }

        fn decode_full(&self, _: &Encoded, _: &Tensor) -> Result<Tensor, RuntimeError> {
            Err(RuntimeError::new("fake", "no decoder_full"))
        }
    }

    fn planner() -> Planner {
        Planner {
            bins: ActionBins::default(),
            horizon: Horizon::default(),
        }
    }

    /// The probe's mix of greedy and sampled requests, on scenes of a small shape.
    fn mix() -> Vec<PlanSpec> {
        crate::invariance::probe_specs(&crate::request::InputShapes {
            lidar_bev: vec![2, 3, 3],
            camera: None,
            past_sweep: None,
        })
    }

    fn never() -> bool {
        false
    }

    fn items(specs: &[PlanSpec]) -> Vec<BatchItem<'_>> {
        specs
            .iter()
            .map(|spec| BatchItem {
                spec,
                cancelled: &never,
            })
            .collect()
    }

    #[test]
    fn a_batch_answers_each_request_as_if_alone() {
        let specs = mix();
        crate::invariance::check(&planner(), &FakeRuntime, &specs).unwrap();
        let rows: usize = specs.iter().map(PlanSpec::rows).sum();
        for (s, b) in specs.iter().zip(planner().plan_batch(&FakeRuntime, &items(&specs))) {
            let b = b.unwrap();
            assert_eq!(b.batch, BatchShare { requests: 5, rows });
            assert_eq!(b.timing.steps_ms.len(), 8);
            let alone = planner().plan(&FakeRuntime, s, &never).unwrap();
            assert_eq!(
                alone.batch,
                BatchShare {
                    requests: 1,
                    rows: s.rows()
                }
            );
        }
    }

    #[test]
    fn a_request_the_model_cannot_plan_fails_alone() {
        let mut specs = mix();
        // A negative speed makes the stand-in model's logits NaN.
        specs[1].input.status.data[4] = -1.0;
        let out = planner().plan_batch(&FakeRuntime, &items(&specs));
        for (i, r) in out.iter().enumerate() {
            match (i, r) {
                (1, Err(PlanError::BadOutput(m))) => assert!(m.contains("non-finite"), "{m}"),
                (1, other) => panic!("{other:?}"),
                (_, r) => {
                    let alone = planner().plan(&FakeRuntime, &specs[i], &never).unwrap();
                    assert_eq!(r.as_ref().unwrap().candidates, alone.candidates, "request {i}");
                }
            }
        }
    }

    #[test]
    fn a_cancelled_request_stops_alone() {
        let specs = mix();
        let yes = || true;
        let mut it = items(&specs);
        it[2].cancelled = &yes;
        let out = planner().plan_batch(&FakeRuntime, &it);
        assert!(matches!(out[2], Err(PlanError::Cancelled(0))));
        assert_eq!(out.iter().filter(|r| r.is_ok()).count(), 4);
        // All cancelled: no step runs.
        let all: Vec<_> = specs.iter().map(|spec| BatchItem { spec, cancelled: &yes }).collect();
        let out = planner().plan_batch(&FakeRuntime, &all);
        assert!(out.iter().all(|r| matches!(r, Err(PlanError::Cancelled(0)))));
    }

    #[test]
    fn inputs_that_do_not_stack_are_planned_one_by_one() {
        let mut specs = mix();
        specs.truncate(2);
        specs[1].input.lidar_bev = Tensor::new(vec![1, 2, 2, 2], vec![0.5; 8]).unwrap();
        assert!(stack_inputs(&items(&specs)).is_err());
        let out = planner().plan_batch(&FakeRuntime, &items(&specs));
        assert!(out.iter().all(|r| r.as_ref().is_ok_and(|o| o.batch.requests == 1)));
    }
}
