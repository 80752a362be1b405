//! The shipped model through the one plan loop in tract and ONNX Runtime: the same seed gives the
//! same candidates (every one) in both, and again on a second run; another seed gives others; and
//! samples sharing decoder rows by prefix get the candidates a row per sample gives.

use std::path::Path;
use tisa_core::sampling::Sampling;
use tisa_runtime::{
    EncoderInput, ModelFiles, PlanOutput, PlanSpec, Planner, RowSharing, Runtime, RuntimeKind, SceneTask, Tensor,
};

fn shipped() -> ModelFiles {
    ModelFiles::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default")).expect("the shipped model")
}

/// Three scenes: sparse BEV patterns, each its own, driving straight at different speeds.
fn scenes(model: &ModelFiles) -> (EncoderInput, Vec<f32>) {
    let speeds = vec![3.0f32, 8.0, 12.5];
    let mut input = EncoderInput::zeros(&model.manifest.config, speeds.len());
    let per_scene = input.lidar_bev.data.len() / speeds.len();
    for (i, v) in input.lidar_bev.data.iter_mut().enumerate() {
        let (scene, at) = (i / per_scene, i % per_scene);
        *v = f32::from((at * 7 + scene * 13) % 23 == 0);
    }
    let status: Vec<f32> = speeds
        .iter()
        .flat_map(|&v| [0.0, 1.0, 0.0, 0.0, v, 0.0, 0.0, 0.0])
        .collect();
    input.status = Tensor::new(vec![speeds.len(), 8], status).expect("status");
    (input, speeds)
}

/// tract, and ORT where its library is found.
fn runtimes(model: &ModelFiles) -> Vec<Box<dyn Runtime>> {
    tisa_runtime::load_each(&model.graphs(), 1)
        .into_iter()
        .filter_map(|(kind, rt)| match (kind, rt) {
            (_, Ok(rt)) => Some(rt),
            (RuntimeKind::Ort, Err(e)) => {
                eprintln!("skipping ort: {e}");
                None
            }
            (_, Err(e)) => panic!("tract: {e}"),
        })
        .collect()
}

fn plan(rt: &dyn Runtime, planner: &Planner, input: &EncoderInput, specs: &[PlanSpec]) -> Vec<PlanOutput> {
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    planner
        .plan_scenes(rt, input, &tasks)
        .expect("the batch plans")
        .into_iter()
        .map(|r| r.expect("the scene plans"))
        .collect()
}

#[test]
fn one_seed_gives_the_same_candidates_in_tract_and_ort_and_again() {
    let model = shipped();
    let planner = Planner::of(&model.manifest);
    let (input, speeds) = scenes(&model);
    let sampling = Sampling::Sample {
        temperature: 1.0,
        top_k: 64,
    };
    let specs: Vec<PlanSpec> = speeds
        .iter()
        .enumerate()
        .map(|(i, &v)| PlanSpec {
            initial_speed: v as f64,
            samples: if i == 1 { 1 } else { 8 },
            sampling: if i == 1 { Sampling::Greedy } else { sampling },
            seed: 40 + i as u64,
            greedy_first: false,
        })
        .collect();
    let rts = runtimes(&model);
    let reference = plan(&*rts[0], &planner, &input, &specs);
    assert_eq!(reference[0].candidates.len(), 8);
    let distinct: std::collections::BTreeSet<_> = reference[0].candidates.iter().map(|c| &c.action_indices).collect();
    assert!(distinct.len() > 1, "8 samples at temperature 1 should not all agree");
    for rt in &rts {
        let again = plan(&**rt, &planner, &input, &specs);
        for (s, (a, b)) in reference.iter().zip(&again).enumerate() {
            assert_eq!(a.best, b.best, "scene {s} in {}", rt.name());
            for (c, (x, y)) in a.candidates.iter().zip(&b.candidates).enumerate() {
                assert_eq!(
                    x.action_indices,
                    y.action_indices,
                    "scene {s} candidate {c} in {}",
                    rt.name()
                );
                assert_eq!(x.states, y.states, "scene {s} candidate {c} in {}", rt.name());
                assert!(
                    (x.log_prob - y.log_prob).abs() < 1e-3,
                    "{} vs {}",
                    x.log_prob,
                    y.log_prob
                );
            }
        }
    }
    let other_seed: Vec<PlanSpec> = specs
        .iter()
        .map(|s| PlanSpec {
            seed: s.seed + 100,
            greedy_first: false,
            ..*s
        })
        .collect();
    let other = plan(&*rts[0], &planner, &input, &other_seed);
    assert_ne!(
        other[0].candidates, reference[0].candidates,
        "another seed, other samples"
    );
    assert_eq!(other[1].candidates, reference[1].candidates, "greedy does not draw");
}

