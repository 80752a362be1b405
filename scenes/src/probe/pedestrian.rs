//! A zebra crossing 5–40 m ahead with a pedestrian stepping onto it from the kerb, walking in
//! the ego's lane, or coming towards it from the next lane; the negative is the empty zebra.

use super::base::{agent, front_of, Body, Road};
use super::{case_id, Family, Hazard, Negative, ProbeCase, Size};
use crate::geometry::P2;
use crate::scene::{Layout, TrackState};
use tisa_core::Pose2;

const WALK_SPEED: f64 = 1.3;

/// Where the pedestrian is at t, along the zebra's walking line.
#[derive(Debug, Clone, Copy)]
enum Start {
    /// On the right kerb, stepping onto the road.
    RightKerb,
    /// In the middle of the ego's lane, walking to the left.
    InLane,
    /// In the lane to the left of the ego's, walking to the right, towards it.
    FromLeft,
}

pub fn cases(size: Size) -> Vec<ProbeCase> {
    let (seeds, starts): (&[u64], &[Start]) = match size {
        Size::Small => (&[1], &[Start::RightKerb, Start::InLane]),
        Size::Full => (&[1, 2, 3], &[Start::RightKerb, Start::InLane, Start::FromLeft]),
    };
    let mut out = vec![];
    for &seed in seeds {
        let Some(road) = Road::new(Layout::Straight, seed).with_crossing(200.0, 3.5) else {
            continue;
        };
        let (Some(&route), Some(crossing)) = (road.ego_routes().last(), road.built.crossings.last()) else {
            continue;
        };
        let path = road.path(route).clone();
        let Some(zebra) = road
            .built
            .map
            .crosswalks
            .get(crossing.polygon)
            .and_then(|p| <[P2; 4]>::try_from(p.as_slice()).ok())
        else {
            continue;
        };
        let walk = crossing.walk;
        let Some(u_lane) = path.crossed_by(walk[0], walk[1]) else {
            continue;
        };
        let near_edge = zebra.iter().map(|c| path.project(*c).0).fold(f64::INFINITY, f64::min);
        let len = (walk[1][0] - walk[0][0]).hypot(walk[1][1] - walk[0][1]);
        let dir = [(walk[1][0] - walk[0][0]) / len, (walk[1][1] - walk[0][1]) / len];
        for &v in &[2.0, 5.0, 8.0, 11.0, 14.0] {
            for &d in &[5.0, 10.0, 15.0, 20.0, 30.0, 40.0] {
                for &start in starts {
                    let (u, sign) = match start {
                        Start::RightKerb => (crossing.kerbs.0 - 0.2, 1.0),
                        Start::InLane => (u_lane - 0.5, 1.0),
                        Start::FromLeft => (u_lane + 3.5, -1.0),
                    };
                    let p0 = [walk[0][0] + u * dir[0], walk[0][1] + u * dir[1]];
                    let vel = [sign * WALK_SPEED * dir[0], sign * WALK_SPEED * dir[1]];
                    let heading = vel[1].atan2(vel[0]);
                    let n = out.len() as u64;
                    let s = near_edge - front_of(0.0) - d;
                    let without = road.scene(case_id(Family::Pedestrian, n), route, s, v);
                    let mut with = without.clone();
                    with.agents.push(agent(1, Body::PEDESTRIAN, false, |t| TrackState {
                        pose: Pose2::new(p0[0] + vel[0] * t, p0[1] + vel[1] * t, heading),
                        velocity: vel,
                    }));
                    out.push(ProbeCase::new(
                        Family::Pedestrian,
                        format!("straight #{seed}, {v} m/s, zebra {d} m ahead, pedestrian {start:?}"),
                        v,
                        d,
                        with,
                        Hazard::Crossing {
                            id: 1,
                            zebra,
                            lane: path.clone(),
                        },
                        Negative::Removed(without),
                    ));
                }
            }
        }
    }
    out
}
