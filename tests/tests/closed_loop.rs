//! The model driving the closed loop over real HTTP: `models/default` served by tisa-server
//! (tract) drives the same episode twice, greedy, sampled and with the server's scored
//! selection, and the episodes are identical; the scored model drives the candidate the server
//! scored best; and the model in process through `tisa-runtime` drives, in tract and in ORT,
//! exactly the episode it drives over HTTP.

use std::path::PathBuf;
use tisa_closed_loop::http_planner::{trajectory, HttpPlanner};
use tisa_closed_loop::model_sampling::Sampling;
use tisa_closed_loop::runtime_planner::RuntimePlanner;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_runtime::RuntimeKind;
use tisa_scenes::closed_loop::observe::observe;
use tisa_scenes::closed_loop::{run, AgentMode, EpisodeConfig, EpisodeStart, PlanCall, Planner};
use tisa_scenes::GenConfig;

fn model() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default")
}

#[test]
fn the_model_over_http_drives_an_episode_the_same_way_twice() {
    let server = TestServer::start(&model(), RuntimeKind::Tract, test_config());
    let url = format!("http://{}", server.addr);
    let start = EpisodeStart::generated(3, &GenConfig::default());
    let cfg = EpisodeConfig {
        duration: 2.0,
        agents: AgentMode::Reactive,
        ..EpisodeConfig::default()
    };
    let sampled = Sampling::Sampled {
        samples: 4,
        temperature: 1.0,
        top_k: None,
        scored: false,
    };
    let scored = Sampling::Sampled {
        samples: 4,
        temperature: 1.0,
        top_k: None,
        scored: true,
    };
    let greedy = HttpPlanner::connect(&url, Sampling::Greedy, 7).expect("the test server answers /healthz");
    let planners: Vec<Box<dyn Planner>> = vec![
        Box::new(greedy.clone()),
        Box::new(greedy.with_sampling(sampled)),
        Box::new(greedy.with_sampling(scored)),
    ];
    for mut planner in planners {
        let a = run(&start, planner.as_mut(), &cfg).unwrap_or_else(|e| panic!("{}: {e}", planner.name()));
        let b = run(&start, planner.as_mut(), &cfg).unwrap_or_else(|e| panic!("{}: {e}", planner.name()));
        assert_eq!(a.episode, b.episode, "{}", planner.name());
        // The model planned every 0.5 s: 8 poses of 0.5 s after t, each plan.
        assert!(!a.episode.plans.is_empty());
        assert!(
            a.episode.plans.iter().all(|p| p.poses.len() == 9),
            "{:?}",
            a.episode.plans[0]
        );
    }
}

#[test]
fn the_scored_model_drives_the_candidate_the_server_scored_best() {
    let server = TestServer::start(&model(), RuntimeKind::Tract, test_config());
    let greedy = HttpPlanner::connect(&format!("http://{}", server.addr), Sampling::Greedy, 3)
        .expect("the test server answers /healthz");
    let mut scored = greedy.with_sampling(Sampling::Sampled {
        samples: 7,
        temperature: 1.5,
        top_k: None,
        scored: true,
    });
    for seed in [3, 11] {
        let start = EpisodeStart::generated(seed, &GenConfig::default());
        let scene = observe(&start, &start.sim, &start.past, 0);
        let call = PlanCall {
            episode: start.scene.id,
            index: 0,
            tick: 0,
        };
        let reply = scored.reply(&scene, call).expect("the server plans");
        let candidates = reply.candidates.as_ref().expect("candidates");
        assert_eq!(candidates.len(), 7, "the greedy plan and 6 samples");
        let greedy_plan = greedy.reply(&scene, call).expect("the greedy plan");
        assert_eq!(candidates[0].action_indices, greedy_plan.plan.action_indices);
        let scores = reply.selection.scores.as_ref().expect("scores");
        let best = scores.iter().map(|s| s.pdms).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(scores[reply.best].pdms, best, "seed {seed}: {scores:?}");
        let driven = scored.plan(&scene, call).expect("the scored planner plans");
        let dt = reply.horizon.dt;
        let chosen = trajectory(&candidates[reply.best], dt, scene.ego.velocity[0]).expect("a trajectory");
        assert_eq!(driven, chosen, "seed {seed}");
    }
}

#[test]
fn the_model_in_process_drives_the_episode_it_drives_over_http_in_tract_and_ort() {
    let files = std::sync::Arc::new(tisa_runtime::ModelFiles::load(&model()).expect("the shipped model"));
    let cfg = EpisodeConfig {
        duration: 2.0,
        agents: AgentMode::Reactive,
        ..EpisodeConfig::default()
    };
    let start = EpisodeStart::generated(3, &GenConfig::default());
    let scored = Sampling::Sampled {
        samples: 6,
        temperature: 1.5,
        top_k: None,
        scored: true,
    };
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let server = TestServer::start(&model(), kind, test_config());
        let options = tisa_runtime::RuntimeOptions {
            kind,
            ..tisa_runtime::RuntimeOptions::default()
        };
        let runtime = tisa_runtime::load(&files.graphs(), &options).expect("the runtime loads");
        let runtime: std::sync::Arc<dyn tisa_runtime::Runtime> = std::sync::Arc::from(runtime);
        for sampling in [Sampling::Greedy, scored] {
            let mut http = HttpPlanner::connect(&format!("http://{}", server.addr), sampling, 7)
                .expect("the test server answers /healthz");
            let mut local = RuntimePlanner::new(files.clone(), runtime.clone(), sampling, 7);
            let over_http = run(&start, &mut http, &cfg).expect("the episode over HTTP");
            let mut in_process = run(&start, &mut local, &cfg).expect("the episode in process").episode;
            assert_eq!(
                in_process.planner,
                format!("{}-in-process-{}", http.name(), runtime.name())
            );
            in_process.planner = over_http.episode.planner.clone();
            assert_eq!(in_process, over_http.episode, "{} in {kind:?}", http.name());
        }
    }
}
