//! An episode as the PDM scorer reads it, so that collisions, the drivable area, time to
//! collision, progress and comfort of a closed-loop drive are judged by the scorer's own code:
//! a scene with the ego at the drive's start and the road users' executed states as their
//! futures, and the ego's executed path as the plan, over the whole drive.

use super::observe::SEEN_RADIUS;
use super::record::Episode;
use crate::error::SceneError;
use crate::geometry::dist;
use crate::scene::{Agent, Ego, Scene, SCENE_DT};
use crate::score::{plan_states, PdmConfig, PlanState, RawMetrics, SceneScorer};
use tisa_core::Trajectory;

/// A drive prepared for the scorer.
#[derive(Debug, Clone)]
pub struct Drive {
    /// The ego at tick 0; as agents, the road users that came within `SEEN_RADIUS` of it.
    pub scene: Scene,
    /// For each agent of `scene`, its index in the episode's `road_users`.
    pub users: Vec<usize>,
    /// The ego's executed path in the frame of tick 0, one state per tick.
    pub path: Trajectory,
}

impl Drive {
    /// `episode` on the map and route of `base` (the start's scene).
    pub fn new(episode: &Episode, base: &Scene) -> Drive {
        let start = episode.ego[0];
        let origin = start.pose;
        let mut agents = vec![];
        let mut users = vec![];
        for (i, u) in episode.road_users.iter().enumerate() {
            let near = u
                .states
                .iter()
                .zip(&episode.ego)
                .any(|(a, e)| dist([a.pose.x, a.pose.y], [e.pose.x, e.pose.y]) < SEEN_RADIUS);
            let Some((first, rest)) = u.states.split_first() else {
                continue;
            };
            if !near {
                continue;
            }
            agents.push(Agent::new(u.body, *first, vec![], rest.to_vec()));
            users.push(i);
        }
        let scene = Scene {
            id: episode.id,
            layout: base.layout,
            ego: Ego {
                pose: origin,
                velocity: [start.speed(), 0.0],
                acceleration: [0.0, 0.0],
                command: base.ego.command,
                vehicle: base.ego.vehicle,
                history: vec![],
                future: vec![],
            },
            agents,
            map: base.map.clone(),
            route: base.route.clone(),
            tags: base.tags.clone(),
        };
        let mut path = Trajectory::default();
        for (k, s) in episode.ego.iter().enumerate() {
            path.timestamps.push(k as f64 * SCENE_DT);
            path.poses.push(origin.relative(&s.pose));
            path.speeds.push(s.speed());
        }
        Drive { scene, users, path }
    }

    fn ticks(&self) -> usize {
        self.path.len().saturating_sub(1)
    }

    fn config(&self) -> PdmConfig {
        PdmConfig {
            horizon: self.ticks() as f64 * SCENE_DT,
            dt: SCENE_DT,
            ..PdmConfig::default()
        }
    }

    /// The scorer's sub-metrics of the whole drive: at-fault collisions (a track stopped or
    /// not at the moment of contact), the drivable area, time to collision, progress of the
    /// box centre along the route, comfort over the whole drive (the closed-loop comfort is
    /// judged in windows instead, by `metrics`).
    pub fn raw(&self) -> Result<RawMetrics, SceneError> {
        if self.ticks() == 0 {
            return Err(SceneError::Config("a drive needs at least one tick to score".into()));
        }
        let scorer = SceneScorer::for_drive(&self.scene, &self.config())?;
        scorer.raw(&self.path)
    }

    /// The executed states with their accelerations (finite differences), one per tick.
    pub fn states(&self) -> Result<Vec<PlanState>, SceneError> {
        plan_states(&self.path, self.scene.ego.velocity[0], SCENE_DT, self.ticks() + 1)
    }
}
