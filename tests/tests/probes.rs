//! The shipped model reacts: the small set of reaction probes (`tisa_scenes::probe`), every
//! case posted as a `scene` request to tisa-server serving `models/default` (tract), with and
//! without the thing it controls, greedy and with the server's scored selection. A regression test of what `docs/results.md` reports on the
//! full set.

use std::path::PathBuf;
use tisa_e2e::harness::{test_config, TestServer};
use tisa_e2e::requests::scene_request;
use tisa_runtime::RuntimeKind;
use tisa_scenes::probe::{evaluate, probe_set, Family, Size};
use tisa_scenes::Scene;
use tisa_server::http::response::PlanReply;

/// Candidates and their temperature for `"select": "score"`.
#[derive(Clone, Copy)]
struct Selection {
    samples: usize,
    temperature: f64,
}

fn plan(server: &TestServer, scene: &Scene, selection: Option<Selection>) -> tisa_core::Trajectory {
    let mut body = scene_request(scene);
    if let Some(s) = selection {
        body["select"] = "score".into();
        body["samples"] = s.samples.into();
        body["temperature"] = s.temperature.into();
    }
    let response = server.post(&body);
    assert_eq!(response.status, 200, "{}", response.text());
    let reply: PlanReply = serde_json::from_slice(&response.body).expect("a plan reply");
    reply.plan.trajectory(reply.horizon.dt, scene.ego.velocity[0])
}

/// Plans every small-set case with and without its thing (`selection`: the best-scored of its
/// candidates, else greedy) and checks each family against `minima`.
fn check_reactions(selection: Option<Selection>, minima: &[(Family, f64, f64)]) {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let server = TestServer::start(&repo.join("models/default"), RuntimeKind::Tract, test_config());
    let cases = probe_set(Size::Small);
    let with: Vec<_> = cases.iter().map(|c| plan(&server, &c.with, selection)).collect();
    let without: Vec<_> = cases.iter().map(|c| plan(&server, &c.without, selection)).collect();
    let report = evaluate(&cases, &with, &without).expect("the plans evaluate");
    eprintln!("{}", report.table());
    for &(family, min_reaction, max_false_stops) in minima {
        let f = report.family(family).expect("every family has cases");
        // A reaction counts where the plan without the thing drives on: stopping there anyway
        // is a habit, not a reaction to what is ahead.
        let rate = f.reacted_not_by_habit as f64 / f.decisive.max(1) as f64;
        assert!(
            rate >= min_reaction,
            "{}: reacts (not by habit) in {:.0} % of the decisive cases, below {:.0} %\n{}",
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
    // The bound on false stops is over all negatives.
    let negatives: usize = report.families.iter().map(|f| f.cases).sum();
    let false_stops: usize = report.families.iter().map(|f| f.false_stops).sum();
    assert!(
        false_stops as f64 <= 0.05 * negatives as f64,
        "{false_stops} false stops in {negatives} negatives, above 5 %\n{}",
        report.table()
    );
    server.shutdown().expect("graceful shutdown");
}

#[test]
fn the_shipped_model_reacts_to_what_is_ahead() {
    // What the shipped model reaches on the small set, a little below what it scores (the
    // figures are in docs/results.md): a change that makes it stop reacting fails here.
    check_reactions(None, &MINIMA);
}

#[test]
fn with_scored_selection_the_shipped_model_reacts_to_what_is_ahead() {
    let selection = Selection {
        samples: 16,
        temperature: 1.5,
    };
    check_reactions(Some(selection), &SELECTED_MINIMA);
}

/// (family, lowest reaction rate not by habit, highest false-stop rate): a little below what
/// `models/default` reaches on the small set (`trainer probe --checkpoint` of its run, and
/// `tisa-eval probes --size small --select greedy` in tract: 18/27, 7/17, 7/29 (8/29 with the
/// one whose empty scene it stops in too), 4/11, 2/7, 6/7; three false stops, in the 60
/// pedestrian negatives), so that a case or two changing between burn and tract does not fail it.
const MINIMA: [(Family, f64, f64); 6] = [
    (Family::StoppedVehicle, 0.55, 0.05),
    (Family::BrakingLead, 0.3, 0.05),
    (Family::Pedestrian, 0.2, 0.1),
    (Family::ParkedCar, 0.25, 0.05),
    (Family::CrossingTraffic, 0.14, 0.05),
    (Family::LaneEnd, 0.7, 0.05),
];

/// The same with `"select": "score"` over 16 candidates at temperature 1.5, a little below what
/// `models/default` reaches on the small set (`tisa-eval probes --size small --select score
/// --samples 16 --temperature 1.5`: 24/27, 16/17, 12/29 (13/29 with the one by habit), 11/11,
/// 6/7, 7/7; one false stop, in the 60 pedestrian negatives).
const SELECTED_MINIMA: [(Family, f64, f64); 6] = [
    (Family::StoppedVehicle, 0.8, 0.05),
    (Family::BrakingLead, 0.8, 0.1),
    (Family::Pedestrian, 0.35, 0.05),
    (Family::ParkedCar, 0.9, 0.05),
    (Family::CrossingTraffic, 0.7, 0.05),
    (Family::LaneEnd, 0.85, 0.05),
];
