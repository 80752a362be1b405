//! Nudging: a lateral move around standing obstacles and slow cyclists that intrude into the
//! lane, kept on the drivable area and, where it reaches into the next lane, made only while
//! that lane stays free.

use super::decision::NudgeChange;
use super::simulation::Simulation;
use super::vehicle::{Driver, Nudge, Vehicle};
use crate::geometry::{box_corners, dist, point_in_polygon, quads_overlap};
use crate::scene::AgentClass;
use tisa_core::Pose2;

/// How far into the neighbouring lane a nudge may reach (m).
const MAX_ENCROACH: f64 = 1.3;

impl Simulation {
    /// The nudge driver `i` should be making now, and the obstacles it could pass but not yet
    /// (traffic beside), which it waits further back from.
    pub(super) fn plan_nudge(&self, i: usize, driver: &Driver) -> (NudgeChange, Vec<usize>) {
        let me = &self.vehicles[i];
        let Some(clearance) = driver.nudge_clearance else {
            return (NudgeChange::Keep, vec![]);
        };
        // End a nudge once every obstacle in it is behind.
        let mut ending = false;
        if let Some(n) = &driver.nudge {
            let passed = n.ids.iter().all(|&j| {
                let p = Self::project_other(&me.path, me.s, &self.vehicles[j], 30.0);
                p.s + p.half_along + 1.0 < me.s - me.rear
            });
            ending = passed;
        } else if (me.offset - driver.base_offset).abs() > 0.5 {
            return (NudgeChange::Keep, vec![]); // in the middle of a lane change
        }
        let found = self.obstacles_in_the_way(i, driver.base_offset, clearance);
        if let Some(n) = &driver.nudge {
            if found.is_empty() || found.iter().all(|f| n.ids.contains(&f.index)) {
                let change = if ending { NudgeChange::End } else { NudgeChange::Keep };
                return (change, vec![]);
            }
        }
        if found.is_empty() {
            return (NudgeChange::Keep, vec![]);
        }
        let side = found[0].offset.signum();
        if found.iter().any(|f| f.offset.signum() != side) {
            return (NudgeChange::Keep, vec![]); // obstacles on both sides: stay behind
        }
        let mut req = found
            .iter()
            .map(|f| f.offset)
            .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a });
        if let Some(n) = &driver.nudge {
            if n.target.signum() == side && n.target.abs() > req.abs() {
                req = n.target;
            }
        }
        let in_lane = (0.5 * me.lane_width - 0.5 * me.width - 0.1).max(0.0);
        let ids: Vec<usize> = found.iter().map(|f| f.index).collect();
        if req.abs() > in_lane + MAX_ENCROACH {
            return (NudgeChange::Keep, vec![]);
        }
        let lat = driver.base_offset + req;
        if !self.footprint_stays_drivable(me, &found, lat) {
            return (NudgeChange::Keep, vec![]);
        }
        if req.abs() > in_lane {
            match self.next_lane_while_passing(i, &found, lat) {
                NextLane::Free => {}
                NextLane::TooLong => return (NudgeChange::Keep, vec![]),
                NextLane::Taken => {
                    let waiting = ids.iter().copied().filter(|&k| self.vehicles[k].is_static()).collect();
                    return (NudgeChange::Keep, waiting);
                }
            }
        }
        let mut all = ids;
        if let Some(n) = &driver.nudge {
            for id in &n.ids {
                if !all.contains(id) {
                    all.push(*id);
                }
            }
        }
        (NudgeChange::Set(Nudge { target: req, ids: all }), vec![])
    }

    /// The standing obstacles and slow cyclists ahead that intrude into `i`'s lane (centred at
    /// `base_offset`), each with the lateral offset that passes it with `clearance`.
    fn obstacles_in_the_way(&self, i: usize, base_offset: f64, clearance: f64) -> Vec<InTheWay> {
        let me = &self.vehicles[i];
        let hw = 0.5 * me.width;
        let v0 = me.desired_speed();
        let look = (12.0 + 3.5 * me.v).min(70.0);
        let mut found = vec![];
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || o.is_walker() || !self.perceives(i, j) {
                continue;
            }
            let slow_cyclist = o.class == AgentClass::Cyclist && o.v < 0.7 * v0 && me.class != AgentClass::Cyclist;
            let standing = o.is_static();
            if !standing && !slow_cyclist {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > look + 15.0 {
                continue;
            }
            let on = Self::project_other(&me.path, me.s, o, 2.0);
            if on.s - on.half_along < me.s - me.rear || on.s - me.s > look || (slow_cyclist && on.heading.abs() > 0.5) {
                continue;
            }
            let lat_rel = on.lateral - base_offset;
            if lat_rel.abs() > hw + on.half_across + 0.2 {
                continue; // not in the way
            }
            let clear = if standing { clearance } else { clearance + 0.5 };
            let offset = if lat_rel < 0.0 {
                lat_rel + on.half_across + clear + hw
            } else {
                lat_rel - on.half_across - clear - hw
            };
            found.push(InTheWay {
                index: j,
                s: on.s,
                half_along: on.half_along,
                offset,
            });
        }
        found
    }

    /// Whether `me`'s footprint at lateral offset `lat` beside each obstacle stays on the
    /// drivable area (always, when the simulation has none).
    fn footprint_stays_drivable(&self, me: &Vehicle, found: &[InTheWay], lat: f64) -> bool {
        if self.drivable.is_empty() {
            return true;
        }
        found.iter().all(|f| {
            [-f.half_along, 0.0, f.half_along].iter().all(|ds| {
                let p = me.path.pose_at(f.s + ds).compose(&Pose2::new(0.0, lat, 0.0));
                box_corners(&p, me.length, me.width)
                    .iter()
                    .all(|c| self.drivable.iter().any(|d| point_in_polygon(*c, d)))
            })
        })
    }

    /// Whether the next lane, which a nudge at lateral offset `lat` reaches into, stays free of
    /// moving traffic (forecast at constant velocity) until `i` has passed the obstacles.
    fn next_lane_while_passing(&self, i: usize, found: &[InTheWay], lat: f64) -> NextLane {
        let me = &self.vehicles[i];
        let v0 = me.desired_speed();
        let slowest = found.iter().map(|f| self.vehicles[f.index].v).fold(0.0, f64::max);
        let v_pass = me.v.max(4.0).min(v0.max(4.0)).max(slowest + 2.0);
        let end = found
            .iter()
            .map(|f| (f.s + f.half_along + me.rear + 3.0 - me.s) / (v_pass - self.vehicles[f.index].v).max(0.5))
            .fold(0.0, f64::max)
            + 1.5;
        if end > 10.0 {
            return NextLane::TooLong;
        }
        let mut t = 0.0;
        while t <= end {
            let p = me
                .path
                .pose_at(me.s + v_pass * t)
                .compose(&Pose2::new(me.center_offset, lat, 0.0));
            let mine = box_corners(&p, me.length + 2.0, me.width + 0.8);
            for (k, o) in self.vehicles.iter().enumerate() {
                if k == i || found.iter().any(|f| f.index == k) || o.is_static() {
                    continue;
                }
                let c = o.center();
                if dist([c.x, c.y], [p.x, p.y]) > 40.0 + o.v * t {
                    continue;
                }
                let q = Pose2::new(
                    c.x + o.v * c.heading.cos() * t,
                    c.y + o.v * c.heading.sin() * t,
                    c.heading,
                );
                if quads_overlap(&mine, &box_corners(&q, o.length + 1.0, o.width + 0.4)) {
                    return NextLane::Taken;
                }
            }
            t += 0.5;
        }
        NextLane::Free
    }
}

