//! Pedestrians at zebra crossings and the drivers who meet them: a driver stops for a pedestrian
//! on the crossing, or about to step onto it, while it can stop comfortably; a pedestrian waits
//! at the kerb for a vehicle that cannot.

use super::simulation::Simulation;
use super::vehicle::{Behaviour, Driver};
use crate::geometry::{box_corners, quads_overlap};
use crate::scene::SCENE_DT;
use tisa_core::se2::wrap_angle;
use tisa_core::Pose2;

/// Decelerations (m/s²) under which a vehicle stops for a pedestrian, and above which a
/// pedestrian waits at the kerb for a vehicle.
const PED_YIELD_DECEL: f64 = 3.0;
const PED_WAIT_DECEL: f64 = 2.5;

impl Simulation {
    /// Distance to a stop before a zebra crossing where a pedestrian is on it, or about to
    /// step onto it, and still has to pass driver `i`'s corridor.
    pub(super) fn crosswalk_gap(&self, i: usize, driver: &Driver) -> Option<f64> {
        let me = &self.vehicles[i];
        if !driver.yields_to_pedestrians || me.crosswalks.is_empty() {
            return None;
        }
        let mut best: Option<f64> = None;
        for &(s0, s1, crossing) in &me.crosswalks {
            let d = s0 - me.s - me.front;
            if !(-0.5..=60.0).contains(&d) {
                continue;
            }
            // Cannot stop comfortably any more: go on, as pedestrians wait for such vehicles,
            // except for one who does not.
            let too_late = me.v > 1.0 && d - 1.0 < me.v * me.v / (2.0 * PED_YIELD_DECEL);
            let corridor = 0.5 * me.width + 1.0;
            for (j, o) in self.vehicles.iter().enumerate() {
                let Some(w) = o.walker() else { continue };
                if (too_late && w.heeds_vehicles) || !self.perceives(i, j) {
                    continue;
                }
                if w.crossing != Some(crossing) || o.s >= w.kerbs.1 {
                    continue;
                }
                let on_road = w.on_road(o.s);
                if !on_road && (w.kerbs.0 - o.s > 2.0 || self.steps < w.start_step) {
                    continue; // not (yet) about to cross
                }
                let c = o.center();
                let (sp, latp) = me.path.project_window([c.x, c.y], s0 - 10.0, s1 + 10.0);
                let dir = wrap_angle(c.heading - me.path.pose_at(sp).heading).sin();
                let lat_rel = latp - me.offset;
                let cleared = (dir > 0.0 && lat_rel > corridor) || (dir < 0.0 && lat_rel < -corridor);
                if cleared {
                    continue;
                }
                if lat_rel.abs() > corridor {
                    // Still to come: do I get past before it reaches my corridor?
                    let t_arrive = (lat_rel.abs() - corridor) / w.speed.max(0.5);
                    let t_clear = (s1 - me.s + me.rear + 1.0) / me.v.max(2.0);
                    if t_clear + 1.0 < t_arrive {
                        continue;
                    }
                }
                let gap = d - 1.0;
                if best.is_none_or(|g| gap < g) {
                    best = Some(gap);
                }
            }
        }
        best
    }

    /// Whether pedestrian `i` at the kerb should let a vehicle pass first: one that is on the
    /// crossing, or coming and unable to stop comfortably before it.
    fn walker_waits(&self, i: usize) -> bool {
        let me = &self.vehicles[i];
        let Some(w) = me.walker() else { return false };
        let Some(crossing) = w.crossing else { return false };
        self.vehicles.iter().any(|o| {
            o.crosswalks.iter().any(|&(s0, s1, c)| {
                if c != crossing || !matches!(o.behaviour, Behaviour::Drives(_) | Behaviour::Replays(_)) {
                    return false;
                }
                let d = s0 - o.s - o.front;
                if o.s - o.rear > s1 {
                    return false; // passed
                }
                if d <= 0.0 {
                    return true; // on it
                }
                o.v > 0.5 && d < o.v * o.v / (2.0 * PED_WAIT_DECEL) + 2.0 && d / o.v < 8.0
            })
        })
    }

