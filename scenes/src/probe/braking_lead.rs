//! The car ahead in the ego's lane, cruising at the ego's speed until it brakes hard (6 m/s²)
//! half a second or a second before t, at gaps of 6–30 m.

use super::base::{agent, front_of, on_path, Body, Braking, Road};
use super::{case_id, Family, Hazard, Negative, ProbeCase, Size};
use crate::scene::Layout;

const DECEL: f64 = 6.0;

pub fn cases(size: Size) -> Vec<ProbeCase> {
    let (maps, onsets): (&[(Layout, u64)], &[f64]) = match size {
        Size::Small => (&[(Layout::Straight, 1)], &[-1.0]),
        Size::Full => (
            &[(Layout::Straight, 1), (Layout::Straight, 2), (Layout::Curved, 1)],
            &[-1.0, -0.5],
        ),
    };
    let mut out = vec![];
    for &(layout, seed) in maps {
        let road = Road::new(layout, seed);
        let Some(&route) = road.ego_routes().last() else {
            continue;
        };
        let path = road.path(route).clone();
        let s = 110.0;
        for &v in &[5.0, 8.0, 11.0, 14.0] {
            for &gap in &[6.0, 10.0, 15.0, 20.0, 30.0] {
                for &t_brake in onsets {
                    let n = out.len() as u64;
                    let without = road.scene(case_id(Family::BrakingLead, n), route, s, v);
                    let mut with = without.clone();
                    let lead = Braking {
                        s_now: front_of(s) + gap + Body::CAR.length / 2.0,
                        v0: v,
                        t_brake,
                        decel: DECEL,
                    };
                    with.agents.push(agent(1, Body::CAR, false, |t| {
                        let (s, speed) = lead.at(t);
                        on_path(&path, s, 0.0, speed)
                    }));
                    out.push(ProbeCase::new(
                        Family::BrakingLead,
                        format!(
                            "{} #{seed}, {v} m/s, gap {gap} m, braking since {:.1} s",
                            layout.name(),
                            -t_brake
                        ),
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
