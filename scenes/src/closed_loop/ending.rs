//! What ends an episode before its duration: an at-fault collision and leaving the drivable
//! area (both as the PDM scorer judges them, on the drive so far), stalling while the expert
//! drives on, and reaching the end of the route, where the map ends.

use super::drive::Drive;
use super::record::{Episode, EpisodeEnd};
use crate::error::SceneError;
use crate::scene::{Scene, SCENE_DT};
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EndRules {
    /// Stalled: over `stall_window` s the ego's box centre moved less than `stall_ego` m along
    /// its route while the expert's, over the same seconds of its log, moved at least
    /// `stall_expert` m (so the road was passable; waiting for a pedestrian or in a queue
    /// the expert was in too is not a stall).
    pub stall_window: f64,
    pub stall_ego: f64,
    pub stall_expert: f64,
    /// The route ends when the ego's front bumper is this close to the end of its centreline
    /// (m): the map has nothing beyond.
    pub route_end_margin: f64,
}

impl Default for EndRules {
    fn default() -> Self {
        EndRules {
            stall_window: 6.0,
            stall_ego: 0.5,
            stall_expert: 10.0,
            route_end_margin: 5.0,
        }
    }
}

/// The first end of `episode` from `from_tick` on, if any: `expert_arc` is the expert's arc
/// length along the route per tick of its log, and `route_length` the length of the route's
/// centreline.
pub fn first_end(
    episode: &Episode,
    base: &Scene,
    route_length: f64,
    expert_arc: &[f64],
    rules: &EndRules,
    from_tick: usize,
) -> Result<Option<EpisodeEnd>, SceneError> {
    let last = episode.last_tick();
    let mut ends: Vec<EpisodeEnd> = vec![];
    if last > 0 {
        let drive = Drive::new(episode, base);
        let raw = drive.raw()?;
        let tick_of = |t: f64| (t / SCENE_DT).round() as usize;
        if let (Some(t), Some(a)) = (raw.collision_time, raw.collision_agent) {
            let u = &episode.road_users[drive.users[a]];
            ends.push(EpisodeEnd::Collision {
                tick: tick_of(t),
                id: u.body.id,
                class: u.body.class,
            });
        }
        if let Some(t) = raw.off_road_time {
            ends.push(EpisodeEnd::OffRoad { tick: tick_of(t) });
        }
    }
    let arc = &episode.ego_arc;
    let window = (rules.stall_window / SCENE_DT).round() as usize;
    let stalled = (from_tick.max(window)..=last).find(|&k| {
        let ego_moved = arc[k] - arc[k - window];
        let expert_moved = match (expert_arc.get(k), expert_arc.get(k - window)) {
            (Some(b), Some(a)) => b - a,
            _ => 0.0,
        };
        ego_moved < rules.stall_ego && expert_moved >= rules.stall_expert
    });
    if let Some(tick) = stalled {
        ends.push(EpisodeEnd::Stalled { tick });
    }
    if let Some(tick) = route_end(episode, base, route_length, rules, from_tick) {
        ends.push(EpisodeEnd::RouteEnd { tick });
    }
    // The earliest; at the same tick, in the order above (a collision over the rest).
    Ok(ends
        .into_iter()
        .enumerate()
        .min_by_key(|(i, e)| (e.tick(), *i))
        .map(|(_, e)| e))
}

/// The first tick from `from_tick` on where the ego's front bumper is within the margin of
/// the end of its route, if any.
pub fn route_end(
    episode: &Episode,
    base: &Scene,
    route_length: f64,
    rules: &EndRules,
    from_tick: usize,
) -> Option<usize> {
    let half = 0.5 * base.ego.vehicle.length();
    (from_tick..=episode.last_tick()).find(|&k| episode.ego_arc[k] + half >= route_length - rules.route_end_margin)
}
