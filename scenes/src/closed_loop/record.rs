//! What an episode leaves behind: every road user's state at each tick, the ego's executed
//! path, the plans it executed, and what ended it. Metrics, pictures and the replay test read
//! only this.

use crate::scene::{AgentClass, Body, TrackState, SCENE_DT};
use serde::{Deserialize, Serialize};
use tisa_core::Pose2;

/// How the other road users behave during an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AgentMode {
    /// They are the world's IDM/MOBIL drivers, yielding and walking as in the generator, and
    /// see the ego as a vehicle (nuPlan's CLS-R).
    Reactive,
    /// They replay what they did in the log, where the expert drove (nuPlan's CLS-NR).
    NonReactive,
}

impl AgentMode {
    pub fn name(self) -> &'static str {
        match self {
            AgentMode::Reactive => "reactive",
            AgentMode::NonReactive => "non-reactive",
        }
    }
}

/// A road user other than the ego, with its box-centre state at each tick of the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoadUser {
    #[serde(flatten)]
    pub body: Body,
    pub states: Vec<TrackState>,
}

/// A plan as the ego executed it from `tick`: its poses and speeds in the world frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanRecord {
    pub tick: usize,
    /// Seconds after `tick`, as the planner gave them.
    pub times: Vec<f64>,
    /// Rear-axle poses in the world frame.
    pub poses: Vec<Pose2>,
    pub speeds: Vec<f64>,
}

/// Why an episode stopped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EpisodeEnd {
    /// It ran its whole duration.
    Completed,
    /// The ego reached the end of its route, where the map ends.
    RouteEnd { tick: usize },
    /// An at-fault collision (the PDM scorer's rules) with road user `id`.
    Collision { tick: usize, id: u32, class: AgentClass },
    /// A footprint corner left the drivable area.
    OffRoad { tick: usize },
    /// The ego stood while the expert, in the same seconds, drove on.
    Stalled { tick: usize },
}

impl EpisodeEnd {
    pub fn name(&self) -> &'static str {
        match self {
            EpisodeEnd::Completed => "completed",
            EpisodeEnd::RouteEnd { .. } => "route_end",
            EpisodeEnd::Collision { .. } => "collision",
            EpisodeEnd::OffRoad { .. } => "off_road",
            EpisodeEnd::Stalled { .. } => "stalled",
        }
    }

    /// The last tick of the episode, where it ended early.
    pub fn tick(&self) -> Option<usize> {
        match *self {
            EpisodeEnd::Completed => None,
            EpisodeEnd::RouteEnd { tick }
            | EpisodeEnd::Collision { tick, .. }
            | EpisodeEnd::OffRoad { tick }
            | EpisodeEnd::Stalled { tick } => Some(tick),
        }
    }

    /// Whether the planner failed (a collision, leaving the road, stalling).
    pub fn is_failure(&self) -> bool {
        matches!(
            self,
            EpisodeEnd::Collision { .. } | EpisodeEnd::OffRoad { .. } | EpisodeEnd::Stalled { .. }
        )
    }
}

/// One closed-loop drive, tick by tick at `SCENE_DT` (tick 0 is the start).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Episode {
    /// The scene's id (the generator seed).
    pub id: u64,
    pub planner: String,
    pub agents: AgentMode,
    /// The ego's rear-axle states (velocity in the world frame), one per tick.
    pub ego: Vec<TrackState>,
    /// The ego's arc length along its route (box centre on the route centreline), per tick.
    pub ego_arc: Vec<f64>,
    pub road_users: Vec<RoadUser>,
    /// The plans, in the order they were made (empty for the expert's log).
    pub plans: Vec<PlanRecord>,
    pub end: EpisodeEnd,
}

impl Episode {
    /// The last tick recorded.
    pub fn last_tick(&self) -> usize {
        self.ego.len().saturating_sub(1)
    }

    /// Simulated seconds.
    pub fn seconds(&self) -> f64 {
        self.last_tick() as f64 * SCENE_DT
    }

    /// Drops everything after `tick` (the episode ended there).
    pub fn truncate(&mut self, tick: usize) {
        self.ego.truncate(tick + 1);
        self.ego_arc.truncate(tick + 1);
        for u in &mut self.road_users {
            u.states.truncate(tick + 1);
        }
        self.plans.retain(|p| p.tick <= tick);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The episode files keep a road user's body fields beside its states, as before `Body`.
    #[test]
    fn a_road_user_is_written_with_its_body_fields_flat() {
        let user = RoadUser {
            body: Body {
                id: 7,
                class: AgentClass::Cyclist,
                length: 1.8,
                width: 0.6,
                height: 1.7,
                is_static: false,
            },
            states: vec![TrackState::default()],
        };
        let json = serde_json::to_string(&user).expect("JSON");
        let flat = r#"{"id":7,"class":"cyclist","length":1.8,"width":0.6,"height":1.7,"is_static":false,"states":["#;
        assert!(json.starts_with(flat), "{json}");
        let back: RoadUser = serde_json::from_str(&json).expect("read back");
        assert_eq!(back, user);
    }
}
