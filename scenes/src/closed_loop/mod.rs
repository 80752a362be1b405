//! Closed loop: a planner drives the ego through the world, and the world answers.
//!
//! An episode starts from a generated scene at its t, re-simulated from the generator's seed
//! so that every road user keeps its behaviour ([`start`]). The world steps at 10 Hz; every
//! 0.5 s the planner gets the scene of the present ([`observe`], [`planner`]) and the ego
//! executes the plan's actions until the next call ([`execute`]). The other road users are the
//! world's drivers and walkers reacting to the ego, or replay the log in which the expert
//! drove ([`episode`]). An at-fault collision, leaving the road, stalling and the route's end
//! stop an episode ([`ending`]); it is scored as nuPlan scores closed-loop drives, with the PDM
//! scorer's own rules for collisions, the drivable area and time to collision ([`drive`],
//! [`metrics`]), summed up per run ([`report`]) and drawn as an animation ([`animation`]).
//!
//! Nothing here links a model runtime: the model drives through the [`planner::Planner`]
//! trait, over HTTP (`tisa-closed-loop`) or in process.

pub mod animation;
pub mod baseline_planners;
pub mod drive;
pub mod ending;
pub mod episode;
pub mod error;
pub mod execute;
pub mod metrics;
pub mod observe;
pub mod planner;
pub mod record;
pub mod report;
pub mod start;

pub use episode::{run, EpisodeConfig, Run};
pub use error::ClosedLoopError;
pub use planner::{PlanCall, PlanError, Planner};
pub use record::{AgentMode, Episode, EpisodeEnd};
pub use start::EpisodeStart;

#[cfg(test)]
mod tests;
