//! What a planner knows at t of the other road users' futures: the forecast PDM-Closed plans
//! with (the scorer's config names the one of its EP reference), and the scene as it is seen at
//! t, which PDM-Closed and the candidate selection both plan against.

use crate::scene::{Scene, TrackState, SCENE_DT};
use serde::{Deserialize, Serialize};

/// What PDM-Closed knows of the other road users' futures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Forecast {
    /// Constant velocity from their state at t (NAVSIM's PDM-Closed).
    #[default]
    ConstantVelocity,
    /// Their recorded future tracks (privileged).
    Oracle,
}

/// `scene` as a planner sees it at t: every road user's recorded future dropped, so that it is
/// extrapolated at constant velocity from its state at t (`Agent::state_at`), and nothing else
/// of the future (the ego's own included).
pub fn present_only(scene: &Scene) -> Scene {
    let mut seen = scene.clone();
    for a in &mut seen.agents {
        a.future.clear();
    }
    seen.ego.future.clear();
    seen
}

/// `scene` as PDM-Closed with `forecast` sees it.
pub fn seen_with(scene: &Scene, forecast: Forecast) -> Scene {
    match forecast {
        Forecast::ConstantVelocity => present_only(scene),
        Forecast::Oracle => scene.clone(),
    }
}

/// How the candidate selection forecasts the other road users from what is known at t.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeenForecast {
    /// Constant velocity from the state at t ([`present_only`]).
    #[default]
    ConstantVelocity,
    /// Constant acceleration from the last half second of history ([`present_accelerating`]).
    ConstantAcceleration,
    /// Both: a candidate gets the lower of its two scores (an accelerating road user is
    /// nearer at constant velocity, a braking one at constant acceleration).
    Cautious,
}

impl SeenForecast {
    /// The scenes a candidate is scored against (its score is the lowest of them).
    pub fn scenes(self, scene: &Scene) -> Vec<Scene> {
        match self {
            SeenForecast::ConstantVelocity => vec![present_only(scene)],
            SeenForecast::ConstantAcceleration => vec![present_accelerating(scene)],
            SeenForecast::Cautious => vec![present_only(scene), present_accelerating(scene)],
        }
    }
}

/// The history over which an agent's acceleration at t is measured, s.
const ACCEL_WINDOW: f64 = 0.5;
/// Bounds of a measured acceleration, m/s² (a hard stop, a brisk start).
const ACCEL_BOUNDS: (f64, f64) = (-9.0, 2.0);
/// How far ahead the forecast is written, s (the scorer's horizon); beyond it the last state is
/// extrapolated at its (then constant) velocity.
const FORECAST_HORIZON: f64 = 4.0;

/// `scene` as a planner sees it at t, each moving road user forecast at constant acceleration:
/// its change of speed over the last half second of its history, kept along its direction of
/// travel at t until it stops. A lead that is braking at t is forecast to go on braking; one at
/// a steady speed is forecast as at constant velocity. Only the past is read.
pub fn present_accelerating(scene: &Scene) -> Scene {
    let mut seen = present_only(scene);
    let back = (ACCEL_WINDOW / SCENE_DT).round() as usize;
    let steps = (FORECAST_HORIZON / SCENE_DT).round() as usize;
    for a in &mut seen.agents {
        if a.is_static || a.history.len() < back {
            continue;
        }
        let now = a.state;
        let then = a.history[a.history.len() - back];
        let accel = ((now.speed() - then.speed()) / ACCEL_WINDOW).clamp(ACCEL_BOUNDS.0, ACCEL_BOUNDS.1);
        let speed = now.speed();
        if speed < 0.1 {
            continue;
        }
        let dir = [now.velocity[0] / speed, now.velocity[1] / speed];
        let (mut travelled, mut v) = (0.0, speed);
        a.future = (1..=steps)
            .map(|_| {
                let next = (v + accel * SCENE_DT).max(0.0);
                travelled += 0.5 * (v + next) * SCENE_DT;
                v = next;
                let mut s: TrackState = now;
                s.pose.x += dir[0] * travelled;
                s.pose.y += dir[1] * travelled;
                s.velocity = [dir[0] * v, dir[1] * v];
                s
            })
            .collect();
    }
    seen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::probe::{agent, on_path, Body, Road};
    use crate::scene::Layout;

    #[test]
    fn a_braking_lead_is_forecast_braking_to_a_stop_and_a_steady_one_at_constant_velocity() {
        let road = Road::new(Layout::Straight, 1);
        let route = *road.ego_routes().last().unwrap();
        let path = road.path(route).clone();
        let mut scene = road.scene(3, route, 110.0, 10.0);
        // Lead 1 slows from 12 m/s at 4 m/s² through t; lead 2 holds 12 m/s.
        let braking = |t: f64| on_path(&path, 150.0 + 12.0 * t - 2.0 * t * t, 0.0, 12.0 - 4.0 * t);
        scene.agents.push(agent(1, Body::CAR, false, braking));
        scene.agents.push(agent(2, Body::CAR, false, |t| {
            on_path(&path, 180.0 + 12.0 * t, 0.0, 12.0)
        }));
        let seen = present_accelerating(&scene);
        let (lead, steady) = (
            &seen.agents[scene.agents.len() - 2],
            &seen.agents[scene.agents.len() - 1],
        );
        let end = lead.state_at(40);
        assert!(
            end.speed() < 1.0,
            "braking at 4 m/s² from 12 m/s stops within 4 s: {}",
            end.speed()
        );
        let moved = (end.pose.x - lead.state.pose.x).hypot(end.pose.y - lead.state.pose.y);
        assert!((moved - 12.0 * 12.0 / 8.0).abs() < 1.0, "{moved}");
        let cv = present_only(&scene);
        let far = steady.state_at(40);
        let cv_far = cv.agents[scene.agents.len() - 1].state_at(40);
        assert!((far.pose.x - cv_far.pose.x).hypot(far.pose.y - cv_far.pose.y) < 0.05);
        assert!(seen.agents.iter().all(|a| a.future.len() <= 40));
    }
}
