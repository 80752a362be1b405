//! The closed loop itself: the world steps at 10 Hz, the planner is called every
//! `replan_every` ticks with the scene of the present, the ego executes the plan between calls,
//! and the other road users react to it or replay the log.
//!
//! The log is the world continued from the start with its own expert driving the ego (a vehicle
//! of the simulation, as in the generator): the non-reactive road users replay it, and the
//! expert's progress in it is what the planner's is measured against.

use super::ending::{first_end, route_end, EndRules};
use super::error::ClosedLoopError;
use super::execute::controls;
use super::observe::observe;
use super::planner::{PlanCall, Planner};
use super::record::{AgentMode, Episode, EpisodeEnd, PlanRecord, RoadUser};
use super::start::EpisodeStart;
use crate::geometry::Path;
use crate::scene::{TrackState, SCENE_DT};
use crate::traffic::{Simulation, Vehicle};
use serde::{Deserialize, Serialize};
use std::time::Instant;
use tisa_core::kinematics::Action;
use tisa_core::{Pose2, Trajectory, VehicleParams};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeConfig {
    /// Simulated seconds (15 by default).
    pub duration: f64,
    /// Ticks of 0.1 s between two planner calls (5: every 0.5 s).
    pub replan_every: usize,
    pub agents: AgentMode,
    pub end: EndRules,
}

impl Default for EpisodeConfig {
    fn default() -> Self {
        EpisodeConfig {
            duration: 15.0,
            replan_every: 5,
            agents: AgentMode::Reactive,
            end: EndRules::default(),
        }
    }
}

impl EpisodeConfig {
    pub fn ticks(&self) -> usize {
        (self.duration / SCENE_DT).round() as usize
    }
}

/// Wall-clock seconds spent in each part of an episode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Timing {
    /// The world alone: simulating the log (all road users and the expert) for its ticks.
    pub log_s: f64,
    pub log_ticks: usize,
    /// The episode's world: stepping, building what the planner sees, executing, judging.
    pub world_s: f64,
    /// Inside the planner's calls.
    pub planner_s: f64,
    pub planner_calls: usize,
}

/// An episode with the expert's log beside it.
#[derive(Debug, Clone)]
pub struct Run {
    pub episode: Episode,
    /// The log, up to the route's end where the expert got there.
    pub expert: Episode,
    pub timing: Timing,
}

/// The arc length of the box centre of a vehicle with rear axle at `pose` along `route`.
fn route_arc(route: &Path, vehicle: &VehicleParams, pose: &Pose2) -> f64 {
    let c = vehicle.center(pose);
    route.project([c.x, c.y]).0
}

/// Appends the simulation's present to the tracks and the episode.
fn record(sim: &Simulation, start: &EpisodeStart, tracks: &mut [Vec<TrackState>], episode: &mut Episode) {
    for (t, v) in tracks.iter_mut().zip(&sim.vehicles) {
        t.push(if v.is_ego { v.track_state() } else { v.center_state() });
    }
    let ego = tracks[0][tracks[0].len() - 1];
    episode.ego.push(ego);
    episode
        .ego_arc
        .push(route_arc(&start.route, &start.scene.ego.vehicle, &ego.pose));
    for (u, t) in episode.road_users.iter_mut().zip(&tracks[1..]) {
        u.states.push(t[t.len() - 1]);
    }
}

/// An episode of the start's present, nothing simulated yet.
fn begin(start: &EpisodeStart, planner: String, agents: AgentMode) -> Episode {
    let road_users = start
        .sim
        .vehicles
        .iter()
        .zip(&start.past)
        .skip(1)
        .map(|(v, past)| RoadUser {
            body: v.body(),
            states: past.last().copied().into_iter().collect(),
        })
        .collect();
    let ego = start.past[0]
        .last()
        .copied()
        .unwrap_or_else(|| start.sim.vehicles[0].track_state());
    Episode {
        id: start.scene.id,
        planner,
        agents,
        ego: vec![ego],
        ego_arc: vec![route_arc(&start.route, &start.scene.ego.vehicle, &ego.pose)],
        road_users,
        plans: vec![],
        end: EpisodeEnd::Completed,
    }
}

/// The world continued for `ticks` with its expert driving: the log.
pub fn simulate_log(start: &EpisodeStart, ticks: usize) -> Episode {
    let mut sim = start.sim.clone();
    let mut tracks: Vec<Vec<TrackState>> = start
        .past
        .iter()
        .map(|p| p.last().copied().into_iter().collect())
        .collect();
    let mut log = begin(start, "expert".into(), AgentMode::Reactive);
    for _ in 0..ticks {
        sim.step();
        record(&sim, start, &mut tracks, &mut log);
    }
    log
}

