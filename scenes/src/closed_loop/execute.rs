//! How the ego executes a plan between two calls: by replaying actions of the kinematic model
//! (`tisa_core::kinematics`, which moves every vehicle of the world), not by tracking poses.
//!
//! The model's plans are rollouts of that very model from the ego's state at t, so replaying
//! their actions executes what it chose; a tracker would add errors of its own and hide the
//! planner's. A plan without actions (PDM-Closed, the IDM follower, constant velocity: states
//! at 0.1 s made with the same kinematics) is executed by the action each 0.1 s interval
//! implies: its change of speed and of heading over the interval.

use crate::scene::SCENE_DT;
use crate::score::plan_states;
use tisa_core::kinematics::Action;
use tisa_core::se2::wrap_angle;
use tisa_core::Trajectory;

/// The actions of the next `ticks` ticks of `SCENE_DT` that execute `plan` from the ego's
/// state at t, its speed `ego_speed`.
pub fn controls(plan: &Trajectory, ego_speed: f64, ticks: usize) -> Result<Vec<Action>, String> {
    plan.validate()?;
    let Some(&end) = plan.timestamps.last() else {
        return Err("the plan has no poses".into());
    };
    let span = ticks as f64 * SCENE_DT;
    if end + 1e-9 < span {
        return Err(format!(
            "the plan covers {end} s, the ego executes {span} s of it before the next call"
        ));
    }
    if !plan.actions.is_empty() {
        return replayed(plan, ticks);
    }
    let states = plan_states(plan, ego_speed, SCENE_DT, ticks + 1).map_err(|e| e.to_string())?;
    Ok(states
        .windows(2)
        .map(|w| Action {
            accel: (w[1].speed - w[0].speed) / SCENE_DT,
            yaw_rate: wrap_angle(w[1].pose.heading - w[0].pose.heading) / SCENE_DT,
        })
        .collect())
}

/// The plan's own actions: action k holds from its state k to state k + 1 (state 0 at t, put
/// in front when the plan's first timestamp is after t).
fn replayed(plan: &Trajectory, ticks: usize) -> Result<Vec<Action>, String> {
    let mut times = plan.timestamps.clone();
    if times[0] > 1e-9 {
        times.insert(0, 0.0);
    }
    if plan.actions.len() + 1 != times.len() {
        return Err(format!(
            "the plan has {} actions for {} states from t: one per step is needed",
            plan.actions.len(),
            times.len()
        ));
    }
    Ok((0..ticks)
        .map(|j| {
            // The action in force over tick j (its middle, so that tick edges on step edges
            // fall clearly on one side).
            let t = (j as f64 + 0.5) * SCENE_DT;
            let k = times.partition_point(|&s| s <= t).saturating_sub(1);
            plan.actions[k.min(plan.actions.len() - 1)]
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::kinematics::{rollout, step, EgoState};

    #[test]
    fn a_plan_of_actions_is_replayed_and_lands_on_its_own_poses() {
        let init = EgoState::initial(8.0);
        let acts = vec![
            Action {
                accel: -1.0,
                yaw_rate: 0.1,
            },
            Action {
                accel: 0.5,
                yaw_rate: -0.2,
            },
        ];
        let states = rollout(&init, &acts, 0.5);
        let plan = Trajectory::from_states(&init, &states, 0.5, acts.clone());
        let c = controls(&plan, 8.0, 10).unwrap();
        assert_eq!(&c[..5], &[acts[0]; 5]);
        assert_eq!(&c[5..], &[acts[1]; 5]);
        // At 10 Hz the ego ends within millimetres of the plan's 0.5 s pose.
        let mut s = init;
        for a in &c[..5] {
            s = step(&s, *a, SCENE_DT);
        }
        assert!(
            (s.x - states[0].x).hypot(s.y - states[0].y) < 2e-3,
            "{s:?} vs {:?}",
            states[0]
        );
        assert!((s.v - states[0].v).abs() < 1e-9);
    }

    #[test]
    fn a_plan_of_states_is_executed_by_the_actions_it_implies() {
        let init = EgoState::initial(6.0);
        let acts: Vec<Action> = (0..40)
            .map(|k| Action {
                accel: if k < 20 { 1.0 } else { -2.0 },
                yaw_rate: 0.05,
            })
            .collect();
        let states = rollout(&init, &acts, SCENE_DT);
        let plan = Trajectory::from_states(&init, &states, SCENE_DT, vec![]);
        let c = controls(&plan, 6.0, 5).unwrap();
        for (got, want) in c.iter().zip(&acts) {
            assert!((got.accel - want.accel).abs() < 1e-9 && (got.yaw_rate - want.yaw_rate).abs() < 1e-9);
        }
    }

    #[test]
    fn a_plan_too_short_for_the_interval_is_refused() {
        let init = EgoState::initial(5.0);
        let acts = vec![Action::default()];
        let plan = Trajectory::from_states(&init, &rollout(&init, &acts, 0.2), 0.2, acts);
        let e = controls(&plan, 5.0, 5).unwrap_err();
        assert!(e.contains("covers 0.2 s"), "{e}");
    }
}
