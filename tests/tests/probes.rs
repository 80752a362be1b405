//! The shipped model reacts: the small set of reaction probes (`tisa_scenes::probe`), every
//! case posted as a `scene` request to tisa-server serving `models/default` (tract), with and
//! without the thing it controls. A regression test of what `docs/results.md` reports on the
//! full set.

use std::path::PathBuf;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::requests::scene_request;
use tisa_runtime::RuntimeKind;
use tisa_scenes::probe::{evaluate, probe_set, Family, Size};
use tisa_scenes::Scene;
use tisa_server::http::response::PlanReply;

fn plan(server: &TestServer, scene: &Scene) -> tisa_core::Trajectory {
    let response = server.post(&scene_request(scene));
    assert_eq!(response.status, 200, "{}", response.text());
    let reply: PlanReply = serde_json::from_slice(&response.body).expect("a plan reply");
    reply.plan.trajectory(reply.horizon.dt, scene.ego.velocity[0])
}

#[test]
fn the_shipped_model_reacts_to_what_is_ahead() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let server = TestServer::start(&repo.join("models/default"), RuntimeKind::Tract, test_config());
    let cases = probe_set(Size::Small);
    let with: Vec<_> = cases.iter().map(|c| plan(&server, &c.with)).collect();
    let without: Vec<_> = cases.iter().map(|c| plan(&server, &c.without)).collect();
    let report = evaluate(&cases, &with, &without).expect("the plans evaluate");
    eprintln!("{}", report.table());
    // What the shipped model reaches on the small set, a little below what it scores (the
    // figures are in docs/results.md): a change that makes it stop reacting fails here.
    for (family, min_reaction, max_false_stops) in MINIMA {
        let f = report.family(family).expect("every family has cases");
        let rate = f.reaction_rate().unwrap_or(0.0);
        assert!(
            rate >= min_reaction,
            "{}: reacts in {:.0} % of the decisive cases, below {:.0} %\n{}",
            family.name(),
            100.0 * rate,
            100.0 * min_reaction,
            report.table()
        );
        assert!(
            f.false_stop_rate() <= max_false_stops,
            "{}: {:.0} % false stops, above {:.0} %\n{}",
            family.name(),
            100.0 * f.false_stop_rate(),
            100.0 * max_false_stops,
            report.table()
        );
    }
    server.shutdown().expect("graceful shutdown");
}

/// (family, lowest reaction rate, highest false-stop rate): a little below what `models/default`
/// reaches on the small set (`trainer probe --checkpoint` of its run: 5/27, 2/17, 7/29, 9/11,
/// 1/7, 7/7, no false stops), so that one case changing between burn and tract does not fail it.
const MINIMA: [(Family, f64, f64); 6] = [
    (Family::StoppedVehicle, 0.10, 0.05),
    (Family::BrakingLead, 0.05, 0.05),
    (Family::Pedestrian, 0.12, 0.05),
    (Family::ParkedCar, 0.5, 0.05),
    (Family::CrossingTraffic, 0.0, 0.05),
    (Family::LaneEnd, 0.7, 0.05),
];
