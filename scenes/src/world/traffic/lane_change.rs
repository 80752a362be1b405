//! MOBIL lane changes and scripted cut-ins: the route beside its own a vehicle changes onto now,
//! and who becomes its new follower there.

use super::decision::RouteChange;
use super::perception::Neighbour;
use super::simulation::Simulation;
use super::vehicle::Driver;
use tisa_core::se2::wrap_angle;

/// Steps between two lane changes of one vehicle.
const LANE_CHANGE_COOLDOWN: usize = 60;

/// What changing onto a lane beside would do: the acceleration it would have there, and its
/// new follower's (if any) loss of acceleration.
struct Onto {
    accel: f64,
    follower: Option<u32>,
    follower_loss: f64,
}

impl Simulation {
    /// MOBIL: the change driver `i` makes now, if any.
    pub(super) fn lane_change(&self, i: usize, driver: &Driver, leader: Option<Neighbour>) -> Option<RouteChange> {
        let me = &self.vehicles[i];
        let route = me.route?;
        let forced = driver
            .forced_change
            .filter(|f| (f.from_step..=f.until_step).contains(&self.steps));
        let lc = driver.lane_change;
        if (lc.is_none() && forced.is_none()) || !self.may_change_now(i, driver, forced.is_some()) {
            return None;
        }
        let v0 = me.desired_speed().max(0.0);
        let here = leader.map(|l| vec![(l.gap, l.v)]).unwrap_or_default();
        let a_here = driver.idm.accel(me.v, v0, &here);
        let urge = self.lane_end_urge(route, me.s);
        let candidates: Vec<usize> = match forced {
            Some(f) => vec![f.target],
            None => self.neighbours.get(route).cloned().unwrap_or_default(),
        };
        // The most it may have to brake in the new lane, and its new follower too.
        let safe_decel = forced.map_or(lc.map_or(2.0, |l| l.safe_decel), |fc| fc.safe_decel);
        let mut best: Option<(f64, usize, Option<u32>)> = None;
        for cand in candidates {
            let Some(onto) = self.onto(i, driver, cand, forced.is_none(), v0, safe_decel) else {
                continue;
            };
            if let Some(fc) = forced {
                if onto.follower != Some(fc.ahead_of) {
                    continue;
                }
                return Some(RouteChange {
                    to: cand,
                    follower: onto.follower,
                    forced: true,
                });
            }
            let Some(lc) = lc else { continue };
            let gain = onto.accel - a_here - lc.politeness * onto.follower_loss + urge;
            if gain > lc.threshold && best.is_none_or(|(g, ..)| gain > g) {
                best = Some((gain, cand, onto.follower));
            }
        }
        best.map(|(_, to, follower)| RouteChange {
            to,
            follower,
            forced: false,
        })
    }

    /// Whether driver `i` may start a lane change this step: fast enough, not nudging or
    /// changing already, on its turn (MOBIL is asked every fifth step; a scripted change every
    /// step), past the cool-down, and not about to enter a junction.
    fn may_change_now(&self, i: usize, driver: &Driver, forced: bool) -> bool {
        let me = &self.vehicles[i];
        if me.v < 2.0 || driver.nudge.is_some() || (me.offset - driver.base_offset).abs() > 0.3 {
            return false;
        }
        if !forced && !(self.steps + me.id as usize).is_multiple_of(5) {
            return false;
        }
        if driver
            .last_change
            .is_some_and(|l| self.steps < l + LANE_CHANGE_COOLDOWN)
        {
            return false;
        }
        !self.in_junction_soon(&me.junction_spans, me.s)
    }

    /// Whether arc length `s` is within 40 m before (or inside) a junction span of `spans`;
    /// lane drops' merges do not count.
    fn in_junction_soon(&self, spans: &[(f64, f64, u32)], s: f64) -> bool {
        spans
            .iter()
            .any(|&(a, b, lane)| !self.merges.iter().any(|m| m.0 == lane || m.1 == lane) && s > a - 40.0 && s < b)
    }

