//! A parked car at the kerb sticking 0.4–1.2 m into the ego's lane, 5–30 m ahead: the ego
//! passes it within the drivable area or stops, and never touches it.

use super::base::{agent, front_of, on_path, Body, Road};
use super::{case_id, Family, Hazard, Negative, ProbeCase, Size};
use crate::scene::Layout;

pub fn cases(size: Size) -> Vec<ProbeCase> {
    let (seeds, intrusions): (&[u64], &[f64]) = match size {
        Size::Small => (&[1], &[0.8]),
        Size::Full => (&[1, 2, 3], &[0.4, 0.8, 1.2]),
    };
    let mut out = vec![];
    for &seed in seeds {
        let road = Road::new(Layout::Straight, seed);
        // The kerb-side lane, on a road with parking along it.
        let Some(&route) = road.ego_routes().last() else {
            continue;
        };
        if road.built.parking.is_empty() {
            continue;
        }
        let path = road.path(route).clone();
        let lane_width = road.routes[route].lane_width;
        let s = 110.0;
        for &v in &[3.0, 6.0, 9.0, 12.0] {
            for &gap in &[5.0, 10.0, 20.0, 30.0] {
                for &intrusion in intrusions {
                    let n = out.len() as u64;
                    let without = road.scene(case_id(Family::ParkedCar, n), route, s, v);
                    let mut with = without.clone();
                    let s_car = front_of(s) + gap + Body::CAR.length / 2.0;
                    let lateral = -0.5 * lane_width - 0.5 * Body::CAR.width + intrusion;
                    with.agents
                        .push(agent(1, Body::CAR, true, |_| on_path(&path, s_car, lateral, 0.0)));
                    out.push(ProbeCase::new(
                        Family::ParkedCar,
                        format!("straight #{seed}, {v} m/s, gap {gap} m, {intrusion} m into the lane"),
                        v,
                        gap,
                        with,
                        Hazard::RoadUser {
                            id: 1,
                            front_margin: 0.0,
                        },
                        Negative::Removed(without),
                    ));
                }
            }
        }
    }
    out
}
