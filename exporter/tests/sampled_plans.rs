//! The one plan loop over burn, tract and ONNX Runtime: the same seed gives the same sampled plan
//! — every candidate, its actions, states and log-probability — and the same chosen plan in all
//! three, on real scenes, from a trained checkpoint and its graphs; and burn's samples sharing
//! decoder rows by prefix get the candidates of a row per sample.

mod common;

use std::collections::BTreeSet;
use tisa_core::sampling::Sampling;
use tisa_exporter::export::graphs_of;
use tisa_exporter::parity::ServedRuntimes;
use tisa_exporter::scenes::scene_batches;
use tisa_runtime::{GraphBytes, PlanOutput, PlanSpec, RowSharing, Runtime, SceneTask};
use tisa_trainer::infer::BurnRuntime;

#[test]
fn one_seed_gives_the_same_candidates_in_burn_tract_and_ort() {
    let (cfg, model) = tisa_trainer::checkpoint::load_model(common::tiny_run()).expect("load");
    let (g, _, _) = graphs_of(&model, 17).expect("graphs");
    let bytes = GraphBytes {
        config: &cfg,
        encoder: &g.encoder.bytes,
        step: &g.step.bytes,
        decoder_full: &g.decoder_full.bytes,
    };
    let burn = BurnRuntime::new(&model);
    let served = ServedRuntimes::load(&bytes, None).expect("tract and ort");
    let input = scene_batches(&cfg, 3, 21, 3).expect("scenes").remove(0);
    let sampling = |i: usize| match i {
        0 => Sampling::Sample {
            temperature: 1.0,
            top_k: 0,
        },
        1 => Sampling::Greedy,
        _ => Sampling::Sample {
            temperature: 0.7,
            top_k: 32,
        },
    };
    let specs: Vec<PlanSpec> = (0..3)
        .map(|i| PlanSpec {
            initial_speed: input.status.data[i * 8 + 4] as f64,
            samples: if i == 1 { 1 } else { 8 },
            sampling: sampling(i),
            seed: 1000 + i as u64,
            greedy_first: false,
        })
        .collect();
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    let planner = burn.planner();
    let plan = |rt: &dyn Runtime| -> Vec<PlanOutput> {
        planner
            .plan_scenes(rt, &input, &tasks)
            .expect("the batch plans")
            .into_iter()
            .map(|r| r.expect("the scene plans"))
            .collect()
    };
    let reference = plan(&burn);
    let distinct: BTreeSet<_> = reference[0].candidates.iter().map(|c| &c.action_indices).collect();
    assert!(distinct.len() > 1, "8 samples at temperature 1 should not all agree");
    for rt in [&served.tract as &dyn Runtime, &served.ort] {
        let got = plan(rt);
        for (s, (a, b)) in reference.iter().zip(&got).enumerate() {
            assert_eq!(a.candidates.len(), b.candidates.len());
            assert_eq!(a.best, b.best, "scene {s}: burn and {} choose other plans", rt.name());
            for (c, (x, y)) in a.candidates.iter().zip(&b.candidates).enumerate() {
                let at = format!("scene {s} candidate {c}: burn vs {}", rt.name());
                assert_eq!(x.action_indices, y.action_indices, "{at}");
                assert_eq!(x.states, y.states, "{at}");
                assert!(
                    (x.log_prob - y.log_prob).abs() < 1e-3,
                    "{at}: {} vs {}",
                    x.log_prob,
                    y.log_prob
                );
            }
        }
    }
}

#[test]
fn burns_samples_sharing_rows_get_the_candidates_of_a_row_each() {
    let (cfg, model) = tisa_trainer::checkpoint::load_model(common::tiny_run()).expect("load");
    let burn = BurnRuntime::new(&model);
    let input = scene_batches(&cfg, 2, 23, 2).expect("scenes").remove(0);
    let specs: Vec<PlanSpec> = (0..2)
        .map(|i| PlanSpec {
            initial_speed: input.status.data[i * 8 + 4] as f64,
            samples: 24,
            sampling: Sampling::Sample {
                temperature: 0.7,
                top_k: 8,
            },
            seed: 300 + i as u64,
            greedy_first: i == 0,
        })
        .collect();
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    let planner = burn.planner();
    let plan = |sharing| -> (Vec<PlanOutput>, usize) {
        let mut rows = 0;
        let out = planner
            .plan_scenes_observed(&burn, &input, &tasks, sharing, &mut |_, l| {
                rows += l.len() / tisa_core::actions::JOINT_ACTIONS
            })
            .expect("the batch plans");
        (out.into_iter().map(|r| r.expect("the scene plans")).collect(), rows)
    };
    let (shared, shared_rows) = plan(RowSharing::ByPrefix);
    let (own, own_rows) = plan(RowSharing::PerSample);
    assert!(
        shared_rows < own_rows,
        "{shared_rows} row-steps shared, {own_rows} a row each"
    );
    for (s, (a, b)) in shared.iter().zip(&own).enumerate() {
        assert_eq!(a.best, b.best, "scene {s}");
        for (c, (x, y)) in a.candidates.iter().zip(&b.candidates).enumerate() {
            assert_eq!(x.action_indices, y.action_indices, "scene {s} candidate {c}");
            assert!((x.log_prob - y.log_prob).abs() < 1e-4, "scene {s} candidate {c}");
        }
    }
}
