//! The simulation: every road user, the map's routes, lane drops and drivable area, and the step
//! in which each road user decides from the state before it, then all move, and lane changes
//! are applied last.

use super::conflicts::{conflict_pair, conflicts_of, Conflict};
use super::decision::{Decision, NudgeChange, RouteChange};
use super::vehicle::{Behaviour, Replay, RoutePath, Vehicle};
use crate::geometry::P2;
use crate::scene::SCENE_DT;
use tisa_core::kinematics::{step, Action, EgoState};
use tisa_core::Pose2;

/// What a step of the simulation did, for scene tags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Vehicle `id` changed from route `from` to `to`; `follower` is its new follower's id.
    LaneChange {
        step: usize,
        id: u32,
        from: usize,
        to: usize,
        follower: Option<u32>,
        forced: bool,
    },
    /// Vehicle `id` is stopping or slowing for a pedestrian at a crossing.
    YieldPedestrian { step: usize, id: u32 },
}

/// Lateral-offset dynamics: natural frequency (1/s) and acceleration limit (m/s²).
const LAT_OMEGA: f64 = 1.1;
const LAT_ACCEL: f64 = 0.8;

#[derive(Clone)]
pub struct Simulation {
    pub vehicles: Vec<Vehicle>,
    pub(super) conflicts: Vec<Vec<Conflict>>,
    /// Steps taken so far.
    pub steps: usize,
    /// The routes vehicles can be on and change between.
    pub routes: Vec<RoutePath>,
    /// For each route, the routes beside it in the same direction (lane-change targets).
    pub neighbours: Vec<Vec<usize>>,
    /// Lane drops: (taper lane, the lane it merges into).
    pub merges: Vec<(u32, u32)>,
    /// Drivable-area polygons (a nudge must keep the footprint on them); empty: unchecked.
    pub drivable: Vec<Vec<P2>>,
    /// What happened, in order.
    pub events: Vec<Event>,
}

impl Simulation {
    pub fn new(vehicles: Vec<Vehicle>) -> Simulation {
        let conflicts = conflicts_of(&vehicles, &[]);
        Simulation {
            vehicles,
            conflicts,
            steps: 0,
            routes: vec![],
            neighbours: vec![],
            merges: vec![],
            drivable: vec![],
            events: vec![],
        }
    }

    /// A simulation with the map's routes (for lane changes), lane drops and drivable area.
    pub fn with_world(
        vehicles: Vec<Vehicle>,
        routes: Vec<RoutePath>,
        neighbours: Vec<Vec<usize>>,
        merges: Vec<(u32, u32)>,
        drivable: Vec<Vec<P2>>,
    ) -> Simulation {
        let conflicts = conflicts_of(&vehicles, &merges);
        Simulation {
            vehicles,
            conflicts,
            steps: 0,
            routes,
            neighbours,
            merges,
            drivable,
            events: vec![],
        }
    }

    fn refresh_conflicts(&mut self, i: usize) {
        for row in &mut self.conflicts {
            row.retain(|c| c.other != i);
        }
        self.conflicts[i].clear();
        for j in 0..self.vehicles.len() {
            if j == i {
                continue;
            }
            let (a, b) = (i.min(j), i.max(j));
            if let Some((ca, cb)) = conflict_pair(&self.vehicles, a, b, &self.merges) {
                self.conflicts[a].push(ca);
                self.conflicts[b].push(cb);
            }
        }
    }

    fn decide(&self, i: usize) -> Decision {
        let me = &self.vehicles[i];
        let mut d = Decision {
            accel: 0.0,
            yaw_rate: 0.0,
            change: None,
            nudge: NudgeChange::Keep,
            wait_back: vec![],
            yielding: false,
            walker_waiting: false,
        };
        let driver = match &me.behaviour {
            Behaviour::Drives(driver) => driver,
            Behaviour::Walks(_) => {
                let (v, waiting) = self.walker_speed(i);
                d.accel = v;
                d.walker_waiting = waiting;
                return d;
            }
            Behaviour::Stands | Behaviour::Replays(_) => return d,
        };
        if let Some(c) = driver.control {
            d.accel = c.accel;
            d.yaw_rate = c.yaw_rate;
            return d;
        }
        let leader = self.leader_of(i);
        let crosswalk = self.crosswalk_gap(i, driver);
        d.yielding = crosswalk.is_some_and(|g| g < 40.0);
        d.accel = self.accel(i, driver, leader, crosswalk);
        d.yaw_rate = self.yaw_rate(i, driver);
        if !self.routes.is_empty() {
            d.change = self.lane_change(i, driver, leader);
        }
        let (nudge, wait) = self.plan_nudge(i, driver);
        d.nudge = nudge;
        d.wait_back = wait;
        d
    }

