//! Trajectories with timestamps, the planning horizon, and resampling.

use crate::kinematics::{Action, EgoState};
use crate::se2::{wrap_angle, Pose2};
use serde::{Deserialize, Serialize};

/// The planning horizon: `steps` of `dt` seconds (NAVSIM: 8 × 0.5 s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
pub struct Horizon {
    /// Poses planned.
    pub steps: usize,
    /// Seconds between them (the first at t + dt).
    pub dt: f64,
}

impl Default for Horizon {
    fn default() -> Self {
        Self { steps: 8, dt: 0.5 }
    }
}

impl Horizon {
    pub fn duration(&self) -> f64 {
        self.steps as f64 * self.dt
    }
}

/// A trajectory in the frame of t: poses with their speeds at the given times (seconds after t).
/// `actions[k]`, where present, is what moved the vehicle from state k to state k+1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Trajectory {
    pub timestamps: Vec<f64>,
    pub poses: Vec<Pose2>,
    pub speeds: Vec<f64>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub actions: Vec<Action>,
}

impl Trajectory {
    /// A trajectory from the initial state and the states after each step of `dt`.
    pub fn from_states(initial: &EgoState, states: &[EgoState], dt: f64, actions: Vec<Action>) -> Self {
        let all = std::iter::once(initial).chain(states.iter());
        let mut t = Trajectory {
            actions,
            ..Default::default()
        };
        for (k, s) in all.enumerate() {
            t.timestamps.push(k as f64 * dt);
            t.poses.push(s.pose());
            t.speeds.push(s.v);
        }
        t
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Checks that the parts have equal lengths, times increase and values are finite.
    pub fn validate(&self) -> Result<(), String> {
        if self.poses.len() != self.timestamps.len() || self.speeds.len() != self.poses.len() {
            return Err("timestamps, poses and speeds must have the same length".into());
        }
        if self.timestamps.iter().any(|t| !t.is_finite()) || self.timestamps.windows(2).any(|w| w[1] <= w[0]) {
            return Err("timestamps must be finite and strictly increasing".into());
        }
        let finite = self
            .poses
            .iter()
            .all(|p| p.x.is_finite() && p.y.is_finite() && p.heading.is_finite());
        if !finite || self.speeds.iter().any(|v| !v.is_finite()) {
            return Err("poses and speeds must be finite".into());
        }
        Ok(())
    }

    /// Linear interpolation (heading along the shortest arc) at `dt` spacing from the first to
    /// the last timestamp: a 4 s plan at 0.1 s gives 41 states. Times past the end hold the last.
    pub fn resample(&self, dt: f64) -> Trajectory {
        let mut out = Trajectory::default();
        if self.poses.is_empty() {
            return out;
        }
        let t0 = self.timestamps[0];
        let t_end = *self.timestamps.last().unwrap_or(&t0);
        let n = ((t_end - t0) / dt + 1e-9).floor() as usize + 1;
        let mut seg = 0;
        for i in 0..n {
            let t = t0 + i as f64 * dt;
            while seg + 2 < self.timestamps.len() && self.timestamps[seg + 1] < t {
                seg += 1;
            }
            let (pose, speed) = if self.poses.len() == 1 {
                (self.poses[0], self.speeds[0])
            } else {
                let (ta, tb) = (self.timestamps[seg], self.timestamps[seg + 1]);
                let u = ((t - ta) / (tb - ta)).clamp(0.0, 1.0);
                let (a, b) = (self.poses[seg], self.poses[seg + 1]);
                let heading = a.heading + u * wrap_angle(b.heading - a.heading);
                let pose = Pose2::new(a.x + u * (b.x - a.x), a.y + u * (b.y - a.y), heading);
                (pose, self.speeds[seg] + u * (self.speeds[seg + 1] - self.speeds[seg]))
            };
            out.timestamps.push(t);
            out.poses.push(pose);
            out.speeds.push(speed);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::rollout;

    #[test]
    fn resample_a_4s_plan_to_41_states() {
        let init = EgoState::initial(8.0);
        let acts = vec![
            Action {
                accel: 1.0,
                yaw_rate: 0.1
            };
            8
        ];
        let states = rollout(&init, &acts, 0.5);
        let t = Trajectory::from_states(&init, &states, 0.5, acts);
        t.validate().unwrap();
        let r = t.resample(0.1);
        assert_eq!(r.len(), 41);
        assert_eq!(r.poses[0], t.poses[0]);
        assert!((r.poses[40].x - t.poses[8].x).abs() < 1e-9);
        assert!((r.poses[5].x - t.poses[1].x).abs() < 1e-9);
        // Midway between two samples.
        let mid = 0.5 * (t.poses[1].y + t.poses[2].y);
        assert!((r.poses[7].y - (t.poses[1].y + 0.4 * (t.poses[2].y - t.poses[1].y))).abs() < 1e-9);
        assert!(mid.is_finite());
    }

    #[test]
    fn validate_rejects_bad_times() {
        let t = Trajectory {
            timestamps: vec![0.0, 0.0],
            poses: vec![Pose2::default(); 2],
            speeds: vec![0.0; 2],
            actions: vec![],
        };
        assert!(t.validate().is_err());
    }
}
