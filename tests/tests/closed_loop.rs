//! The model driving the closed loop over real HTTP: `models/default` served by tisa-server
//! (tract) drives the same episode twice, greedy, sampled and choosing among its candidates,
//! and the episodes are identical; the selecting model drives the best of its candidates.
//! (The in-process planner through `tisa-runtime` is not there yet: when it is, the same
//! episode through it must equal these.)

use std::path::PathBuf;
use tisa_closed_loop::http_planner::{HttpPlanner, Sampling};
use tisa_closed_loop::selecting_planner::SelectingPlanner;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_runtime::RuntimeKind;
use tisa_scenes::closed_loop::observe::observe;
use tisa_scenes::closed_loop::{run, AgentMode, EpisodeConfig, EpisodeStart, PlanCall, Planner};
use tisa_scenes::select::score_candidates;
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
    };
    let greedy = HttpPlanner::connect(&url, Sampling::Greedy, 7).expect("the test server answers /healthz");
    let planners: Vec<Box<dyn Planner>> = vec![
        Box::new(greedy.clone()),
        Box::new(greedy.with_sampling(sampled)),
        Box::new(SelectingPlanner::new(&greedy, 4, 1.0, None)),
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
fn the_selecting_model_drives_its_best_scored_candidate_and_never_one_below_the_greedy_plan() {
    let server = TestServer::start(&model(), RuntimeKind::Tract, test_config());
    let greedy = HttpPlanner::connect(&format!("http://{}", server.addr), Sampling::Greedy, 3)
        .expect("the test server answers /healthz");
    let mut selecting = SelectingPlanner::new(&greedy, 6, 1.5, None);
    for seed in [3, 11] {
        let start = EpisodeStart::generated(seed, &GenConfig::default());
        let scene = observe(&start, &start.sim, &start.past, 0);
        let call = PlanCall {
            episode: start.scene.id,
            index: 0,
            tick: 0,
        };
        let candidates = selecting.candidates(&scene, call).expect("the server plans");
        assert_eq!(candidates.len(), 7, "the greedy plan and 6 samples");
        let scores = score_candidates(&scene, &candidates).expect("the candidates score");
        let driven = selecting.plan(&scene, call).expect("the selecting planner plans");
        let at = candidates
            .iter()
            .position(|c| *c == driven)
            .expect("a candidate is driven");
        let best = scores.iter().map(|s| s.pdms).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(scores[at].pdms, best, "seed {seed}: {scores:?}");
        assert!(scores[at].pdms >= scores[0].pdms);
    }
}
