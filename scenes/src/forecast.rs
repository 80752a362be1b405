//! What a planner knows at t of the other road users' futures: the forecast PDM-Closed plans
//! with (the scorer's config names the one of its EP reference), and the scene as it is seen at
//! t, which PDM-Closed and the candidate selection both plan against.

use crate::scene::Scene;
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