#[test]
fn rows_shared_by_prefix_give_the_candidates_of_a_row_per_sample() {
    let model = shipped();
    let planner = Planner::of(&model.manifest);
    let (input, speeds) = scenes(&model);
    let specs: Vec<PlanSpec> = speeds
        .iter()
        .enumerate()
        .map(|(i, &v)| PlanSpec {
            initial_speed: v as f64,
            samples: [64, 1, 16][i],
            sampling: Sampling::Sample {
                temperature: [1.0, 1.0, 0.5][i],
                top_k: 0,
            },
            seed: 7 + i as u64,
            greedy_first: i == 0,
        })
        .collect();
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    for rt in runtimes(&model) {
        let plan = |sharing| {
            let mut rows = Vec::new();
            let out = planner
                .plan_scenes_observed(&*rt, &input, &tasks, sharing, &mut |_, l| {
                    rows.push(l.len() / tisa_core::actions::JOINT_ACTIONS)
                })
                .expect("the batch plans");
            let out: Vec<PlanOutput> = out.into_iter().map(|r| r.expect("the scene plans")).collect();
            (out, rows)
        };
        let (shared, shared_rows) = plan(RowSharing::ByPrefix);
        let (own, own_rows) = plan(RowSharing::PerSample);
        assert_eq!(own_rows, vec![81; 8]);
        assert_eq!(shared_rows[0], 3, "{}: one row per scene at the first step", rt.name());
        let shared_total: usize = shared_rows.iter().sum();
        assert!(shared_total < 81 * 8, "{}: {shared_rows:?}", rt.name());
        for (s, (a, b)) in shared.iter().zip(&own).enumerate() {
            assert_eq!(a.best, b.best, "scene {s} in {}", rt.name());
            for (c, (x, y)) in a.candidates.iter().zip(&b.candidates).enumerate() {
                let at = format!("scene {s} candidate {c} in {}", rt.name());
                assert_eq!(x.action_indices, y.action_indices, "{at}");
                assert_eq!(x.states, y.states, "{at}");
                assert!(
                    (x.log_prob - y.log_prob).abs() < 1e-4,
                    "{at}: {} vs {}",
                    x.log_prob,
                    y.log_prob
                );
            }
        }
        eprintln!(
            "{}: decoder rows per step {shared_rows:?} (a row per sample: 81)",
            rt.name()
        );
        // One scene alone: its samples read one encoding row (ORT repeats it in place).
        let first = input_of_scene(&input, 0);
        let alone = |sharing| {
            planner
                .plan_scenes_observed(&*rt, &first, &tasks[..1], sharing, &mut |_, _| {})
                .expect("the scene plans")
                .remove(0)
                .expect("a plan")
        };
        let (a, b) = (alone(RowSharing::ByPrefix), alone(RowSharing::PerSample));
        assert_eq!(a.best, b.best, "{}", rt.name());
        for (x, y) in a.candidates.iter().zip(&b.candidates) {
            assert_eq!(x.action_indices, y.action_indices, "{}", rt.name());
        }
        assert_eq!(
            a.candidates.iter().map(|c| &c.action_indices).collect::<Vec<_>>(),
            shared[0]
                .candidates
                .iter()
                .map(|c| &c.action_indices)
                .collect::<Vec<_>>(),
            "{}: planned alone or in the batch",
            rt.name()
        );
    }
}

/// Scene `i` of a batch as a batch of one.
fn input_of_scene(input: &EncoderInput, i: usize) -> EncoderInput {
    EncoderInput {
        lidar_bev: input.lidar_bev.gather_rows(&[i]).expect("bev"),
        camera: None,
        status: input.status.gather_rows(&[i]).expect("status"),
    }
}
