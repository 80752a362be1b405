//! What a planner may see at an instant of an episode: a scene of the present, built as the
//! generator builds its scenes at t (the ego at its rear axle, velocity and acceleration in the
//! ego frame, 1.5 s of history; the road users' boxes and histories; map, route, driving
//! command), with nothing of the future.

use super::start::EpisodeStart;
use crate::generate::command_at;
use crate::geometry::dist;
use crate::scene::{Agent, Ego, Scene, TrackState, HISTORY_STEPS};
use crate::traffic::Simulation;

/// Road users further than this from the ego (box centre to rear axle, m) now and over the
/// last 1.5 s are not seen: the generator's radius for the agents of a scene.
pub const SEEN_RADIUS: f64 = 80.0;

/// The scene a planner sees at `tick` of an episode from `start`: `sim` as it is now and
/// `tracks` every vehicle's states up to now (its last entry), in `sim.vehicles` order.
///
/// Its id is the start scene's at tick 0 and moves on with the tick after, so each rendered
/// LiDAR sweep has noise of its own, as each real sweep does.
pub fn observe(start: &EpisodeStart, sim: &Simulation, tracks: &[Vec<TrackState>], tick: usize) -> Scene {
    let window = |t: &[TrackState]| {
        let from = t.len().saturating_sub(HISTORY_STEPS + 1);
        t[from..].to_vec()
    };
    let ego_track = window(&tracks[0]);
    let (now, history) = ego_track
        .split_last()
        .map_or((TrackState::default(), &[][..]), |(n, h)| (*n, h));
    let e = &sim.vehicles[0];
    let speed = now.speed();
    let ego = Ego {
        pose: now.pose,
        velocity: [speed, 0.0],
        acceleration: [e.a, speed * e.yaw_rate],
        command: command_at(start.route_command, &e.junction_spans, e.s),
        vehicle: start.scene.ego.vehicle,
        history: history.to_vec(),
        future: vec![],
    };
    let mut agents = vec![];
    for (v, track) in sim.vehicles.iter().zip(tracks).skip(1) {
        let seen = window(track);
        // The ego and the road user at the same moments (both windows end now).
        let near = seen
            .iter()
            .rev()
            .zip(ego_track.iter().rev())
            .any(|(a, me)| dist([a.pose.x, a.pose.y], [me.pose.x, me.pose.y]) < SEEN_RADIUS);
        let Some((state, history)) = seen.split_last() else {
            continue;
        };
        if !near {
            continue;
        }
        agents.push(Agent::new(v.body(), *state, history.to_vec(), vec![]));
    }
    Scene {
        id: start.scene.id.wrapping_add((tick as u64) << 40),
        layout: start.scene.layout,
        ego,
        agents,
        map: start.scene.map.clone(),
        route: start.scene.route.clone(),
        tags: start.scene.tags.clone(),
    }
}