/// An obstacle a nudge passes.
struct InTheWay {
    /// Its index in the simulation's vehicles.
    index: usize,
    /// Arc length of its box centre along the nudging vehicle's path, and its half extent along.
    s: f64,
    half_along: f64,
    /// The lateral offset (m, left positive, from the base offset) that passes it.
    offset: f64,
}

/// The next lane while a nudge reaching into it passes.
enum NextLane {
    Free,
    /// Passing would take over 10 s: not attempted.
    TooLong,
    /// Traffic would be beside: wait further back.
    Taken,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::traffic::test_car::car;
    use crate::world::traffic::vehicle::Behaviour;

    #[test]
    fn nudges_past_an_intruding_parked_car_when_the_next_lane_is_free() {
        // Lane 0 along y = 0 (3.5 m wide); drivable y ∈ [−4.5, 5.25] (parking strip on the right).
        let mut parked = car(1, 50.0, 0.0, 1.0);
        parked.behaviour = Behaviour::Stands;
        parked.pose = Pose2::new(50.0, -2.0, 0.0); // its left side 1.05 m into the lane
        let mut me = car(2, 0.0, 10.0, 1.0);
        me.width = 2.3;
        me.driver_mut().expect("a car drives").nudge_clearance = Some(0.5);
        let mut sim = Simulation::new(vec![parked, me]);
        sim.drivable = vec![vec![[-100.0, -4.5], [1000.0, -4.5], [1000.0, 5.25], [-100.0, 5.25]]];
        let mut max_y: f64 = 0.0;
        for _ in 0..150 {
            sim.step();
            let v = &sim.vehicles[1];
            assert!(
                !quads_overlap(&v.corners(), &sim.vehicles[0].corners()),
                "hit the parked car"
            );
            max_y = max_y.max(v.pose.y);
        }
        let v = &sim.vehicles[1];
        assert!(
            v.s > 80.0 && v.v > 5.0,
            "stuck behind the parked car: s {} v {}",
            v.s,
            v.v
        );
        assert!(max_y > 0.5 && max_y < 1.9, "lateral offset {max_y}");
        assert!(
            v.pose.y.abs() < 0.2,
            "did not come back to the lane centre: {}",
            v.pose.y
        );
    }
}