    /// A pedestrian's speed for the next step.
    pub(super) fn walker_speed(&self, i: usize) -> (f64, bool) {
        let me = &self.vehicles[i];
        let Some(w) = me.walker() else { return (0.0, false) };
        if self.steps < w.start_step {
            return (0.0, false);
        }
        let mut want = w.speed;
        let mut waiting = false;
        let end = w.path.length();
        if me.s >= end - 0.2 {
            want = 0.0;
        }
        let to_kerb = w.kerbs.0 - me.s;
        if w.crossing.is_some() && to_kerb > -0.05 && to_kerb < 0.6 + me.v * SCENE_DT {
            waiting = w.heeds_vehicles && self.walker_waits(i);
            if waiting {
                want = 0.0;
            }
        }
        // Do not walk into a vehicle.
        let ahead = me.pose.compose(&Pose2::new(0.8, 0.0, 0.0));
        let mine = box_corners(&ahead, me.length + 0.6, me.width);
        if self
            .vehicles
            .iter()
            .enumerate()
            .any(|(k, o)| k != i && !o.is_walker() && quads_overlap(&mine, &o.corners()))
        {
            want = 0.0;
        }
        let dv = (want - me.v).clamp(-2.0 * SCENE_DT, 1.0 * SCENE_DT);
        let mut v = (me.v + dv).max(0.0);
        if waiting {
            // Stop at the kerb, not on the road.
            v = v.min((to_kerb - 0.05).max(0.0) / SCENE_DT);
        }
        (v, waiting)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Path;
    use crate::world::traffic::test_car::car;
    use crate::world::traffic::{Event, Vehicle, Walker};

    fn crossing_walker(start_s: f64) -> Vehicle {
        // Walks from y = −7 to y = +7 over x = 40; the road is y ∈ [−4.5, 4.5].
        let walker = Walker {
            path: Path::new(&[[40.0, -7.0], [40.0, 7.0]]),
            kerbs: (2.5, 11.5),
            crossing: Some(0),
            speed: 1.3,
            start_step: 0,
            waiting: false,
            heeds_vehicles: true,
        };
        Vehicle::walking(9, (0.6, 0.6, 1.7), walker, start_s)
    }

    #[test]
    fn a_vehicle_stops_for_a_pedestrian_on_the_crossing_and_then_goes() {
        let mut c = car(1, 0.0, 10.0, 1.0);
        c.driver_mut().expect("a car drives").yields_to_pedestrians = true;
        c.crosswalks = vec![(38.0, 42.0, 0)];
        let mut sim = Simulation::new(vec![c, crossing_walker(0.5)]);
        let mut slowest = f64::INFINITY;
        for _ in 0..250 {
            sim.step();
            let (v, p) = (&sim.vehicles[0], &sim.vehicles[1]);
            assert!(!quads_overlap(&v.corners(), &p.corners()), "hit the pedestrian");
            // While the pedestrian is in front of it, the car stays off the crossing.
            if p.pose.y.abs() < 2.0 {
                assert!(v.s + v.front < 38.0, "on the crossing with the pedestrian in front");
                slowest = slowest.min(v.v);
            }
        }
        assert!(
            slowest < 0.5,
            "did not stop or creep for the pedestrian ({slowest} m/s)"
        );
        assert!(sim.vehicles[0].s > 60.0, "never went on");
        assert!(sim
            .events
            .iter()
            .any(|e| matches!(e, Event::YieldPedestrian { id: 1, .. })));
    }

    #[test]
    fn a_pedestrian_waits_for_a_vehicle_that_cannot_stop() {
        let mut c = car(1, 20.0, 14.0, 1.0);
        c.driver_mut().expect("a car drives").yields_to_pedestrians = true;
        c.crosswalks = vec![(38.0, 42.0, 0)];
        // At the kerb as the car is 14 m away at 14 m/s.
        let mut sim = Simulation::new(vec![c, crossing_walker(2.3)]);
        let mut waited = false;
        for _ in 0..60 {
            sim.step();
            let (v, p) = (&sim.vehicles[0], &sim.vehicles[1]);
            assert!(!quads_overlap(&v.corners(), &p.corners()), "collision");
            waited |= p.walker().is_some_and(|w| w.waiting);
        }
        assert!(waited, "the pedestrian never waited");
        assert!(
            sim.vehicles[0].a > -3.0 || sim.vehicles[0].v > 10.0,
            "the car braked hard anyway"
        );
        assert!(
            sim.vehicles[1].walker().expect("walks").on_road(sim.vehicles[1].s),
            "never crossed"
        );
    }
}
