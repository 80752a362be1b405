use super::*;
use crate::encoding::Encoded;
use crate::runtime::StepDecoder;
use crate::tensor::Tensor;
use tisa_core::actions::ActionIndex;

/// A stand-in model whose rows are independent: the encoder's token is (speed, Σ BEV) of each
/// scene; a step's logits peak where the token and the state put them, and are NaN for a scene
/// with a negative speed (a scene the model cannot plan). The loop's bookkeeping (rows, random
/// streams, failures, cancellation) is what these tests check; the shipped model runs through the
/// same loop in `tests/plan_loop.rs`.
struct PeakModel;

struct PeakDecoder {
    tokens: Vec<[f32; 2]>,
    logits: Vec<f32>,
    past: usize,
}

impl StepDecoder for PeakDecoder {
    fn step(&mut self, states: &[[f32; 4]]) -> Result<&[f32], RuntimeError> {
        if states.len() != self.tokens.len() {
            return Err(RuntimeError::new("peak", "batch"));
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

    fn regroup(&mut self, parents: &[usize]) -> Result<(), RuntimeError> {
        self.tokens = parents
            .iter()
            .map(|&p| {
                self.tokens
                    .get(p)
                    .copied()
                    .ok_or_else(|| RuntimeError::new("peak", "row"))
            })
            .collect::<Result<_, _>>()?;
        Ok(())
    }

    fn past_len(&self) -> usize {
        self.past
    }
}

impl Runtime for PeakModel {
    fn name(&self) -> &'static str {
        "peak"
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
            ego_token: Tensor::new(vec![b, 2], data).map_err(|m| RuntimeError::new("peak", m))?,
            memory: vec![],
        })
    }

    fn decoder<'a>(&'a self, encoded: &Encoded, rows: &[usize]) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
        let picked = encoded.select_rows(rows).map_err(|m| RuntimeError::new("peak", m))?;
        let tokens = picked.ego_token.data.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        Ok(Box::new(PeakDecoder {
            tokens,
            logits: vec![],
            past: 0,
        }))
    }

    fn decode_full(&self, _: &Encoded, _: &Tensor) -> Result<Tensor, RuntimeError> {
        Err(RuntimeError::new("peak", "no decoder_full"))
    }
}

fn planner() -> Planner {
    Planner {
        bins: ActionBins::default(),
        horizon: Horizon::default(),
    }
}

/// Scene k: a sparse pattern and a status at `speed`.
fn scene(k: usize, speed: f32) -> EncoderInput {
    let bev = (0..18)
        .map(|i| f32::from((i * 7 + k * 13).is_multiple_of(19)))
        .collect();
    EncoderInput {
        lidar_bev: Tensor::new(vec![1, 2, 3, 3], bev).unwrap(),
        camera: None,
        status: Tensor::new(vec![1, 8], vec![0.0, 1.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0]).unwrap(),
    }
}

/// Five scenes, greedy and sampled with several samples, a temperature or a top-k, so that rows
/// of one scene sit at many batch positions.
fn mix() -> (Vec<EncoderInput>, Vec<PlanSpec>) {
    (0..5)
        .map(|k| {
            let speed = [8.0, 3.0, 8.0, 12.0, 0.0][k];
            let sampling = match k % 3 {
                0 => Sampling::Greedy,
                1 => Sampling::Sample {
                    temperature: 1.0 + 0.25 * k as f32,
                    top_k: 0,
                },
                _ => Sampling::Sample {
                    temperature: 0.7,
                    top_k: 20,
                },
            };
            let samples = if sampling == Sampling::Greedy { 1 } else { 2 + k % 3 };
            let spec = PlanSpec {
                initial_speed: speed as f64,
                samples,
                sampling,
                seed: 5 + k as u64,
                greedy_first: false,
            };
            (scene(k, speed), spec)
        })
        .unzip()
}

fn stacked(inputs: &[EncoderInput]) -> EncoderInput {
    EncoderInput::stack(&inputs.iter().collect::<Vec<_>>()).unwrap()
}

fn tasks(specs: &[PlanSpec]) -> Vec<SceneTask<'_>> {
    specs.iter().map(SceneTask::new).collect()
}

#[test]
fn a_batch_plans_each_scene_as_if_alone() {
    let (inputs, specs) = mix();
    let rows: usize = specs.iter().map(PlanSpec::rows).sum();
    let out = planner()
        .plan_scenes(&PeakModel, &stacked(&inputs), &tasks(&specs))
        .unwrap();
    for ((input, spec), b) in inputs.iter().zip(&specs).zip(out) {
        let b = b.unwrap();
        assert_eq!(b.batch, BatchShare { requests: 5, rows });
        assert_eq!(b.timing.steps_ms.len(), 8);
        let alone = planner().plan(&PeakModel, input, SceneTask::new(spec)).unwrap();
        assert_eq!(
            alone.batch,
            BatchShare {
                requests: 1,
                rows: spec.rows()
            }
        );
        assert_eq!(b.candidates, alone.candidates);
        assert_eq!(b.best, alone.best);
        assert_eq!(b.candidates.len(), spec.rows());
        assert!(b
            .candidates
            .iter()
            .all(|c| c.states.len() == 8 && c.initial.v == spec.initial_speed));
    }
}

