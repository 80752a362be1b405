//! The kinematic model K(v, Δt; a, ψ̇) of the paper's Eq. 1 and the rollout of Eq. 2.
//!
//! Within a step the acceleration `a` and the yaw rate `ψ̇` are constant. The distance travelled
//! follows constant acceleration, and speed never goes below zero: when the vehicle would reverse,
//! it stops at τ = v / |a| and stays stopped for the rest of the step. A stopped vehicle cannot
//! turn, so the heading changes by ψ̇·τ (τ = Δt when it keeps moving). The displacement is the
//! chord of the circular arc of that length and heading change, expressed in the vehicle's frame
//! at the start of the step, then rotated into the frame of t (Eq. 2).
//!
//! This is the one implementation of the model: label inference, the trainer's rollouts, the
//! scorer and the server all call [`step`], so the same inputs give bit-identical outputs.

use serde::{Deserialize, Serialize};

/// The ego state in the frame of t: position (m), speed (m/s, ≥ 0), heading (rad, not wrapped).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct EgoState {
    pub x: f64,
    pub y: f64,
    pub v: f64,
    pub heading: f64,
}

/// A kinematic action: longitudinal acceleration (m/s²) and yaw rate (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Action {
    pub accel: f64,
    pub yaw_rate: f64,
}

/// The local change of state over one step, in the vehicle's frame at the start of the step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepDelta {
    pub dx: f64,
    pub dy: f64,
    pub dv: f64,
    pub dtheta: f64,
}

impl EgoState {
    /// The state at time t: at the origin of its own frame.
    pub fn initial(speed: f64) -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            v: speed.max(0.0),
            heading: 0.0,
        }
    }

    /// The model's input vector (x, y, v, θ) as f32, the `state` tensor of the step graph.
    pub fn to_input(&self) -> [f32; 4] {
        [self.x as f32, self.y as f32, self.v as f32, self.heading as f32]
    }

    pub fn pose(&self) -> crate::se2::Pose2 {
        crate::se2::Pose2::new(self.x, self.y, self.heading)
    }
}

/// sin(u)/u, with its series near zero so that the straight-line limit is exact.
fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        1.0 - u * u / 6.0
    } else {
        u.sin() / u
    }
}

/// Eq. 1: the change of state over one step of length `dt`, in the local frame.
pub fn delta(v: f64, dt: f64, action: Action) -> StepDelta {
    let v = v.max(0.0);
    let v_end = v + action.accel * dt;
    let (moving_time, distance, v_next) = if v_end >= 0.0 {
        (dt, v * dt + 0.5 * action.accel * dt * dt, v_end)
    } else {
        // Decelerating through zero: stop at τ = v / |a| and stay there.
        let tau = v / -action.accel;
        (tau, 0.5 * v * tau, 0.0)
    };
    let dtheta = action.yaw_rate * moving_time;
    let half = 0.5 * dtheta;
    let chord = distance * sinc(half);
    let (s, c) = half.sin_cos();
    StepDelta {
        dx: chord * c,
        dy: chord * s,
        dv: v_next - v,
        dtheta,
    }
}

/// One step of Eq. 2: applies `action` for `dt` to `state` (both in the frame of t).
pub fn step(state: &EgoState, action: Action, dt: f64) -> EgoState {
    let d = delta(state.v, dt, action);
    let (s, c) = state.heading.sin_cos();
    EgoState {
        x: state.x + c * d.dx - s * d.dy,
        y: state.y + s * d.dx + c * d.dy,
        v: (state.v + d.dv).max(0.0),
        heading: state.heading + d.dtheta,
    }
}

/// Rolls `actions` out from `initial`: the states after each action (as many as actions).
pub fn rollout(initial: &EgoState, actions: &[Action], dt: f64) -> Vec<EgoState> {
    let mut states = Vec::with_capacity(actions.len());
    let mut s = *initial;
    for a in actions {
        s = step(&s, *a, dt);
        states.push(s);
    }
    states
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn straight_constant_speed() {
        let s = step(
            &EgoState::initial(10.0),
            Action {
                accel: 0.0,
                yaw_rate: 0.0,
            },
            0.5,
        );
        assert_eq!(
            s,
            EgoState {
                x: 5.0,
                y: 0.0,
                v: 10.0,
                heading: 0.0
            }
        );
    }

    #[test]
    fn constant_turn_is_a_circular_arc() {
        // v = 10, ψ̇ = 0.5 → radius 20; after 0.5 s the heading is 0.25.
        let s = step(
            &EgoState::initial(10.0),
            Action {
                accel: 0.0,
                yaw_rate: 0.5,
            },
            0.5,
        );
        assert!((s.x - 20.0 * 0.25f64.sin()).abs() < 1e-12);
        assert!((s.y - 20.0 * (1.0 - 0.25f64.cos())).abs() < 1e-12);
        assert!((s.heading - 0.25).abs() < 1e-15);
    }

    #[test]
    fn braking_stops_within_the_step() {
        // v = 2, a = -8: stops after 0.25 s having travelled 0.25 m, and turns only while moving.
        let s = step(
            &EgoState::initial(2.0),
            Action {
                accel: -8.0,
                yaw_rate: 1.0,
            },
            0.5,
        );
        assert_eq!(s.v, 0.0);
        assert!((s.heading - 0.25).abs() < 1e-15);
        assert!(((s.x).hypot(s.y) - 0.25 * sinc(0.125)).abs() < 1e-12);
        let still = step(
            &s,
            Action {
                accel: -3.0,
                yaw_rate: 1.5,
            },
            0.5,
        );
        assert_eq!((still.x, still.y, still.v, still.heading), (s.x, s.y, 0.0, s.heading));
    }

    proptest! {
        #[test]
        fn speed_never_negative(v in 0.0..30.0f64, a in -12.5..12.5f64, w in -1.5..1.5f64, n in 1usize..12) {
            let states = rollout(&EgoState::initial(v), &vec![Action { accel: a, yaw_rate: w }; n], 0.5);
            for s in states { prop_assert!(s.v >= 0.0); }
        }

        #[test]
        fn same_inputs_same_bits(v in 0.0..30.0f64, a in -12.5..12.5f64, w in -1.5..1.5f64) {
            let x = EgoState { x: 1.0, y: -2.0, v, heading: 0.3 };
            let act = Action { accel: a, yaw_rate: w };
            prop_assert_eq!(step(&x, act, 0.5), step(&x, act, 0.5));
        }
    }
}
