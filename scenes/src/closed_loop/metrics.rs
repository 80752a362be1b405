//! nuPlan's closed-loop score of an episode:
//!
//! score = NC · DAC · DDC · MP · (5·TTC + 5·EP + 4·SL + 2·C) / 16
//!
//! - NC, DAC, TTC: the PDM scorer's rules on the whole drive (`drive`): at-fault collisions (1,
//!   ½ with a static object, 0), every footprint corner on the drivable area, no time-to-
//!   collision infraction under 0.9 s at any tick.
//! - DDC, driving-direction compliance: the worst progress against the direction of the lane
//!   the ego's centre is in, over any 1 s: ≤ 2 m → 1, ≤ 6 m → ½, more → 0 (nuPlan's
//!   thresholds).
//! - EP, progress along the route relative to the expert: the ego's box-centre progress over
//!   the expert's in its log, at most 1 (1 when the expert made under 5 m); MP, making
//!   progress: EP ≥ 0.2.
//! - SL, speed-limit compliance: 1 − Σ overspeed·dt / (2.23 m/s · duration), at least 0
//!   (nuPlan's), the limit that of the lane the ego's centre is in.
//! - C, comfort: the PDM scorer's six limits in every 4 s window of the drive, starting every
//!   0.5 s (NAVSIM's filters read a plan of 4 s; over the whole drive they would smooth a
//!   15 s episode into a parabola).

use super::drive::Drive;
use super::record::Episode;
use crate::error::SceneError;
use crate::geometry::{point_in_polygon, Path, P2};
use crate::scene::{Scene, SCENE_DT};
use crate::score::{comfort_checks, lane_polygon, PlanState};
use serde::{Deserialize, Serialize};

/// nuPlan's overspeed that loses the whole speed-limit score over an episode (m/s).
const MAX_OVERSPEED: f64 = 2.23;
/// Wrong-way progress over 1 s that halves and that zeroes the direction score (m).
const WRONG_WAY_HALF: f64 = 2.0;
const WRONG_WAY_ZERO: f64 = 6.0;
/// Expert progress under which EP is 1 (the PDM scorer's threshold, m).
const PROGRESS_THRESHOLD: f64 = 5.0;
const MIN_PROGRESS_RATIO: f64 = 0.2;
/// Comfort windows: 41 states (4 s), starting every 5 ticks.
const COMFORT_WINDOW: usize = 41;
const COMFORT_STRIDE: usize = 5;
/// The names of the PDM scorer's comfort checks, in its order.
pub const COMFORT_NAMES: [&str; 6] = ["lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// No at-fault collision: 1, ½ (a static object), 0.
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    /// The worst progress against the lane's direction over 1 s (m).
    pub wrong_way: f64,
    pub making_progress: f64,
    /// Box-centre progress along the route (m), the expert's, and EP.
    pub progress: f64,
    pub expert_progress: f64,
    pub ep: f64,
    pub ttc: f64,
    pub speed_limit: f64,
    /// The largest speed over the limit (m/s).
    pub max_overspeed: f64,
    pub comfort: f64,
    /// The comfort limits broken in some window.
    pub comfort_broken: Vec<String>,
    pub score: f64,
    /// Seconds after the start of the first at-fault collision, time-to-collision
    /// infraction and excursion off the drivable area.
    pub collision_time: Option<f64>,
    pub ttc_time: Option<f64>,
    pub off_road_time: Option<f64>,
}

/// The lanes of a map as areas with their centrelines.
struct Lanes {
    lanes: Vec<(Path, Vec<P2>, f64)>,
}

impl Lanes {
    fn new(scene: &Scene) -> Lanes {
        Lanes {
            lanes: scene
                .map
                .lanes
                .iter()
                .map(|l| {
                    (
                        Path::new(&l.centerline),
                        lane_polygon(&l.centerline, l.width),
                        l.speed_limit,
                    )
                })
                .collect(),
        }
    }

    fn containing(&self, p: P2) -> impl Iterator<Item = &(Path, Vec<P2>, f64)> {
        self.lanes.iter().filter(move |(_, poly, _)| point_in_polygon(p, poly))
    }
}

/// The ego's box centre at each tick.
fn centres(episode: &Episode, scene: &Scene) -> Vec<P2> {
    let v = scene.ego.vehicle;
    episode
        .ego
        .iter()
        .map(|s| {
            let c = v.center(&s.pose);
            [c.x, c.y]
        })
        .collect()
}