#[test]
fn samples_follow_their_seed_and_the_plan_is_the_most_likely() {
    let (inputs, specs) = mix();
    let again = planner()
        .plan(&PeakModel, &inputs[2], SceneTask::new(&specs[2]))
        .unwrap();
    let once = planner()
        .plan(&PeakModel, &inputs[2], SceneTask::new(&specs[2]))
        .unwrap();
    assert_eq!(once.candidates, again.candidates);
    let other_seed = PlanSpec { seed: 60, ..specs[2] };
    let other = planner()
        .plan(&PeakModel, &inputs[2], SceneTask::new(&other_seed))
        .unwrap();
    assert_ne!(once.candidates, other.candidates);
    assert_eq!(once.best, MostLikely.select(&once.candidates).unwrap());
}

/// Chooses the last candidate: another selection than the loop's default.
struct Last;

impl Select for Last {
    fn select(&self, candidates: &[Candidate]) -> Result<usize, String> {
        candidates.len().checked_sub(1).ok_or_else(|| "none".to_string())
    }
}

#[test]
fn the_selection_is_each_scenes_own() {
    let (inputs, specs) = mix();
    let mut t = tasks(&specs);
    t[2].select = &Last;
    let out = planner().plan_scenes(&PeakModel, &stacked(&inputs), &t).unwrap();
    assert_eq!(specs[2].samples, 4);
    assert_eq!(out[2].as_ref().unwrap().best, 3);
    assert_eq!(
        out[1].as_ref().unwrap().best,
        MostLikely.select(&out[1].as_ref().unwrap().candidates).unwrap()
    );
}

#[test]
fn a_scene_the_model_cannot_plan_fails_alone() {
    let (mut inputs, specs) = mix();
    // A negative speed makes the stand-in model's logits NaN.
    inputs[1].status.data[4] = -1.0;
    let out = planner()
        .plan_scenes(&PeakModel, &stacked(&inputs), &tasks(&specs))
        .unwrap();
    for (i, r) in out.iter().enumerate() {
        match (i, r) {
            (1, Err(PlanError::BadOutput(m))) => assert!(m.contains("non-finite"), "{m}"),
            (1, other) => panic!("{other:?}"),
            (_, r) => {
                let alone = planner()
                    .plan(&PeakModel, &inputs[i], SceneTask::new(&specs[i]))
                    .unwrap();
                assert_eq!(r.as_ref().unwrap().candidates, alone.candidates, "scene {i}");
            }
        }
    }
}

#[test]
fn a_cancelled_scene_stops_alone() {
    let (inputs, specs) = mix();
    let yes = || true;
    let mut t = tasks(&specs);
    t[2].cancelled = &yes;
    let out = planner().plan_scenes(&PeakModel, &stacked(&inputs), &t).unwrap();
    assert!(matches!(out[2], Err(PlanError::Cancelled(0))));
    assert_eq!(out.iter().filter(|r| r.is_ok()).count(), 4);
    // All cancelled: no step runs.
    for task in &mut t {
        task.cancelled = &yes;
    }
    let out = planner().plan_scenes(&PeakModel, &stacked(&inputs), &t).unwrap();
    assert!(out.iter().all(|r| matches!(r, Err(PlanError::Cancelled(0)))));
}

/// The decoder rows of step k: one per distinct prefix of k actions among each scene's samples.
fn distinct_prefixes(outputs: &[PlanOutput], k: usize) -> usize {
    outputs
        .iter()
        .map(|o| {
            let mut prefixes: Vec<&[ActionIndex]> = o.candidates.iter().map(|c| &c.action_indices[..k]).collect();
            prefixes.sort();
            prefixes.dedup();
            prefixes.len()
        })
        .sum()
}

#[test]
fn the_observer_sees_every_steps_logits_and_a_mismatched_batch_is_refused() {
    let (inputs, specs) = mix();
    for sharing in [RowSharing::ByPrefix, RowSharing::PerSample] {
        let mut seen = Vec::new();
        let out: Vec<PlanOutput> = planner()
            .plan_scenes_observed(
                &PeakModel,
                &stacked(&inputs),
                &tasks(&specs),
                sharing,
                &mut |k, logits| seen.push((k, logits.len())),
            )
            .unwrap()
            .into_iter()
            .map(Result::unwrap)
            .collect();
        let rows = |k| match sharing {
            RowSharing::ByPrefix => distinct_prefixes(&out, k),
            RowSharing::PerSample => specs.iter().map(PlanSpec::rows).sum(),
        };
        let expected: Vec<_> = (0..8).map(|k| (k, rows(k) * JOINT_ACTIONS)).collect();
        assert_eq!(seen, expected, "{sharing:?}");
    }
    let e = planner()
        .plan_scenes(&PeakModel, &inputs[0], &tasks(&specs))
        .unwrap_err();
    assert!(e.to_string().contains("1 scenes in the input for 5 tasks"), "{e}");
}

