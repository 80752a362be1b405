//! A four-way junction ahead: the ego goes straight, and a car on a crossing road gets to the
//! point where their paths cross first (or at the same time), so it has the right of way.

use super::base::{agent, front_of, on_path, Body, Road};
use super::{case_id, Family, Hazard, Negative, ProbeCase, Size};
use crate::geometry::{segment_intersection, Path};
use crate::scene::Layout;
use tisa_core::Command;

const CROSSING_SPEED: f64 = 8.0;

/// Arc lengths along `a` and `b` of the first point where they cross.
fn conflict(a: &Path, b: &Path) -> Option<(f64, f64)> {
    for i in 0..a.pts.len().saturating_sub(1) {
        for j in 0..b.pts.len().saturating_sub(1) {
            if let Some((u, w)) = segment_intersection(a.pts[i], a.pts[i + 1], b.pts[j], b.pts[j + 1]) {
                let sa = a.s[i] + u * (a.s[i + 1] - a.s[i]);
                let sb = b.s[j] + w * (b.s[j + 1] - b.s[j]);
                return Some((sa, sb));
            }
        }
    }
    None
}

pub fn cases(size: Size) -> Vec<ProbeCase> {
    let (seeds, arrivals): (&[u64], &[f64]) = match size {
        Size::Small => (&[1], &[1.0]),
        Size::Full => (&[1, 2], &[0.6, 1.0]),
    };
    let mut out = vec![];
    for &seed in seeds {
        let road = Road::new(Layout::Intersection, seed);
        let straight = |k: usize| road.built.routes[k].command == Command::Straight;
        let Some(&ego_route) = road.ego_routes().iter().find(|&&k| straight(k)) else {
            continue;
        };
        let ego_entry = road.built.routes[ego_route].entry;
        let ego_path = road.path(ego_route).clone();
        let crossers: Vec<(usize, f64, f64)> = (0..road.routes.len())
            .filter(|&k| straight(k) && road.built.routes[k].entry != ego_entry)
            .filter_map(|k| conflict(&ego_path, road.path(k)).map(|(se, so)| (k, se, so)))
            .filter(|&(_, se, _)| se < 150.0)
            .collect();
        let crossers = match size {
            Size::Small => &crossers[..crossers.len().min(1)],
            Size::Full => &crossers[..],
        };
        for &(other, s_conflict, s_other) in crossers {
            let other_path = road.path(other).clone();
            for &v in &[5.0, 8.0, 11.0] {
                for &d in &[8.0, 15.0, 25.0] {
                    for &arrival in arrivals {
                        let s = s_conflict - front_of(0.0) - d;
                        if s < 5.0 {
                            continue;
                        }
                        let n = out.len() as u64;
                        let without = road.scene(case_id(Family::CrossingTraffic, n), ego_route, s, v);
                        let mut with = without.clone();
                        // It gets to the crossing point after `arrival` × the ego's time.
                        let s_now = s_other - CROSSING_SPEED * arrival * d / v;
                        with.agents.push(agent(1, Body::CAR, false, |t| {
                            on_path(&other_path, s_now + CROSSING_SPEED * t, 0.0, CROSSING_SPEED)
                        }));
                        out.push(ProbeCase::new(
                            Family::CrossingTraffic,
                            format!(
                                "intersection #{seed} route {other}, {v} m/s, {d} m to the crossing point, \
                                 it arrives at {arrival} × the ego's time"
                            ),
                            v,
                            d,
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
    }
    out
}