    /// Advances every vehicle by one step of 0.1 s.
    pub fn step(&mut self) {
        let decisions: Vec<Decision> = (0..self.vehicles.len()).map(|i| self.decide(i)).collect();
        self.steps += 1;
        let step_no = self.steps;
        let mut changed = vec![];
        for (i, d) in decisions.into_iter().enumerate() {
            let v = &mut self.vehicles[i];
            let driver = match &mut v.behaviour {
                Behaviour::Drives(driver) => driver,
                Behaviour::Replays(Replay { track, .. }) => {
                    if let Some(s) = track.get(step_no.min(track.len().saturating_sub(1))) {
                        v.pose = s.pose;
                        v.v = s.speed();
                    }
                    continue;
                }
                Behaviour::Stands => continue,
                Behaviour::Walks(w) => {
                    w.waiting = d.walker_waiting;
                    v.v = d.accel;
                    v.s += v.v * SCENE_DT;
                    let p = w.path.pose_at(v.s);
                    v.pose = Pose2::new(p.x, p.y, p.heading);
                    continue;
                }
            };
            if d.yielding {
                self.events.push(Event::YieldPedestrian {
                    step: step_no,
                    id: v.id,
                });
            }
            match d.nudge {
                NudgeChange::Keep => {}
                NudgeChange::Set(n) => driver.nudge = Some(n),
                NudgeChange::End => driver.nudge = None,
            }
            driver.wait_back = d.wait_back;
            let state = EgoState {
                x: v.pose.x,
                y: v.pose.y,
                v: v.v,
                heading: v.pose.heading,
            };
            let (a, w) = (d.accel, d.yaw_rate);
            let next = step(&state, Action { accel: a, yaw_rate: w }, SCENE_DT);
            // A stop within the step means the deceleration actually applied was less.
            v.a = if next.v == 0.0 && a < 0.0 { -v.v / SCENE_DT } else { a };
            v.yaw_rate = w;
            v.v = next.v;
            v.pose = Pose2::new(next.x, next.y, next.heading);
            let (s, _) = v
                .path
                .project_window([next.x, next.y], v.s - 1.0, v.s + v.v * SCENE_DT + 3.0);
            v.s = s.max(v.s);
            // The lateral offset: critically damped towards its target, rate-limited.
            let target = driver.offset_target();
            let acc = (LAT_OMEGA * LAT_OMEGA * (target - v.offset) - 2.0 * LAT_OMEGA * driver.offset_rate)
                .clamp(-LAT_ACCEL, LAT_ACCEL);
            // Slower sideways at low speed: the heading of the move stays that of a lane change.
            let lat_max = driver.lateral_speed.min(0.4 + 0.1 * v.v);
            driver.offset_rate = (driver.offset_rate + acc * SCENE_DT).clamp(-lat_max, lat_max);
            v.offset += driver.offset_rate * SCENE_DT;
            if let Some(change) = d.change {
                changed.push((i, change));
            }
        }
        for (i, RouteChange { to, follower, forced }) in changed {
            let Some(route) = self.routes.get(to).cloned() else {
                continue;
            };
            let from = self.vehicles[i].route.unwrap_or(to);
            self.vehicles[i].switch_route(to, &route, step_no);
            if let Some(driver) = self.vehicles[i].driver_mut().filter(|_| forced) {
                driver.forced_change = None;
            }
            self.refresh_conflicts(i);
            self.events.push(Event::LaneChange {
                step: step_no,
                id: self.vehicles[i].id,
                from,
                to,
                follower,
                forced,
            });
        }
    }
}