/// The worst progress against the lane's direction over any 1 s (m, ≥ 0).
fn wrong_way(centres: &[P2], lanes: &Lanes) -> f64 {
    // Per tick, the progress along the lane the centre is in (the most favourable of several).
    let steps: Vec<f64> = centres
        .windows(2)
        .map(|w| {
            lanes
                .containing(w[0])
                .map(|(path, _, _)| path.project(w[1]).0 - path.project(w[0]).0)
                .fold(None, |best: Option<f64>, d| Some(best.map_or(d, |b| b.max(d))))
                .unwrap_or(0.0)
        })
        .collect();
    let second = (1.0 / SCENE_DT).round() as usize;
    let worst = if steps.len() <= second {
        steps.iter().sum::<f64>()
    } else {
        steps
            .windows(second)
            .map(|w| w.iter().sum::<f64>())
            .fold(f64::INFINITY, f64::min)
    };
    (-worst).max(0.0)
}

/// Speed-limit compliance and the largest overspeed.
fn speed_limit(episode: &Episode, centres: &[P2], lanes: &Lanes) -> (f64, f64) {
    let over: Vec<f64> = episode
        .ego
        .iter()
        .zip(centres)
        .map(|(s, c)| {
            let limit = lanes.containing(*c).map(|l| l.2).fold(f64::NEG_INFINITY, f64::max);
            if limit.is_finite() {
                (s.speed() - limit).max(0.0)
            } else {
                0.0
            }
        })
        .collect();
    let duration = episode.seconds().max(SCENE_DT);
    let loss = over.iter().sum::<f64>() * SCENE_DT / (MAX_OVERSPEED * duration);
    ((1.0 - loss).max(0.0), over.iter().copied().fold(0.0, f64::max))
}

/// Which of the six comfort limits hold in every window.
fn comfort(states: &[PlanState]) -> [bool; 6] {
    let n = states.len();
    let starts: Vec<usize> = if n <= COMFORT_WINDOW {
        vec![0]
    } else {
        (0..=n - COMFORT_WINDOW).step_by(COMFORT_STRIDE).collect()
    };
    let mut held = [true; 6];
    for s in starts {
        let checks = comfort_checks(&states[s..(s + COMFORT_WINDOW).min(n)], SCENE_DT);
        for (h, c) in held.iter_mut().zip(checks) {
            *h &= c;
        }
    }
    held
}

/// The closed-loop metrics of `episode` on the map and route of `base`, its progress measured
/// against the expert's `expert` log.
pub fn metrics(episode: &Episode, base: &Scene, expert: &Episode) -> Result<EpisodeMetrics, SceneError> {
    let drive = Drive::new(episode, base);
    let raw = drive.raw()?;
    let expert_progress = Drive::new(expert, base).raw()?.progress;
    let lanes = Lanes::new(base);
    let centres = centres(episode, base);
    let wrong = wrong_way(&centres, &lanes);
    let ddc = if wrong <= WRONG_WAY_HALF {
        1.0
    } else if wrong <= WRONG_WAY_ZERO {
        0.5
    } else {
        0.0
    };
    let ep = if expert_progress < PROGRESS_THRESHOLD {
        1.0
    } else {
        (raw.progress / expert_progress).clamp(0.0, 1.0)
    };
    let making_progress = if ep >= MIN_PROGRESS_RATIO { 1.0 } else { 0.0 };
    let (sl, max_overspeed) = speed_limit(episode, &centres, &lanes);
    let held = comfort(&drive.states()?);
    let c = if held.iter().all(|&h| h) { 1.0 } else { 0.0 };
    let weighted = (5.0 * raw.ttc + 5.0 * ep + 4.0 * sl + 2.0 * c) / 16.0;
    Ok(EpisodeMetrics {
        nc: raw.nc,
        dac: raw.dac,
        ddc,
        wrong_way: wrong,
        making_progress,
        progress: raw.progress,
        expert_progress,
        ep,
        ttc: raw.ttc,
        speed_limit: sl,
        max_overspeed,
        comfort: c,
        comfort_broken: COMFORT_NAMES
            .iter()
            .zip(held)
            .filter(|(_, h)| !h)
            .map(|(n, _)| n.to_string())
            .collect(),
        score: raw.nc * raw.dac * ddc * making_progress * weighted,
        collision_time: raw.collision_time,
        ttc_time: raw.ttc_time,
        off_road_time: raw.off_road_time,
    })
}
