//! The two commands a driving vehicle integrates each step: the acceleration (the IDM behind its
//! leader, stop lines, a scripted hard stop; jerk-limited unless braking hard) and the yaw rate
//! (pure pursuit of the path at the lateral offset it is moving to).

use super::driver::{stop_accel, MAX_BRAKE};
use super::perception::Neighbour;
use super::simulation::Simulation;
use super::vehicle::Driver;
use crate::scene::SCENE_DT;
use tisa_core::Pose2;

/// Jerk limits of the acceleration command (m/s³): gentle unless braking hard is needed.
const JERK_UP: f64 = 2.0;
const JERK_DOWN: f64 = 3.0;
/// Steering limits: the yaw rate (rad/s) and how fast it changes (rad/s²).
const MAX_YAW_RATE: f64 = 0.9;
const MAX_YAW_ACCEL: f64 = 1.2;

impl Simulation {
    /// Driver `i`'s acceleration behind `leader`, stopping before `crosswalk` if it must.
    pub(super) fn accel(&self, i: usize, driver: &Driver, leader: Option<Neighbour>, crosswalk: Option<f64>) -> f64 {
        let me = &self.vehicles[i];
        if let Some(b) = driver.brake.filter(|b| self.steps >= b.from_step) {
            return if me.v > 0.0 { -b.decel } else { 0.0 };
        }
        let p = driver.idm;
        let v0 = me.desired_speed().max(0.0);
        let obstacles: Vec<(f64, f64)> = leader.map(|l| (l.gap, l.v)).into_iter().collect();
        let mut target = p.accel(me.v, v0, &obstacles).clamp(-MAX_BRAKE, p.max_accel);
        // Stop lines (yielding at a conflict or a crossing): a near-constant deceleration to
        // the line once it needs a fair share of the comfortable one, and creeping up to it.
        for gap in [self.yield_gap(i), crosswalk].into_iter().flatten() {
            target = target.min(stop_accel(me.v, gap, p.comfort_decel));
        }
        // Jerk-limited, except when hard braking is needed.
        let lo = if target < -3.0 {
            -MAX_BRAKE
        } else {
            me.a - JERK_DOWN * SCENE_DT
        };
        target.clamp(lo, me.a + JERK_UP * SCENE_DT)
    }

    /// Driver `i`'s yaw rate: pure pursuit of its path at the offset it is moving to.
    pub(super) fn yaw_rate(&self, i: usize, driver: &Driver) -> f64 {
        let me = &self.vehicles[i];
        let look = (3.0 + 0.6 * me.v).clamp(4.0, 15.0);
        // The offset the lateral dynamics will have reached by the look-ahead point.
        let t_look = look / me.v.max(1.0);
        let target_off = driver.offset_target();
        let mut off = me.offset + driver.offset_rate * t_look;
        if (target_off - me.offset) * (target_off - off) < 0.0 {
            off = target_off;
        }
        let target = me.path.pose_at(me.s + look).compose(&Pose2::new(0.0, off, 0.0));
        let local = me.pose.relative(&target);
        let alpha = local.y.atan2(local.x);
        let curvature = 2.0 * alpha.sin() / look;
        let w = (me.v * curvature).clamp(-MAX_YAW_RATE, MAX_YAW_RATE);
        let dw = MAX_YAW_ACCEL * SCENE_DT;
        w.clamp(me.yaw_rate - dw, me.yaw_rate + dw)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::traffic::test_car::car;
    use crate::world::traffic::vehicle::Behaviour;

    #[test]
    fn follower_keeps_a_gap_behind_a_slow_leader() {
        let mut sim = Simulation::new(vec![car(1, 40.0, 5.0, 0.33), car(2, 0.0, 15.0, 1.0)]);
        for _ in 0..300 {
            sim.step();
        }
        let (l, f) = (&sim.vehicles[0], &sim.vehicles[1]);
        let gap = l.s - f.s - 4.5;
        assert!(gap > 3.0 && gap < 20.0, "gap {gap}");
        assert!((f.v - l.v).abs() < 0.5, "speeds {} {}", f.v, l.v);
    }

    #[test]
    fn stops_behind_a_standing_car() {
        let mut standing = car(1, 60.0, 0.0, 1.0);
        standing.behaviour = Behaviour::Stands;
        let mut sim = Simulation::new(vec![standing, car(2, 0.0, 12.0, 1.0)]);
        for _ in 0..200 {
            sim.step();
        }
        let f = &sim.vehicles[1];
        assert!(
            f.v < 0.1 && f.s < 60.0 - 4.5 && f.s > 60.0 - 4.5 - 6.0,
            "s {} v {}",
            f.s,
            f.v
        );
    }
}
