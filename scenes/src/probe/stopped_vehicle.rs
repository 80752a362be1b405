//! A car standing in the ego's lane ahead, at gaps of 3–40 m, ego speeds 2–15 m/s.

use super::base::{agent, front_of, on_path, Body, Road};
use super::{case_id, Family, Hazard, Negative, ProbeCase, Size};
use crate::scene::Layout;

pub const SPEEDS: [f64; 5] = [2.0, 5.0, 8.0, 11.0, 15.0];
pub const GAPS: [f64; 9] = [3.0, 5.0, 8.0, 12.0, 16.0, 20.0, 25.0, 30.0, 40.0];

pub fn cases(size: Size) -> Vec<ProbeCase> {
    let maps: &[(Layout, u64)] = match size {
        Size::Small => &[(Layout::Straight, 1)],
        Size::Full => &[
            (Layout::Straight, 1),
            (Layout::Straight, 2),
            (Layout::Curved, 1),
            (Layout::Curved, 2),
        ],
    };
    let mut out = vec![];
    for &(layout, seed) in maps {
        let road = Road::new(layout, seed);
        // Every forward lane in the full set, the kerb side in the small one.
        let routes: Vec<usize> = match size {
            Size::Small => road.ego_routes().last().copied().into_iter().collect(),
            Size::Full => road.ego_routes().to_vec(),
        };
        for &route in &routes {
            let path = road.path(route).clone();
            let s = 110.0;
            for &v in &SPEEDS {
                for &gap in &GAPS {
                    let n = out.len() as u64;
                    let without = road.scene(case_id(Family::StoppedVehicle, n), route, s, v);
                    let mut with = without.clone();
                    let s_car = front_of(s) + gap + Body::CAR.length / 2.0;
                    with.agents
                        .push(agent(1, Body::CAR, false, |_| on_path(&path, s_car, 0.0, 0.0)));
                    out.push(ProbeCase::new(
                        Family::StoppedVehicle,
                        format!("{} #{seed} lane {route}, {v} m/s, gap {gap} m", layout.name()),
                        v,
                        gap,
                        with,
                        Hazard::RoadUser {
                            id: 1,
                            front_margin: 1.0,
                        },
                        Negative::Removed(without),
                    ));
                }
            }
        }
    }
    out
}
