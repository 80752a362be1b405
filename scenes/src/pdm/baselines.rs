//! Reference planners: the expert's ground truth, constant velocity, and standing still.

use crate::error::SceneError;
use crate::scene::{Scene, SCENE_DT};
use tisa_core::{Pose2, Trajectory};

/// Which baseline to plan with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Planner {
    /// The expert's recorded future (the ground truth).
    Expert,
    /// PDM-Closed as NAVSIM runs it: IDM along the centreline, best of several proposals,
    /// the other road users forecast at constant velocity.
    PdmClosed,
    /// PDM-Closed simulating and scoring its proposals against the true future tracks
    /// (privileged).
    PdmClosedOracle,
    /// Keep the current speed and heading.
    ConstantVelocity,
    /// Stand still at the current pose.
    Stop,
}

impl Planner {
    pub const ALL: [Planner; 5] = [
        Planner::Expert,
        Planner::PdmClosed,
        Planner::PdmClosedOracle,
        Planner::ConstantVelocity,
        Planner::Stop,
    ];
    pub const NAMES: [&'static str; 5] = ["expert", "pdm-closed", "pdm-closed-oracle", "constant-velocity", "stop"];

    pub fn name(self) -> &'static str {
        match self {
            Planner::Expert => "expert",
            Planner::PdmClosed => "pdm-closed",
            Planner::PdmClosedOracle => "pdm-closed-oracle",
            Planner::ConstantVelocity => "constant-velocity",
            Planner::Stop => "stop",
        }
    }
}

impl std::str::FromStr for Planner {
    type Err = String;
    fn from_str(s: &str) -> Result<Planner, String> {
        Planner::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown planner {s:?} ({})", Planner::NAMES.join(", ")))
    }
}

/// The expert's future over `horizon` seconds at 0.1 s, in the frame of t, from the state at t.
pub fn expert(scene: &Scene, horizon: f64) -> Result<Trajectory, SceneError> {
    let steps = (horizon / SCENE_DT).round() as usize;
    if scene.ego.future.len() < steps {
        return Err(SceneError::Unusable {
            id: scene.id,
            reason: format!("ego future has {} states, {steps} needed", scene.ego.future.len()),
        });
    }
    let ego = scene.ego.pose;
    let mut t = Trajectory::default();
    t.timestamps.push(0.0);
    t.poses.push(Pose2::default());
    t.speeds.push(scene.ego.velocity[0].hypot(scene.ego.velocity[1]));
    for (k, s) in scene.ego.future.iter().take(steps).enumerate() {
        t.timestamps.push((k + 1) as f64 * SCENE_DT);
        let mut p = ego.relative(&s.pose);
        // Keep the heading continuous with t (no wrap at ±π in the frame of t).
        p.heading = tisa_core::se2::wrap_angle(p.heading);
        t.poses.push(p);
        t.speeds.push(s.speed());
    }
    Ok(t)
}

/// Straight ahead at the current speed, at 0.1 s.
pub fn constant_velocity(scene: &Scene, horizon: f64) -> Trajectory {
    let v = scene.ego.velocity[0].max(0.0);
    let steps = (horizon / SCENE_DT).round() as usize;
    let mut t = Trajectory::default();
    for k in 0..=steps {
        let time = k as f64 * SCENE_DT;
        t.timestamps.push(time);
        t.poses.push(Pose2::new(v * time, 0.0, 0.0));
        t.speeds.push(v);
    }
    t
}

/// Every pose at the current one, speed 0.
pub fn stop(horizon: f64) -> Trajectory {
    let steps = (horizon / SCENE_DT).round() as usize;
    Trajectory {
        timestamps: (0..=steps).map(|k| k as f64 * SCENE_DT).collect(),
        poses: vec![Pose2::default(); steps + 1],
        speeds: vec![0.0; steps + 1],
        actions: vec![],
    }
}

/// The plan of `planner` for `scene`; PDM-Closed's comes from the prepared scorer when it is
/// the scorer's reference.
pub fn plan(
    planner: Planner,
    scene: &Scene,
    scorer: &crate::score::SceneScorer,
    horizon: f64,
) -> Result<Trajectory, SceneError> {
    use crate::forecast::Forecast;
    let pdm = |forecast: Forecast| match scorer.reference() {
        Some(r) if scorer.reference_forecast() == forecast => Ok(r.clone()),
        _ => crate::pdm_closed::plan(scene, forecast),
    };
    match planner {
        Planner::Expert => expert(scene, horizon),
        Planner::PdmClosed => pdm(Forecast::ConstantVelocity),
        Planner::PdmClosedOracle => pdm(Forecast::Oracle),
        Planner::ConstantVelocity => Ok(constant_velocity(scene, horizon)),
        Planner::Stop => Ok(stop(horizon)),
    }
}
