//! A recording: the ego and every tracked object on one 0.1 s grid in a world frame, with the
//! map; and the scenes cut from it, one every 0.5 s where the past and future are recorded.
//!
//! The world frame is the city frame shifted by `origin` (the ego's first position, rounded to
//! whole metres), so that coordinates stay within a few hundred metres and lose nothing in the
//! shard codec's f32.

use crate::route;
use crate::series::{kinematics, Grid, PoseSeries};
use crate::vector_map::VectorMap;
use tisa_core::{Pose2, VehicleParams};
use tisa_scenes::geometry::{dist, point_in_polygon};
use tisa_scenes::scene::{FUTURE_STEPS, HISTORY_STEPS};
use tisa_scenes::{Agent, AgentClass, Body, Ego, Layout, Scene, SceneTag, TrackState};

/// Samples of the ego velocity fit (1.1 s): localisation poses are smooth, the window only
/// irons out the 10 Hz quantisation.
pub const EGO_WINDOW: usize = 11;
/// Samples of an object's velocity fit (0.7 s): annotated box centres jitter by centimetres.
pub const OBJECT_WINDOW: usize = 7;
/// An object whose centre never leaves a circle of this radius is parked / standing (m).
pub const STATIC_RADIUS: f64 = 0.5;
/// Gaps in a track bridged by interpolation (one missed 10 Hz frame).
pub const MAX_GAP_NS: i64 = 250_000_000;

/// The Argoverse 2 recording vehicle, a Ford Fusion Hybrid: length and width as the logs'
/// `EGO_VEHICLE` box (4.877 × 2.0 m), the wheelbase and rear overhang from its specification.
/// The AV2 ego frame sits at the rear axle.
pub fn av2_vehicle() -> VehicleParams {
    VehicleParams {
        wheelbase: 2.85,
        width: 2.0,
        front_length: 4.877 - 1.05,
        rear_length: 1.05,
    }
}

/// One tracked object over the run of grid steps it was seen in.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectTrack {
    pub body: Body,
    /// The grid step of `states[0]`.
    pub first: usize,
    pub states: Vec<TrackState>,
}

impl ObjectTrack {
    /// From box-centre poses on consecutive grid steps; velocities by differencing, and a
    /// parked or standing object (never leaving [`STATIC_RADIUS`]) held at its mean pose.
    pub fn new(id: u32, class: AgentClass, size: [f64; 3], first: usize, poses: &[Pose2], dt: f64) -> ObjectTrack {
        let n = poses.len().max(1) as f64;
        let mean = [
            poses.iter().map(|p| p.x).sum::<f64>() / n,
            poses.iter().map(|p| p.y).sum::<f64>() / n,
        ];
        let still = poses.iter().all(|p| dist([p.x, p.y], mean) <= STATIC_RADIUS);
        let is_static = class == AgentClass::StaticObject || (still && class != AgentClass::Pedestrian);
        let states = if is_static {
            let held = poses
                .get(poses.len() / 2)
                .map_or(Pose2::default(), |p| Pose2::new(mean[0], mean[1], p.heading));
            vec![
                TrackState {
                    pose: held,
                    velocity: [0.0; 2],
                };
                poses.len()
            ]
        } else {
            let (v, _) = kinematics(poses, dt, OBJECT_WINDOW);
            poses
                .iter()
                .zip(v)
                .map(|(p, velocity)| TrackState { pose: *p, velocity })
                .collect()
        };
        ObjectTrack {
            body: Body {
                id,
                class,
                length: size[0],
                width: size[1],
                height: size[2],
                is_static,
            },
            first,
            states: states
                .into_iter()
                .map(|mut s| {
                    s.pose.heading = tisa_core::se2::wrap_angle(s.pose.heading);
                    s
                })
                .collect(),
        }
    }

    fn state(&self, k: usize) -> Option<&TrackState> {
        k.checked_sub(self.first).and_then(|i| self.states.get(i))
    }
}

/// The ego over the whole grid: rear-axle poses and world-frame velocity and acceleration.
#[derive(Debug, Clone, PartialEq)]
pub struct EgoTrack {
    pub poses: Vec<Pose2>,
    pub velocity: Vec<[f64; 2]>,
    pub acceleration: Vec<[f64; 2]>,
}