/// A scene whose samples keep to few actions (top-2 of a sharp peak): their prefixes agree
/// often and part at every step.
fn narrow(samples: usize, greedy_first: bool) -> PlanSpec {
    PlanSpec {
        initial_speed: 6.0,
        samples,
        sampling: Sampling::Sample {
            temperature: 8.0,
            top_k: 2,
        },
        seed: 21,
        greedy_first,
    }
}

#[test]
fn samples_sharing_a_prefix_share_a_row_and_get_what_a_row_each_gives() {
    let (mut inputs, mut specs) = mix();
    inputs.push(scene(7, 6.0));
    specs.push(narrow(24, false));
    inputs.push(scene(8, 6.0));
    specs.push(narrow(9, true));
    let plan = |sharing| {
        let mut rows_per_step = Vec::new();
        let out = planner()
            .plan_scenes_observed(&PeakModel, &stacked(&inputs), &tasks(&specs), sharing, &mut |_, l| {
                rows_per_step.push(l.len() / JOINT_ACTIONS)
            })
            .unwrap();
        (out.into_iter().map(Result::unwrap).collect::<Vec<_>>(), rows_per_step)
    };
    let (shared, shared_rows) = plan(RowSharing::ByPrefix);
    let (own, own_rows) = plan(RowSharing::PerSample);
    for (s, (a, b)) in shared.iter().zip(&own).enumerate() {
        assert_eq!(a.candidates, b.candidates, "scene {s}");
        assert_eq!(a.best, b.best, "scene {s}");
    }
    let samples: usize = specs.iter().map(PlanSpec::rows).sum();
    assert_eq!(own_rows, vec![samples; 8]);
    assert_eq!(shared_rows[0], specs.len(), "one row per scene at the first step");
    // The narrow scenes' samples part slowly: later steps still share rows.
    let narrow_rows = distinct_prefixes(&shared[5..], 3);
    assert!(narrow_rows > 2 && narrow_rows < 33, "{narrow_rows}");
    assert!(
        shared_rows.iter().all(|&r| r <= samples) && shared_rows[7] < samples,
        "{shared_rows:?}"
    );
}

#[test]
fn a_failed_scene_leaves_the_decoder_and_the_others_keep_their_plans() {
    let (mut inputs, mut specs) = mix();
    inputs.push(scene(7, 6.0));
    specs.push(narrow(24, false));
    inputs[1].status.data[4] = -1.0;
    let mut rows_per_step = Vec::new();
    let out = planner()
        .plan_scenes_observed(
            &PeakModel,
            &stacked(&inputs),
            &tasks(&specs),
            RowSharing::ByPrefix,
            &mut |_, l| rows_per_step.push(l.len() / JOINT_ACTIONS),
        )
        .unwrap();
    assert!(matches!(out[1], Err(PlanError::BadOutput(_))));
    let planned: Vec<PlanOutput> = out
        .into_iter()
        .enumerate()
        .filter(|(i, _)| *i != 1)
        .map(|(_, r)| r.unwrap())
        .collect();
    // After the first step scene 1 has no decoder row.
    assert_eq!(rows_per_step[1], distinct_prefixes(&planned, 1));
    for (i, p) in [0, 2, 3, 4, 5].into_iter().zip(&planned) {
        let alone = planner()
            .plan(&PeakModel, &inputs[i], SceneTask::new(&specs[i]))
            .unwrap();
        assert_eq!(p.candidates, alone.candidates, "scene {i}");
    }
}

#[test]
fn greedy_first_puts_the_greedy_plan_first_and_keeps_the_other_samples() {
    let (inputs, specs) = mix();
    let sampled = specs[2];
    let with_greedy = PlanSpec {
        greedy_first: true,
        ..sampled
    };
    let plain = planner()
        .plan(&PeakModel, &inputs[2], SceneTask::new(&sampled))
        .unwrap();
    let first = planner()
        .plan(&PeakModel, &inputs[2], SceneTask::new(&with_greedy))
        .unwrap();
    let greedy = planner()
        .plan(
            &PeakModel,
            &inputs[2],
            SceneTask::new(&PlanSpec::greedy(sampled.initial_speed)),
        )
        .unwrap();
    assert_eq!(first.candidates[0], greedy.candidates[0]);
    assert_ne!(
        plain.candidates[0], greedy.candidates[0],
        "the first sample is not greedy without it"
    );
    assert_eq!(first.candidates[1..], plain.candidates[1..]);
}
