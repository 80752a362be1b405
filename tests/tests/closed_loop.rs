//! The model driving the closed loop over real HTTP: `models/default` served by tisa-server
//! (tract) drives the same episode twice, greedy and sampled, and the episodes are identical.
//! (The in-process planner through the shared runtime crate is not there yet: when it is, the
//! same episode through it must equal these.)

use std::path::PathBuf;
use tisa_closed_loop::http_planner::{HttpPlanner, Sampling};
use tisa_e2e::harness::{test_config, TestServer};
use tisa_scenes::closed_loop::{run, AgentMode, EpisodeConfig, EpisodeStart, Planner};
use tisa_scenes::GenConfig;
use tisa_server::runtime::RuntimeKind;

#[test]
fn the_model_over_http_drives_an_episode_the_same_way_twice() {
    let model = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default");
    let server = TestServer::start(&model, RuntimeKind::Tract, test_config());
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
    for sampling in [Sampling::Greedy, sampled] {
        let mut planner = HttpPlanner::connect(&url, sampling, 7).expect("the test server answers /healthz");
        let a = run(&start, &mut planner, &cfg).unwrap_or_else(|e| panic!("{}: {e}", planner.name()));
        let b = run(&start, &mut planner, &cfg).unwrap_or_else(|e| panic!("{}: {e}", planner.name()));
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
