//! Nudging: a lateral move around standing obstacles and slow cyclists that intrude into the
//! lane, kept on the drivable area and, where it reaches into the next lane, made only while
//! that lane stays free.

use super::simulation::Simulation;
use super::vehicle::Nudge;
use crate::geometry::{box_corners, dist, point_in_polygon, quads_overlap};
use crate::scene::AgentClass;
use tisa_core::Pose2;

/// How far into the neighbouring lane a nudge may reach (m).
const MAX_ENCROACH: f64 = 1.3;

impl Simulation {
    /// The nudge `i` should be making now: `Some(Some(n))` to start or extend one,
    /// `Some(None)` to end it, `None` to leave things as they are; and the obstacles it could
    /// pass but not yet (traffic beside), which it waits further back from.
    pub(super) fn plan_nudge(&self, i: usize) -> (Option<Option<Nudge>>, Vec<usize>) {
        let me = &self.vehicles[i];
        let Some(clearance) = me.nudge_clearance else {
            return (None, vec![]);
        };
        let hw = 0.5 * me.width;
        // End a nudge once every obstacle in it is behind.
        let mut ending = false;
        if let Some(n) = &me.nudge {
            let passed = n.ids.iter().all(|&j| {
                let (sj, _, half_along, _, _) = Self::project_other(&me.path, me.s, &self.vehicles[j], 30.0);
                sj + half_along + 1.0 < me.s - me.rear
            });
            ending = passed;
        } else if (me.offset - me.base_offset).abs() > 0.5 {
            return (None, vec![]); // in the middle of a lane change
        }
        let v0 = me.desired_speed();
        let look = (12.0 + 3.5 * me.v).min(70.0);
        let mut found: Vec<(usize, f64, f64, f64)> = vec![]; // (index, s, half along, required offset)
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || o.is_walker() || !self.perceives(i, j) {
                continue;
            }
            let slow_cyclist = o.class == AgentClass::Cyclist && o.v < 0.7 * v0 && me.class != AgentClass::Cyclist;
            let standing = o.is_static;
            if !standing && !slow_cyclist {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > look + 15.0 {
                continue;
            }
            let (sj, lat, half_along, half_across, dh) = Self::project_other(&me.path, me.s, o, 2.0);
            if sj - half_along < me.s - me.rear || sj - me.s > look || (slow_cyclist && dh.abs() > 0.5) {
                continue;
            }
            let lat_rel = lat - me.base_offset;
            if lat_rel.abs() > hw + half_across + 0.2 {
                continue; // not in the way
            }
            let clear = if standing { clearance } else { clearance + 0.5 };
            let req = if lat_rel < 0.0 {
                lat_rel + half_across + clear + hw
            } else {
                lat_rel - half_across - clear - hw
            };
            found.push((j, sj, half_along, req));
        }
        if let Some(n) = &me.nudge {
            if found.is_empty() || found.iter().all(|f| n.ids.contains(&f.0)) {
                return (ending.then_some(None), vec![]);
            }
        }
        if found.is_empty() {
            return (None, vec![]);
        }
        let side = found[0].3.signum();
        if found.iter().any(|f| f.3.signum() != side) {
            return (None, vec![]); // obstacles on both sides: stay behind
        }
        let mut req = found
            .iter()
            .map(|f| f.3)
            .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a });
        if let Some(n) = &me.nudge {
            if n.target.signum() == side && n.target.abs() > req.abs() {
                req = n.target;
            }
        }
        let in_lane = (0.5 * me.lane_width - hw - 0.1).max(0.0);
        let ids: Vec<usize> = found.iter().map(|f| f.0).collect();
        if req.abs() > in_lane + MAX_ENCROACH {
            return (None, vec![]);
        }
        // The footprint beside each obstacle must stay on the drivable area.
        let lat = me.base_offset + req;
        if !self.drivable.is_empty() {
            for &(_, sj, half_along, _) in &found {
                for ds in [-half_along, 0.0, half_along] {
                    let p = me.path.pose_at(sj + ds).compose(&Pose2::new(0.0, lat, 0.0));
                    let corners = box_corners(&p, me.length, me.width);
                    if !corners
                        .iter()
                        .all(|c| self.drivable.iter().any(|d| point_in_polygon(*c, d)))
                    {
                        return (None, vec![]);
                    }
                }
            }
        }
        // Reaching into the next lane: it must stay free while passing.
        if req.abs() > in_lane {
            let slowest = found.iter().map(|f| self.vehicles[f.0].v).fold(0.0, f64::max);
            let v_pass = me.v.max(4.0).min(v0.max(4.0)).max(slowest + 2.0);
            let end = found
                .iter()
                .map(|f| (f.1 + f.2 + me.rear + 3.0 - me.s) / (v_pass - self.vehicles[f.0].v).max(0.5))
                .fold(0.0, f64::max)
                + 1.5;
            if end > 10.0 {
                return (None, vec![]);
            }
            let mut t = 0.0;
            while t <= end {
                let p = me
                    .path
                    .pose_at(me.s + v_pass * t)
                    .compose(&Pose2::new(me.center_offset, lat, 0.0));
                let mine = box_corners(&p, me.length + 2.0, me.width + 0.8);
                for (k, o) in self.vehicles.iter().enumerate() {
                    if k == i || ids.contains(&k) || o.is_static {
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
                        let waiting = ids.iter().copied().filter(|&k| self.vehicles[k].is_static).collect();
                        return (None, waiting);
                    }
                }
                t += 0.5;
            }
        }
        let mut all = ids;
        if let Some(n) = &me.nudge {
            for id in &n.ids {
                if !all.contains(id) {
                    all.push(*id);
                }
            }
        }
        (Some(Some(Nudge { target: req, ids: all })), vec![])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::traffic::test_car::car;

    #[test]
    fn nudges_past_an_intruding_parked_car_when_the_next_lane_is_free() {
        // Lane 0 along y = 0 (3.5 m wide); drivable y ∈ [−4.5, 5.25] (parking strip on the right).
        let mut parked = car(1, 50.0, 0.0, 1.0);
        parked.is_static = true;
        parked.pose = Pose2::new(50.0, -2.0, 0.0); // its left side 1.05 m into the lane
        let mut me = car(2, 0.0, 10.0, 1.0);
        me.width = 2.3;
        me.nudge_clearance = Some(0.5);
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