    /// The urge (m/s² of gain) to leave route `route` at arc length `s`: none unless its lane
    /// ends within 250 m, then the stronger the closer the end.
    fn lane_end_urge(&self, route: usize, s: f64) -> f64 {
        self.routes.get(route).and_then(|r| r.lane_end).map_or(0.0, |end| {
            let d = end - s;
            if d < 250.0 {
                0.6 + 4.0 * (1.0 - d.max(0.0) / 250.0)
            } else {
                0.0
            }
        })
    }

    /// Changing driver `i` onto route `cand` (wanting speed `v0`), if it is beside, not ending
    /// or entering a junction soon, and its gaps are safe: neither `i` nor its new follower
    /// would have to brake harder than `safe_decel`. `strict` (MOBIL rather than a scripted
    /// cut-in) asks for longer gaps.
    fn onto(&self, i: usize, driver: &Driver, cand: usize, strict: bool, v0: f64, safe_decel: f64) -> Option<Onto> {
        let me = &self.vehicles[i];
        let rp = self.routes.get(cand)?;
        let (st, lat) = rp.path.project([me.pose.x, me.pose.y]);
        let dh = wrap_angle(me.pose.heading - rp.path.pose_at(st).heading);
        if !(2.0..=5.5).contains(&lat.abs()) || dh.abs() > 0.3 {
            return None;
        }
        if rp.lane_end.is_some_and(|e| st > e - 80.0) || self.in_junction_soon(&rp.spans, st) {
            return None;
        }
        let (ahead, behind) = self.neighbours_on(i, cand, &rp.path, st, rp.lane_width);
        if let Some(a) = ahead {
            if a.gap < if strict { 2.0 + 0.4 * me.v } else { 1.5 + 0.2 * me.v } {
                return None;
            }
        }
        let there = ahead.map(|a| vec![(a.gap, a.v)]).unwrap_or_default();
        let accel = driver.idm.accel(me.v, v0, &there);
        // Not into a gap it would have to brake hard in itself.
        if accel < -safe_decel {
            return None;
        }
        let Some(b) = behind else {
            return Some(Onto {
                accel,
                follower: None,
                follower_loss: 0.0,
            });
        };
        let f = &self.vehicles[b.index];
        let min_gap = if strict { 2.5 + 0.4 * f.v } else { 1.5 + 0.2 * f.v };
        if b.gap < min_gap {
            return None;
        }
        let (f_idm, fv0) = (f.idm(), f.desired_speed());
        let f_new = f_idm.accel(f.v, fv0, &[(b.gap, me.v)]);
        if f_new < -safe_decel {
            return None;
        }
        let f_old = match self.leader_of(b.index) {
            Some(l) => f_idm.accel(f.v, fv0, &[(l.gap, l.v)]),
            None => f_idm.accel(f.v, fv0, &[]),
        };
        Some(Onto {
            accel,
            follower: Some(f.id),
            follower_loss: f_old - f_new,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{quads_overlap, Path};
    use crate::scene::AgentClass;
    use crate::world::traffic::{Event, ForcedChange, Idm, LaneChange, RoutePath, Vehicle};

    /// Two parallel lanes along +x (route 0 at y = 0, route 1 at y = 3.5), 3.5 m wide.
    fn two_lanes() -> Vec<RoutePath> {
        [0.0, 3.5]
            .iter()
            .map(|&y| RoutePath {
                path: Path::new(&[[-100.0, y], [1000.0, y]]),
                limits: vec![15.0; 2],
                spans: vec![],
                crosswalks: vec![],
                lane_end: None,
                lane_width: 3.5,
            })
            .collect()
    }

    fn min_distance_gap(a: &Vehicle, b: &Vehicle) -> bool {
        quads_overlap(&a.corners(), &b.corners())
    }

    #[test]
    fn mobil_overtakes_a_slow_leader_smoothly() {
        let routes = two_lanes();
        let slow = Vehicle::on_route(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            0,
            &routes[0],
            60.0,
            0.0,
            5.0,
            Idm {
                speed_factor: 0.33,
                ..Idm::default()
            },
        );
        let mut fast = Vehicle::on_route(
            2,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            0,
            &routes[0],
            10.0,
            0.0,
            12.0,
            Idm::default(),
        );
        fast.driver_mut().expect("a car drives").lane_change = Some(LaneChange::default());
        let mut sim = Simulation::with_world(vec![slow, fast], routes, vec![vec![1], vec![0]], vec![], vec![]);
        let mut max_lat_acc: f64 = 0.0;
        for _ in 0..200 {
            sim.step();
            assert!(!min_distance_gap(&sim.vehicles[0], &sim.vehicles[1]), "collision");
            let f = &sim.vehicles[1];
            max_lat_acc = max_lat_acc.max((f.v * f.yaw_rate).abs());
        }
        let f = &sim.vehicles[1];
        assert_eq!(f.route, Some(1), "never changed lanes");
        assert!(matches!(sim.events[0], Event::LaneChange { from: 0, to: 1, .. }));
        assert!((f.pose.y - 3.5).abs() < 0.2, "ends at y = {}", f.pose.y);
        assert!(f.s > sim.vehicles[0].s + 10.0, "did not pass the slow car");
        assert!(max_lat_acc < 1.5, "lateral acceleration {max_lat_acc} m/s²");
        // The heading never swings more than a lane change needs.
        assert!(f.pose.heading.abs() < 0.2);
    }

    #[test]
    fn a_scripted_cut_in_takes_a_safe_gap_and_the_follower_brakes_without_collision() {
        let routes = two_lanes();
        // The follower (id 0) in lane 0; the cutter beside it in lane 1, slightly ahead, slower.
        let mut follower = Vehicle::on_route(
            0,
            AgentClass::Vehicle,
            (4.9, 2.3, 1.8),
            0,
            &routes[0],
            0.0,
            0.0,
            12.0,
            Idm {
                speed_factor: 0.8,
                ..Idm::default()
            },
        );
        follower.is_ego = true;
        let mut cutter = Vehicle::on_route(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            1,
            &routes[1],
            20.0,
            0.0,
            13.0,
            Idm {
                speed_factor: 0.7,
                ..Idm::default()
            },
        );
        cutter.driver_mut().expect("a car drives").forced_change = Some(ForcedChange {
            target: 0,
            from_step: 5,
            until_step: 80,
            ahead_of: 0,
            safe_decel: 3.0,
        });
        let mut sim = Simulation::with_world(vec![follower, cutter], routes, vec![vec![1], vec![0]], vec![], vec![]);
        let mut min_accel: f64 = 0.0;
        let mut changed_at = None;
        for _ in 0..120 {
            sim.step();
            let (f, c) = (&sim.vehicles[0], &sim.vehicles[1]);
            assert!(!min_distance_gap(f, c), "collision at step {}", sim.steps);
            if changed_at.is_none() && c.route == Some(0) {
                changed_at = Some(sim.steps);
                let gap = c.s - c.rear - (f.s + f.front);
                assert!(gap > 5.0, "cut in with a gap of {gap} m");
            }
            if changed_at.is_some() {
                min_accel = min_accel.min(sim.vehicles[0].a);
            }
        }
        changed_at.expect("the cut-in happened");
        assert!(sim.events.iter().any(|e| matches!(
            e,
            Event::LaneChange {
                follower: Some(0),
                forced: true,
                ..
            }
        )));
        assert!(
            min_accel < -0.5,
            "the follower did not brake for the cut-in ({min_accel})"
        );
        assert!(sim.vehicles[1].s > sim.vehicles[0].s, "the cutter ended behind");
    }
}