impl EgoTrack {
    /// The ego on every step of `grid`, or the first step the poses do not cover.
    pub fn on_grid(series: &PoseSeries, grid: &Grid) -> Result<EgoTrack, usize> {
        let poses = (0..grid.steps)
            .map(|k| series.at(grid.time(k), MAX_GAP_NS).ok_or(k))
            .collect::<Result<Vec<_>, usize>>()?;
        let (velocity, acceleration) = kinematics(&poses, grid.dt(), EGO_WINDOW);
        let poses = poses
            .into_iter()
            .map(|p| Pose2::new(p.x, p.y, tisa_core::se2::wrap_angle(p.heading)))
            .collect();
        Ok(EgoTrack {
            poses,
            velocity,
            acceleration,
        })
    }

    fn state(&self, k: usize) -> TrackState {
        TrackState {
            pose: self.poses[k],
            velocity: self.velocity[k],
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The log or scenario id.
    pub source: String,
    pub grid: Grid,
    /// City-frame position of the world frame's origin.
    pub origin: [f64; 2],
    pub vehicle: VehicleParams,
    pub ego: EgoTrack,
    pub objects: Vec<ObjectTrack>,
    /// World frame.
    pub map: VectorMap,
}

/// One object's poses before they meet the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct RawTrack {
    pub class: AgentClass,
    /// Length, width, height (m).
    pub size: [f64; 3],
    pub series: PoseSeries,
}

impl Recording {
    /// A recording of the AV2 vehicle: each raw track cut into its runs on `grid` (a gap longer
    /// than [`MAX_GAP_NS`] splits it; every run is an object of its own id).
    pub fn assemble(
        source: &str,
        grid: Grid,
        origin: [f64; 2],
        ego: EgoTrack,
        tracks: &[RawTrack],
        map: VectorMap,
    ) -> Recording {
        let mut objects = Vec::new();
        for t in tracks {
            for (first, poses) in t.series.on_grid(&grid, MAX_GAP_NS) {
                let id = objects.len() as u32 + 1;
                objects.push(ObjectTrack::new(id, t.class, t.size, first, &poses, grid.dt()));
            }
        }
        Recording {
            source: source.to_string(),
            grid,
            origin,
            vehicle: av2_vehicle(),
            ego,
            objects,
            map,
        }
    }
}

/// How scenes are cut.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneOptions {
    /// Grid steps between scenes (5: every 0.5 s).
    pub every: usize,
    /// History steps a scene needs (the format stores [`HISTORY_STEPS`]).
    pub min_history: usize,
    /// Future steps a scene needs: [`FUTURE_STEPS`] (5 s) by default; 40 (4 s) is what the PDM
    /// score of the planner's 8 × 0.5 s horizon reads.
    pub min_future: usize,
    /// Map elements and agents farther from the ego at t are left out (m).
    pub map_radius: f64,
    pub agent_radius: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            every: 5,
            min_history: HISTORY_STEPS,
            min_future: FUTURE_STEPS,
            map_radius: 120.0,
            agent_radius: 100.0,
        }
    }
}

/// A pedestrian on a crossing within this distance of the ego tags the scene (as the world does).
const CROSSING_TAG_RADIUS: f64 = 50.0;

impl Recording {
    /// The timestamp (ns) of grid step `k`.
    pub fn time(&self, k: usize) -> i64 {
        self.grid.time(k)
    }

