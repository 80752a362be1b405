//! The world's own planners in the closed loop: PDM-Closed as NAVSIM runs it, constant
//! velocity, and an IDM lane follower (PDM-Closed's one proposal at the full target speed on
//! the route centreline, without choosing).

use super::planner::{PlanCall, PlanError, Planner};
use crate::baselines::constant_velocity;
use crate::forecast::{present_only, Forecast};
use crate::pdm_closed::{self, PdmClosedConfig};
use crate::scene::Scene;
use crate::score::{PdmConfig, SceneScorer};
use tisa_core::Trajectory;

/// The horizon of the baselines' plans (s): the model's 8 steps of 0.5 s.
pub const HORIZON: f64 = 4.0;

/// PDM-Closed with the road users forecast at constant velocity from their state at t.
#[derive(Debug, Clone, Copy, Default)]
pub struct PdmClosedPlanner;

impl Planner for PdmClosedPlanner {
    fn name(&self) -> String {
        "pdm-closed".into()
    }

    fn plan(&mut self, scene: &Scene, _: PlanCall) -> Result<Trajectory, PlanError> {
        Ok(pdm_closed::plan(scene, Forecast::ConstantVelocity)?)
    }
}

/// Straight ahead at the current speed.
#[derive(Debug, Clone, Copy, Default)]
pub struct ConstantVelocityPlanner;

impl Planner for ConstantVelocityPlanner {
    fn name(&self) -> String {
        "constant-velocity".into()
    }

    fn plan(&mut self, scene: &Scene, _: PlanCall) -> Result<Trajectory, PlanError> {
        Ok(constant_velocity(scene, HORIZON))
    }
}

/// IDM along the route centreline at the lane's speed limit, behind whatever is in its lane
/// (forecast at constant velocity), steering back onto the centreline from where the ego is.
#[derive(Debug, Clone, Default)]
pub struct IdmLaneFollower;

impl Planner for IdmLaneFollower {
    fn name(&self) -> String {
        "idm".into()
    }

    fn plan(&mut self, scene: &Scene, _: PlanCall) -> Result<Trajectory, PlanError> {
        let seen = present_only(scene);
        let scorer = SceneScorer::without_reference(&seen, &PdmConfig::default())?;
        let cfg = PdmClosedConfig {
            speed_fractions: vec![1.0],
            lateral_offsets: vec![0.0],
            horizon: HORIZON,
            ..PdmClosedConfig::default()
        };
        pdm_closed::proposals(&seen, &scorer, &cfg)
            .pop()
            .ok_or_else(|| "PDM-Closed made no proposal".into())
    }
}
