//! The shipped model: `models/default` served by tisa-server (tract) plans the shipped example
//! scene (`examples/plan_scene.json`), and the plan is on the road and collision-free by the
//! project's own PDM scorer.

use serde_json::Value;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::repo::root as repo;
use tisa_runtime::RuntimeKind;
use tisa_scenes::{PdmScorer, Scene};
use tisa_server::http::response::PlanReply;

#[test]
fn default_model_plans_the_example_scene_on_the_road_without_collision() {
    let request: Value = serde_json::from_slice(
        &std::fs::read(repo().join("examples/plan_scene.json")).expect("examples/plan_scene.json is shipped"),
    )
    .expect("the example request is JSON");
    let scene: Scene = serde_json::from_value(request["scene"].clone()).expect("the example holds a scene");

    let server = TestServer::start(&repo().join("models/default"), RuntimeKind::Tract, test_config());
    let response = server.post(&request);
    assert_eq!(response.status, 200, "{}", response.text());
    let reply: PlanReply = serde_json::from_slice(&response.body).expect("a plan reply");
    assert_eq!(reply.plan.poses.len(), reply.horizon.steps);

    let plan = reply.plan.trajectory(reply.horizon.dt, scene.ego.velocity[0]);
    let score = PdmScorer::default().score(&scene, &plan).expect("the plan scores");
    assert_eq!(
        score.nc, 1.0,
        "the shipped model collides on the example scene: {score:?}"
    );
    assert_eq!(
        score.dac, 1.0,
        "the shipped model leaves the drivable area on the example scene: {score:?}"
    );
    server.shutdown().expect("graceful shutdown");
}
