//! The planner interface of the closed loop: a scene of the present in, a trajectory in the
//! frame of t out. Whatever plans — a baseline here, the model over HTTP (`tisa-closed-loop`),
//! the model in process through a runtime — implements it and drives the same episodes.

use crate::scene::Scene;
use tisa_core::Trajectory;

/// A planner's own error; the episode wraps it with the scene, planner and tick.
pub type PlanError = Box<dyn std::error::Error + Send + Sync>;

/// Which call of which episode a plan is for: what a sampling planner seeds its draw with, so
/// that an episode replays bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlanCall {
    /// The episode's scene id.
    pub episode: u64,
    /// 0 for the first plan of the episode, then 1, 2, …
    pub index: usize,
    /// The tick of the call (0.1 s each).
    pub tick: usize,
}

pub trait Planner {
    /// What tables and files call it.
    fn name(&self) -> String;

    /// The plan for `scene`, the present as a planner may see it (the ego's state at its rear
    /// axle with its 1.5 s history, the road users' boxes and histories, the map, the route and
    /// the driving command; no futures): a trajectory in the ego frame at t, as the PDM scorer
    /// reads it. Plans with actions (the model's) are executed by replaying them; plans
    /// without are executed by the actions their states imply (`execute`).
    fn plan(&mut self, scene: &Scene, call: PlanCall) -> Result<Trajectory, PlanError>;
}