/// The ego handed to the planner: from now on it applies the actions it is given, and none
/// of the expert's manoeuvres in progress.
fn take_control(ego: &mut Vehicle) {
    if let Some(driver) = ego.driver_mut() {
        driver.control = Some(Action::default());
        driver.nudge = None;
        driver.wait_back.clear();
        driver.lane_change = None;
        driver.forced_change = None;
        driver.brake = None;
    }
}

fn plan_record(tick: usize, ego: &Pose2, plan: &Trajectory) -> PlanRecord {
    PlanRecord {
        tick,
        times: plan.timestamps.clone(),
        poses: plan.poses.iter().map(|p| ego.compose(p)).collect(),
        speeds: plan.speeds.clone(),
    }
}

/// Drives `planner` through the world from `start` for `cfg.duration`, or until the episode
/// ends (`ending`).
pub fn run(start: &EpisodeStart, planner: &mut dyn Planner, cfg: &EpisodeConfig) -> Result<Run, ClosedLoopError> {
    if cfg.replan_every == 0 {
        return Err(ClosedLoopError::Setup("replan_every must be at least 1 tick".into()));
    }
    let ticks = cfg.ticks();
    let route_length = start.route.length();
    let clock = Instant::now();
    let log = simulate_log(start, ticks);
    let log_s = clock.elapsed().as_secs_f64();
    // The expert's reference drive stops only where the map does: its own collisions and
    // excursions are scored, not cut off (they would shorten the progress it is measured by).
    let mut expert = log.clone();
    expert.agents = cfg.agents;
    if let Some(tick) = route_end(&expert, &start.scene, route_length, &cfg.end, 0) {
        expert.truncate(tick);
        expert.end = EpisodeEnd::RouteEnd { tick };
    }

    let clock = Instant::now();
    let mut sim = start.sim.clone();
    take_control(&mut sim.vehicles[0]);
    if cfg.agents == AgentMode::NonReactive {
        let others = sim.vehicles.iter_mut().zip(&start.past).skip(1);
        for ((v, past), logged) in others.zip(&log.road_users) {
            // Indexed by the simulation's step, which counts from the generator's start.
            v.replay(past.iter().chain(&logged.states[1..]).copied().collect());
        }
    }
    let name = planner.name();
    let mut tracks = start.past.clone();
    let mut episode = begin(start, name.clone(), cfg.agents);
    let mut actions: Vec<Action> = vec![];
    let mut timing = Timing {
        log_s,
        log_ticks: ticks,
        ..Timing::default()
    };
    let mut checked_from = 0;
    for tick in 0..ticks {
        if tick % cfg.replan_every == 0 {
            let scene = observe(start, &sim, &tracks, tick);
            let failed = |reason: String| ClosedLoopError::Planner {
                planner: name.clone(),
                id: start.scene.id,
                tick,
                reason,
            };
            let call = PlanCall {
                episode: start.scene.id,
                index: timing.planner_calls,
                tick,
            };
            let asked = Instant::now();
            let plan = planner.plan(&scene, call).map_err(|e| failed(e.to_string()))?;
            timing.planner_s += asked.elapsed().as_secs_f64();
            timing.planner_calls += 1;
            actions = controls(&plan, scene.ego.velocity[0], cfg.replan_every).map_err(failed)?;
            episode.plans.push(plan_record(tick, &scene.ego.pose, &plan));
        }
        if let Some(ego) = sim.vehicles[0].driver_mut() {
            ego.control = Some(actions[tick % cfg.replan_every]);
        }
        sim.step();
        record(&sim, start, &mut tracks, &mut episode);
        let done = tick + 1;
        if done % cfg.replan_every == 0 || done == ticks {
            let end = first_end(
                &episode,
                &start.scene,
                route_length,
                &log.ego_arc,
                &cfg.end,
                checked_from,
            )?;
            if let Some(end) = end {
                if let Some(t) = end.tick() {
                    episode.truncate(t);
                }
                episode.end = end;
                break;
            }
            checked_from = done + 1;
        }
    }
    timing.world_s = clock.elapsed().as_secs_f64() - timing.planner_s;
    Ok(Run {
        episode,
        expert,
        timing,
    })
}