    /// The scene at grid step `k`, or why there is none.
    pub fn scene_at(&self, k: usize, opts: &SceneOptions) -> Result<Scene, String> {
        let n = self.grid.steps;
        if k >= n {
            return Err(format!("step {k} is past the recording's {n} steps"));
        }
        let history = k.min(HISTORY_STEPS);
        let future = (n - 1 - k).min(FUTURE_STEPS);
        if history < opts.min_history {
            return Err(format!("less than {:.1} s of history", opts.min_history as f64 * 0.1));
        }
        if future < opts.min_future {
            return Err(format!("less than {:.1} s of future", opts.min_future as f64 * 0.1));
        }
        let ego_pose = self.ego.poses[k];
        let to_ego = |v: [f64; 2]| {
            let (s, c) = ego_pose.heading.sin_cos();
            [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
        };
        let future_poses: Vec<Pose2> = self.ego.poses[k + 1..=k + future].to_vec();
        let mut driven = vec![ego_pose];
        driven.extend_from_slice(&future_poses);
        let route = route::route(&self.map, &self.vehicle, &driven);
        let ego = Ego {
            pose: ego_pose,
            velocity: to_ego(self.ego.velocity[k]),
            acceleration: to_ego(self.ego.acceleration[k]),
            command: route::command(&ego_pose, &future_poses),
            vehicle: self.vehicle,
            history: (k - history..k).map(|i| self.ego.state(i)).collect(),
            future: (k + 1..=k + future).map(|i| self.ego.state(i)).collect(),
        };
        let at = [ego_pose.x, ego_pose.y];
        let agents: Vec<Agent> = self
            .objects
            .iter()
            .filter_map(|o| {
                let state = *o.state(k)?;
                if dist([state.pose.x, state.pose.y], at) > opts.agent_radius {
                    return None;
                }
                let past = (k.saturating_sub(HISTORY_STEPS).max(o.first)..k).filter_map(|i| o.state(i).copied());
                let ahead = (k + 1..=k + FUTURE_STEPS).map_while(|i| o.state(i).copied());
                Some(Agent::new(o.body, state, past.collect(), ahead.collect()))
            })
            .collect();
        let map = self.map.scene_map(at, opts.map_radius, &route);
        let in_junction = route.iter().filter_map(|id| map.lane(*id)).any(|l| l.in_junction);
        let mut tags = Vec::new();
        let on_crossing = agents.iter().filter(|a| a.class == AgentClass::Pedestrian).any(|a| {
            std::iter::once(&a.state).chain(&a.future).any(|s| {
                let p = [s.pose.x, s.pose.y];
                dist(p, at) < CROSSING_TAG_RADIUS && map.crosswalks.iter().any(|c| point_in_polygon(p, c))
            })
        });
        if on_crossing {
            tags.push(SceneTag::PedestrianCrossing);
        }
        if agents.iter().any(|a| a.class == AgentClass::Cyclist) {
            tags.push(SceneTag::Cyclist);
        }
        tags.sort_unstable();
        let mut scene = Scene {
            // The recording's timestamp of t identifies the scene (and seeds rendered sensor noise).
            id: self.time(k).max(0) as u64,
            layout: if in_junction {
                Layout::Intersection
            } else {
                Layout::Straight
            },
            ego,
            agents,
            map,
            route,
            tags,
        };
        scene.quantize();
        scene.validate().map_err(|e| e.to_string())?;
        Ok(scene)
    }

    /// Every candidate step (0, `every`, 2·`every`, …) and its scene or the reason it has none.
    pub fn scenes(&self, opts: &SceneOptions) -> Vec<(usize, Result<Scene, String>)> {
        (0..self.grid.steps)
            .step_by(opts.every.max(1))
            .map(|k| (k, self.scene_at(k, opts)))
            .collect()
    }

    /// The grid step nearest to timestamp `t_ns`, if within half a step.
    pub fn step_at(&self, t_ns: i64) -> Option<usize> {
        let rel = t_ns - self.grid.start_ns;
        let k = (rel as f64 / self.grid.dt_ns as f64).round();
        (k >= 0.0 && (k as usize) < self.grid.steps && (rel - k as i64 * self.grid.dt_ns).abs() * 2 <= self.grid.dt_ns)
            .then_some(k as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_standing_car_is_held_still_and_a_moving_one_gets_its_speed() {
        let jitter: Vec<Pose2> = (0..20)
            .map(|k| Pose2::new(5.0 + 0.05 * (k % 3) as f64, 1.0, 0.2))
            .collect();
        let parked = ObjectTrack::new(1, AgentClass::Vehicle, [4.0, 2.0, 1.5], 3, &jitter, 0.1);
        assert!(parked.body.is_static);
        assert!(parked
            .states
            .iter()
            .all(|s| s.velocity == [0.0, 0.0] && (s.pose.x - 5.05).abs() < 0.02));
        let moving: Vec<Pose2> = (0..20).map(|k| Pose2::new(0.8 * k as f64, 0.0, 0.0)).collect();
        let car = ObjectTrack::new(2, AgentClass::Vehicle, [4.0, 2.0, 1.5], 0, &moving, 0.1);
        assert!(!car.body.is_static);
        assert!(car.states.iter().all(|s| (s.velocity[0] - 8.0).abs() < 1e-9));
        // A pedestrian standing still is still a pedestrian that may walk off: not static.
        let ped = ObjectTrack::new(3, AgentClass::Pedestrian, [0.7, 0.7, 1.8], 0, &jitter, 0.1);
        assert!(!ped.body.is_static);
        assert_eq!(car.state(19).map(|s| s.pose.x), Some(0.8 * 19.0));
        assert!(parked.state(2).is_none() && parked.state(23).is_none());
    }
}
