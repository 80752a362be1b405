//! The shipped model through the one plan loop in tract and ONNX Runtime: the same seed gives the
//! same candidates (every one) in both, and again on a second run; another seed gives others.

use std::path::Path;
use tisa_core::sampling::Sampling;
use tisa_runtime::{EncoderInput, ModelFiles, PlanOutput, PlanSpec, Planner, Runtime, RuntimeKind, SceneTask, Tensor};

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
