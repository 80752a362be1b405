//! The PDM score of NAVSIM v1.1, re-implemented from its rules
//! (`navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py`):
//!
//! PDMS = NC · DAC · (5·TTC + 5·EP + 2·C) / 12 on the plan at 0.1 s over 4 s (41 states).
//!
//! - NC: collisions with the agents' boxes at each state (vehicles, pedestrians and cyclists are
//!   agents alike, as NAVSIM's `AGENT_TYPES`, each with its own box). Not at fault (and the track ignored
//!   from then on): ego stopped (≤ 0.05 m/s), the track hit from behind, a lateral hit while
//!   the ego is inside one lane and on the drivable area. At fault: a stopped track (static
//!   objects always count as stopped), the ego's front bumper, a lateral hit when the ego spans
//!   several lanes or leaves the drivable area. At fault with an agent → 0, with a static
//!   object → ½.
//! - DAC: every footprint corner in some drivable polygon at every state.
//! - TTC: the footprint pushed forward at its speed for 0, 0.3, 0.6, 0.9 s against the agents
//!   at those later times; a hit counts when the track is ahead (within 30°), or, when the ego
//!   spans lanes, is off-road or in a junction, when the track is not behind (beyond 150°);
//!   other hits ignore the track from then on. Ego slower than 5 mm/s is skipped.
//! - EP: centreline progress of the box centre × NC·DAC, divided by the larger of itself and
//!   PDM-Closed's; 1 when that maximum is ≤ 5 m (0 if the multiplier is 0).
//! - C: the six comfort limits on Savitzky–Golay-filtered signals, windows and orders as NAVSIM.
//!
//! Differences from NAVSIM, because the world lacks the thing: no traffic lights (no red-light
//! polygons); the driving-direction metric has weight 0 in v1.1 and is not computed; the plan is
//! interpolated to 0.1 s instead of being tracked by NAVSIM's LQR controller and bicycle model
//! (accelerations are the plan's own finite differences).

use crate::error::SceneError;
use crate::geometry::{box_corners, point_in_polygon, quads_overlap, segment_intersection, Path, P2};
use crate::raster::to_ego;
use crate::savgol::{round8, savgol_filter};
use crate::scene::{AgentClass, Scene, TrackState, SCENE_DT};
use serde::{Deserialize, Serialize};
use tisa_core::{Pose2, Trajectory, VehicleParams};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PdmConfig {
    pub progress_weight: f64,
    pub ttc_weight: f64,
    pub comfort_weight: f64,
    pub progress_distance_threshold: f64,
    /// Ego speed under which TTC is not checked (m/s).
    pub ttc_stopped_speed: f64,
    /// Ego and track speed under which a collision counts as "stopped" (m/s).
    pub collision_stopped_speed: f64,
    /// Plan horizon (s) and spacing (s): 4 s at 0.1 s gives 41 states.
    pub horizon: f64,
    pub dt: f64,
    /// The PDM-Closed that normalises EP: NAVSIM's (constant-velocity forecasts), or the
    /// oracle that sees the agents' true futures (this project's reference before).
    #[serde(default)]
    pub reference: crate::forecast::Forecast,
}

impl Default for PdmConfig {
    fn default() -> Self {
        PdmConfig {
            progress_weight: 5.0,
            ttc_weight: 5.0,
            comfort_weight: 2.0,
            progress_distance_threshold: 5.0,
            ttc_stopped_speed: 5e-3,
            collision_stopped_speed: 5e-2,
            horizon: 4.0,
            dt: SCENE_DT,
            reference: crate::forecast::Forecast::ConstantVelocity,
        }
    }
}

/// NAVSIM's comfort limits.
pub const MAX_ABS_JERK: f64 = 8.37;
pub const MAX_ABS_LAT_ACCEL: f64 = 4.89;
pub const MAX_LON_ACCEL: f64 = 2.40;
pub const MIN_LON_ACCEL: f64 = -4.05;
pub const MAX_ABS_YAW_ACCEL: f64 = 1.93;
pub const MAX_ABS_LON_JERK: f64 = 4.13;
pub const MAX_ABS_YAW_RATE: f64 = 0.95;

/// The per-scene result of one plan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PdmResult {
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub ep: f64,
    pub comfort: f64,
    pub pdms: f64,
    /// Raw centreline progress (m) and PDM-Closed's (× its multiplier), the EP normaliser.
    pub progress: f64,
    pub reference_progress: f64,
    /// Time of the first at-fault collision and the first TTC infraction (s), if any.
    pub collision_time: Option<f64>,
    pub ttc_time: Option<f64>,
    /// Which comfort limits held: lon accel, lat accel, jerk, lon jerk, yaw accel, yaw rate.
    pub comfort_checks: [bool; 6],
}

/// Sub-metrics before EP normalisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawMetrics {
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub comfort_checks: [bool; 6],
    pub progress: f64,
    pub collision_time: Option<f64>,
    pub ttc_time: Option<f64>,
    /// Index in the scene's `agents` of the first at-fault collision's road user.
    pub collision_agent: Option<usize>,
    /// Time of the first state with a footprint corner off the drivable area (s), if any.
    pub off_road_time: Option<f64>,
}

impl RawMetrics {
    pub fn multiplier(&self) -> f64 {
        self.nc * self.dac
    }
    pub fn comfort(&self) -> f64 {
        if self.comfort_checks.iter().all(|&c| c) {
            1.0
        } else {
            0.0
        }
    }
}

#[derive(Debug, Clone)]
struct Poly {
    pts: Vec<P2>,
    lo: P2,
    hi: P2,
}

impl Poly {
    fn new(pts: Vec<P2>) -> Poly {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in &pts {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Poly { pts, lo, hi }
    }
    fn contains(&self, p: P2) -> bool {
        p[0] >= self.lo[0]
            && p[0] <= self.hi[0]
            && p[1] >= self.lo[1]
            && p[1] <= self.hi[1]
            && point_in_polygon(p, &self.pts)
    }
}

#[derive(Debug, Clone, Copy)]
struct Frame {
    quad: [P2; 4],
    center: P2,
    lo: P2,
    hi: P2,
}

fn frame(quad: [P2; 4]) -> Frame {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in &quad {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let center = [
        0.25 * quad.iter().map(|p| p[0]).sum::<f64>(),
        0.25 * quad.iter().map(|p| p[1]).sum::<f64>(),
    ];
    Frame { quad, center, lo, hi }
}

fn boxes_touch(a: &Frame, b: &Frame) -> bool {
    a.lo[0] <= b.hi[0]
        && b.lo[0] <= a.hi[0]
        && a.lo[1] <= b.hi[1]
        && b.lo[1] <= a.hi[1]
        && quads_overlap(&a.quad, &b.quad)
}

#[derive(Debug, Clone)]
struct Track {
    /// Index in the scene's `agents`.
    index: usize,
    /// An agent (vehicle, pedestrian, cyclist) rather than a static object.
    agent: bool,
    /// Whether the track counts as stopped at each frame: NAVSIM's `is_track_stopped` on the
    /// state at t for every frame, or each frame's own state for a closed-loop drive.
    stopped: Vec<bool>,
    frames: Vec<Frame>,
}

/// How the scorer reads the road users' tracks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TrackReading {
    /// NAVSIM's open-loop PDM score: a track is stopped or not as it is at t, and tracks
    /// further than 150 m at t are left out.
    AtT,
    /// A closed-loop drive (nuPlan's at-fault rule): stopped as the track is at the moment of
    /// the contact, and every track counts.
    AtEachState,
}

/// The plan's footprint at each state, what the metrics test it against.
struct Footprints {
    corners: Vec<[P2; 4]>,
    frames: Vec<Frame>,
    off_road: Vec<bool>,
    /// Whether it spans several lanes, worked out where a rule asks (it is the costly test).
    multiple: Vec<Option<bool>>,
}

impl Footprints {
    fn of(scorer: &SceneScorer, states: &[PlanState]) -> Footprints {
        let corners: Vec<[P2; 4]> = states
            .iter()
            .map(|s| scorer.vehicle.corners(&s.pose).map(|p| [p.x, p.y]))
            .collect();
        Footprints {
            frames: corners.iter().map(|c| frame(*c)).collect(),
            off_road: corners.iter().map(|c| scorer.off_road(c)).collect(),
            multiple: vec![None; corners.len()],
            corners,
        }
    }

    fn multiple_lanes(&mut self, scorer: &SceneScorer, i: usize) -> bool {
        let corners = &self.corners[i];
        *self.multiple[i].get_or_insert_with(|| scorer.multiple_lanes(corners))
    }
}

/// The plan's at-fault collisions: the worst NC and the first one's time and road user.
#[derive(Debug, Clone, Copy)]
struct Collision {
    nc: f64,
    time: f64,
    agent: usize,
}

/// One ego state of the plan, in the frame of t.
#[derive(Debug, Clone, Copy, Default)]
pub struct PlanState {
    pub pose: Pose2,
    pub speed: f64,
    pub accel_x: f64,
    pub accel_y: f64,
}

/// A scene prepared for scoring many plans: agents' boxes over time, map polygons and the
/// route centreline in the frame of t, and PDM-Closed's progress.
#[derive(Debug, Clone)]
pub struct SceneScorer {
    cfg: PdmConfig,
    vehicle: VehicleParams,
    ego_speed: f64,
    tracks: Vec<Track>,
    drivable: Vec<Poly>,
    lanes: Vec<(u32, Poly)>,
    intersections: Vec<Poly>,
    centerline: Path,
    /// PDM-Closed's progress × multiplier; `None` while scoring PDM-Closed's own proposals.
    reference_progress: Option<f64>,
    reference: Option<Trajectory>,
}

/// A lane's area: its centreline ± half its width.
pub(crate) fn lane_polygon(center: &[P2], width: f64) -> Vec<P2> {
    let mut left = crate::geometry::offset_polyline(center, width / 2.0);
    let mut right = crate::geometry::offset_polyline(center, -width / 2.0);
    right.reverse();
    left.append(&mut right);
    left
}

/// The angle between the ego heading and the direction to `p` (NaN when `p` is at the ego).
fn relative_angle(ego: &Pose2, p: P2) -> f64 {
    let (dx, dy) = (p[0] - ego.x, p[1] - ego.y);
    let n = dx.hypot(dy);
    let dot = (ego.heading.cos() * dx + ego.heading.sin() * dy) / n;
    dot.clamp(-1.0, 1.0).acos()
}

fn is_ahead(ego: &Pose2, p: P2) -> bool {
    relative_angle(ego, p) < 30f64.to_radians()
}

fn is_behind(ego: &Pose2, p: P2) -> bool {
    relative_angle(ego, p) > 150f64.to_radians()
}

fn segment_hits_quad(a: P2, b: P2, q: &[P2; 4]) -> bool {
    point_in_polygon(a, q)
        || point_in_polygon(b, q)
        || (0..4).any(|i| segment_intersection(a, b, q[i], q[(i + 1) % 4]).is_some())
}

impl SceneScorer {
    /// The scorer with `plan` as the EP normaliser: PDM-Closed's plan, made outside the scorer
    /// (`crate::pdm_score`), as NAVSIM passes PDM-Closed's proposals in.
    pub fn with_reference(mut self, plan: Trajectory) -> Result<SceneScorer, SceneError> {
        let raw = self.raw(&plan)?;
        self.reference_progress = Some(raw.progress * raw.multiplier());
        self.reference = Some(plan);
        Ok(self)
    }

    /// Prepares `scene` without a PDM-Closed reference (EP is then normalised by the plan's
    /// own progress alone).
    pub fn without_reference(scene: &Scene, cfg: &PdmConfig) -> Result<SceneScorer, SceneError> {
        SceneScorer::prepared(scene, cfg, TrackReading::AtT)
    }

    /// Prepares a closed-loop drive for scoring the ego's executed path: `scene` holds the ego
    /// at the drive's start and the road users' executed states as their futures. The at-fault
    /// rules are the PDM score's, with a track stopped or not as it is at the moment of the
    /// contact (as nuPlan's closed-loop metric reads it), and no track left out for its
    /// distance at the start.
    pub fn for_drive(scene: &Scene, cfg: &PdmConfig) -> Result<SceneScorer, SceneError> {
        SceneScorer::prepared(scene, cfg, TrackReading::AtEachState)
    }

    fn prepared(scene: &Scene, cfg: &PdmConfig, reading: TrackReading) -> Result<SceneScorer, SceneError> {
        scene.validate()?;
        if !(cfg.dt > 0.0 && cfg.horizon >= cfg.dt) {
            return Err(SceneError::Config("PDM horizon and dt must be positive".into()));
        }
        let ego = scene.ego.pose;
        let n_obs = ((cfg.horizon + 1.0) / cfg.dt).round() as usize + 1;
        let stride = (cfg.dt / SCENE_DT).round().max(1.0) as i64;
        let mut tracks = vec![];
        for (index, a) in scene.agents.iter().enumerate() {
            let first = ego.relative(&a.state.pose);
            if reading == TrackReading::AtT && first.x.hypot(first.y) > 150.0 {
                continue;
            }
            let states: Vec<TrackState> = (0..n_obs).map(|k| a.state_at(k as i64 * stride)).collect();
            let frames = states
                .iter()
                .map(|s| frame(box_corners(&ego.relative(&s.pose), a.length, a.width)))
                .collect();
            let agent = a.class != AgentClass::StaticObject;
            let is_stopped = |s: &TrackState| !agent || s.speed() <= cfg.collision_stopped_speed;
            let stopped = match reading {
                TrackReading::AtT => vec![is_stopped(&a.state); n_obs],
                TrackReading::AtEachState => states.iter().map(is_stopped).collect(),
            };
            tracks.push(Track {
                index,
                agent,
                stopped,
                frames,
            });
        }
        let drivable = scene.map.drivable.iter().map(|p| Poly::new(to_ego(&ego, p))).collect();
        let intersections = scene
            .map
            .intersections
            .iter()
            .map(|p| Poly::new(to_ego(&ego, p)))
            .collect();
        let lanes = scene
            .map
            .lanes
            .iter()
            .map(|l| (l.id, Poly::new(lane_polygon(&to_ego(&ego, &l.centerline), l.width))))
            .collect();
        let route = scene.route_centerline();
        let centerline = if route.len() >= 2 {
            Path::new(&to_ego(&ego, &route))
        } else {
            Path::new(&[[0.0, 0.0], [1000.0, 0.0]])
        };
        Ok(SceneScorer {
            cfg: cfg.clone(),
            vehicle: scene.ego.vehicle,
            ego_speed: scene.ego.velocity[0].hypot(scene.ego.velocity[1]),
            tracks,
            drivable,
            lanes,
            intersections,
            centerline,
            reference_progress: None,
            reference: None,
        })
    }

    /// The EP normaliser's plan, when given with [`SceneScorer::with_reference`].
    pub fn reference(&self) -> Option<&Trajectory> {
        self.reference.as_ref()
    }

    /// Which PDM-Closed the reference is.
    pub fn reference_forecast(&self) -> crate::forecast::Forecast {
        self.cfg.reference
    }

    pub fn centerline(&self) -> &Path {
        &self.centerline
    }

    pub fn ego_speed(&self) -> f64 {
        self.ego_speed
    }

    pub fn vehicle(&self) -> VehicleParams {
        self.vehicle
    }

    fn steps(&self) -> usize {
        (self.cfg.horizon / self.cfg.dt).round() as usize
    }

    /// The plan at the scorer's spacing from the ego's state at t, over its horizon
    /// ([`plan_states`]).
    pub fn plan_states(&self, traj: &Trajectory) -> Result<Vec<PlanState>, SceneError> {
        plan_states(traj, self.ego_speed, self.cfg.dt, self.steps() + 1)
    }

    fn off_road(&self, corners: &[P2; 4]) -> bool {
        corners.iter().any(|c| !self.drivable.iter().any(|p| p.contains(*c)))
    }

    /// NAVSIM's "multiple lanes": corners in more than one lane polygon, and no lane holding all four.
    fn multiple_lanes(&self, corners: &[P2; 4]) -> bool {
        let mut touched = 0;
        for (_, lane) in &self.lanes {
            let inside = corners.iter().filter(|c| lane.contains(**c)).count();
            if inside == 4 {
                return false;
            }
            if inside > 0 {
                touched += 1;
            }
        }
        touched > 1
    }

    fn in_intersection(&self, p: P2) -> bool {
        self.intersections.iter().any(|poly| poly.contains(p))
    }

    /// All sub-metrics of one plan, EP not yet normalised.
    pub fn raw(&self, traj: &Trajectory) -> Result<RawMetrics, SceneError> {
        let states = self.plan_states(traj)?;
        Ok(self.raw_states(&states))
    }

    pub fn raw_states(&self, states: &[PlanState]) -> RawMetrics {
        let mut footprints = Footprints::of(self, states);
        let collision = self.at_fault_collision(states, &mut footprints);
        let off_road_time = footprints
            .off_road
            .iter()
            .position(|&o| o)
            .map(|i| i as f64 * self.cfg.dt);
        let dac = if off_road_time.is_some() { 0.0 } else { 1.0 };
        let ttc_time = self.ttc_infraction(states, &mut footprints);
        RawMetrics {
            nc: collision.map_or(1.0, |c| c.nc),
            dac,
            ttc: if ttc_time.is_some() { 0.0 } else { 1.0 },
            comfort_checks: comfort_checks(states, self.cfg.dt),
            progress: self.progress(states),
            collision_time: collision.map(|c| c.time),
            ttc_time,
            collision_agent: collision.map(|c| c.agent),
            off_road_time,
        }
    }

    /// The at-fault collisions (NAVSIM's rules): the worst (0 with an agent, 0.5 with a static
    /// object) and the first one's time and road user. A track touched without fault is not
    /// looked at again.
    fn at_fault_collision(&self, states: &[PlanState], fp: &mut Footprints) -> Option<Collision> {
        let mut found: Option<Collision> = None;
        let mut ignored = vec![false; self.tracks.len()];
        for (i, state) in states.iter().enumerate() {
            let rear_axle = state.pose;
            for (k, tr) in self.tracks.iter().enumerate() {
                if ignored[k] {
                    continue;
                }
                let Some(f) = tr.frames.get(i) else { continue };
                if !boxes_touch(&fp.frames[i], f) {
                    continue;
                }
                let at_fault = if state.speed <= self.cfg.collision_stopped_speed {
                    false // stopped ego
                } else if tr.stopped[i] {
                    true // stopped track
                } else if is_behind(&rear_axle, f.center) {
                    false // rear collision
                } else if segment_hits_quad(fp.corners[i][0], fp.corners[i][3], &f.quad) {
                    true // active front
                } else {
                    fp.off_road[i] || fp.multiple_lanes(self, i) // lateral
                };
                if at_fault {
                    let nc = if tr.agent { 0.0 } else { 0.5 };
                    let first = found.get_or_insert(Collision {
                        nc,
                        time: i as f64 * self.cfg.dt,
                        agent: tr.index,
                    });
                    first.nc = first.nc.min(nc);
                } else {
                    ignored[k] = true;
                }
            }
        }
        found
    }

    /// The time of the first time-to-collision infraction: the footprint moved on at its speed
    /// for 0.3, 0.6 or 0.9 s touches a track ahead (or not behind, where the ego is off the
    /// road, over several lanes or in a junction).
    fn ttc_infraction(&self, states: &[PlanState], fp: &mut Footprints) -> Option<f64> {
        let mut ignored = vec![false; self.tracks.len()];
        let dt = self.cfg.dt;
        for (i, s) in states.iter().enumerate() {
            if s.speed < self.cfg.ttc_stopped_speed {
                continue;
            }
            let (sin, cos) = s.pose.heading.sin_cos();
            for f_idx in [0usize, 3, 6, 9] {
                let shift = [cos * s.speed * f_idx as f64 * dt, sin * s.speed * f_idx as f64 * dt];
                let moved = frame(fp.corners[i].map(|c| [c[0] + shift[0], c[1] + shift[1]]));
                for (k, tr) in self.tracks.iter().enumerate() {
                    if ignored[k] {
                        continue;
                    }
                    let Some(f) = tr.frames.get(i + f_idx) else { continue };
                    if !boxes_touch(&moved, f) {
                        continue;
                    }
                    let p = [s.pose.x, s.pose.y];
                    let special = fp.off_road[i] || fp.multiple_lanes(self, i) || self.in_intersection(p);
                    if is_ahead(&s.pose, f.center) || (special && !is_behind(&s.pose, f.center)) {
                        return Some(i as f64 * dt);
                    }
                    ignored[k] = true;
                }
            }
        }
        None
    }

    /// Progress of the box centre along the centreline (projections clamped to its ends).
    fn progress(&self, states: &[PlanState]) -> f64 {
        let len = self.centerline.length();
        let proj = |s: &PlanState| {
            let c = self.vehicle.center(&s.pose);
            self.centerline.project([c.x, c.y]).0.clamp(0.0, len)
        };
        match (states.first(), states.last()) {
            (Some(first), Some(last)) => (proj(last) - proj(first)).max(0.0),
            _ => 0.0,
        }
    }

    /// EP and PDMS from the raw metrics, EP normalised by `max_progress` (the larger of this
    /// plan's and the reference's progress × multiplier).
    pub fn finish(&self, raw: &RawMetrics, max_progress: f64) -> PdmResult {
        let mult = raw.multiplier();
        let own = raw.progress * mult;
        let ep = if max_progress > self.cfg.progress_distance_threshold {
            own / max_progress
        } else if mult == 0.0 {
            0.0
        } else {
            1.0
        };
        let c = &self.cfg;
        let weighted = (c.ttc_weight * raw.ttc + c.progress_weight * ep + c.comfort_weight * raw.comfort())
            / (c.ttc_weight + c.progress_weight + c.comfort_weight);
        PdmResult {
            nc: raw.nc,
            dac: raw.dac,
            ttc: raw.ttc,
            ep,
            comfort: raw.comfort(),
            pdms: mult * weighted,
            progress: raw.progress,
            reference_progress: self.reference_progress.unwrap_or(0.0),
            collision_time: raw.collision_time,
            ttc_time: raw.ttc_time,
            comfort_checks: raw.comfort_checks,
        }
    }

    /// Scores one plan (in the frame of t) against the scene.
    pub fn score(&self, traj: &Trajectory) -> Result<PdmResult, SceneError> {
        let raw = self.raw(traj)?;
        let own = raw.progress * raw.multiplier();
        Ok(self.finish(&raw, own.max(self.reference_progress.unwrap_or(0.0))))
    }

    /// Scores many candidates; each is normalised against PDM-Closed alone, as NAVSIM scores
    /// each submission paired with PDM-Closed. The error names the first bad candidate.
    pub fn score_batch(&self, trajs: &[Trajectory]) -> Result<Vec<PdmResult>, SceneError> {
        trajs
            .iter()
            .enumerate()
            .map(|(i, t)| {
                self.score(t).map_err(|e| match e {
                    SceneError::Invalid { field, reason } => SceneError::Invalid {
                        field: format!("candidates[{i}].{field}"),
                        reason,
                    },
                    other => other,
                })
            })
            .collect()
    }
}

/// `n` states of `traj` at `dt` from the ego's state at t, speed `ego_speed` (prepended when the
/// plan starts after t, replacing its first state otherwise); times past the plan's end hold
/// its last state. Accelerations are the states' finite differences.
pub fn plan_states(traj: &Trajectory, ego_speed: f64, dt: f64, n: usize) -> Result<Vec<PlanState>, SceneError> {
    traj.validate().map_err(|reason| SceneError::Invalid {
        field: "trajectory".into(),
        reason,
    })?;
    if traj.is_empty() {
        return Err(SceneError::Invalid {
            field: "trajectory".into(),
            reason: "has no poses".into(),
        });
    }
    let mut t = traj.clone();
    t.actions.clear();
    if t.timestamps[0] < -1e-9 {
        return Err(SceneError::Invalid {
            field: "trajectory.timestamps".into(),
            reason: "must start at or after 0".into(),
        });
    }
    // The plan starts from the ego's actual state at t, as NAVSIM prepends it.
    if t.timestamps[0] > 1e-9 {
        t.timestamps.insert(0, 0.0);
        t.poses.insert(0, Pose2::default());
        t.speeds.insert(0, ego_speed);
    } else {
        t.poses[0] = Pose2::default();
        t.speeds[0] = ego_speed;
    }
    let r = t.resample(dt);
    let mut poses = r.poses;
    let mut speeds = r.speeds;
    poses.resize(n, *poses.last().unwrap_or(&Pose2::default()));
    speeds.resize(n, *speeds.last().unwrap_or(&0.0));
    poses.truncate(n);
    speeds.truncate(n);
    let states = (0..n)
        .map(|i| {
            let j = if i + 1 < n { i } else { i.saturating_sub(1) };
            let (a, b) = (j, (j + 1).min(n - 1));
            let ax = (speeds[b] - speeds[a]) / dt;
            let yaw_rate = tisa_core::se2::wrap_angle(poses[b].heading - poses[a].heading) / dt;
            PlanState {
                pose: poses[i],
                speed: speeds[i],
                accel_x: ax,
                accel_y: speeds[i] * yaw_rate,
            }
        })
        .collect();
    Ok(states)
}

/// NAVSIM's `ego_is_comfortable` on the plan states.
pub fn comfort_checks(states: &[PlanState], dt: f64) -> [bool; 6] {
    let n = states.len();
    if n < 3 {
        return [true; 6];
    }
    let within = |v: &[f64], lo: f64, hi: f64| v.iter().all(|&x| x > lo && x < hi);
    let ax: Vec<f64> = states.iter().map(|s| s.accel_x).collect();
    let ay: Vec<f64> = states.iter().map(|s| s.accel_y).collect();
    let mag: Vec<f64> = ax.iter().zip(&ay).map(|(x, y)| x.hypot(*y)).collect();
    // Accelerations: window = all states, order 2.
    let acc = |v: &[f64], w: usize| {
        savgol_filter(v, w.min(n), 2, 0, 1.0)
            .into_iter()
            .map(round8)
            .collect::<Vec<_>>()
    };
    let lon = acc(&ax, n);
    let lat = acc(&ay, n);
    // Jerks: the acceleration smoothed with NAVSIM's default window 8, then differentiated
    // with window = all states.
    let jerk = |v: &[f64]| {
        savgol_filter(&acc(v, 8), n, 2, 1, dt)
            .into_iter()
            .map(round8)
            .collect::<Vec<_>>()
    };
    let jerk_mag = jerk(&mag);
    let jerk_lon = jerk(&ax);
    // Yaw: the unwrapped heading, NAVSIM's default window 5 (order 2 for the rate, 3 for the
    // acceleration).
    let mut heading: Vec<f64> = Vec::with_capacity(n);
    for s in states {
        let h = match heading.last() {
            Some(&prev) => prev + tisa_core::se2::wrap_angle(s.pose.heading - prev),
            None => s.pose.heading,
        };
        heading.push(h);
    }
    let yaw_rate: Vec<f64> = savgol_filter(&heading, 5.min(n), 2, 1, dt)
        .into_iter()
        .map(round8)
        .collect();
    let yaw_acc: Vec<f64> = savgol_filter(&heading, 5.min(n), 3, 2, dt)
        .into_iter()
        .map(round8)
        .collect();
    [
        within(&lon, MIN_LON_ACCEL, MAX_LON_ACCEL),
        within(&lat, -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL),
        within(&jerk_mag, -MAX_ABS_JERK, MAX_ABS_JERK),
        within(&jerk_lon, -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK),
        within(&yaw_acc, -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL),
        within(&yaw_rate, -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE),
    ]
}

/// Means over scenes, as NAVSIM averages: each sub-metric and the PDMS per scene.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PdmSummary {
    pub scenes: usize,
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub c: f64,
    pub ep: f64,
    pub pdms: f64,
}

impl PdmSummary {
    pub fn of(results: &[PdmResult]) -> PdmSummary {
        let m = PdmScores::mean(&results.iter().map(PdmScores::from).collect::<Vec<_>>());
        PdmSummary {
            scenes: results.len(),
            nc: m.nc,
            dac: m.dac,
            ttc: m.ttc,
            c: m.comfort,
            ep: m.ep,
            pdms: m.pdms,
        }
    }
}

/// A plan's PDM score and sub-metrics as NAVSIM reports them (each in [0, 1]), or their means
/// over plans: what a reply or a per-plan record keeps of a [`PdmResult`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
pub struct PdmScores {
    /// The PDM score: the product of the multiplicative metrics times the weighted mean of the
    /// others.
    pub pdms: f64,
    /// No at-fault collision.
    pub nc: f64,
    /// Drivable-area compliance.
    pub dac: f64,
    /// Time to collision within bounds.
    pub ttc: f64,
    /// Ego progress, relative to the best candidate's (PDM-Closed's in the ground-truth score).
    pub ep: f64,
    /// Within NAVSIM's comfort bounds (acceleration, jerk, yaw rate and acceleration).
    pub comfort: f64,
}

impl From<&PdmResult> for PdmScores {
    fn from(r: &PdmResult) -> Self {
        PdmScores {
            pdms: r.pdms,
            nc: r.nc,
            dac: r.dac,
            ttc: r.ttc,
            ep: r.ep,
            comfort: r.comfort,
        }
    }
}

impl PdmScores {
    /// Each number's mean over `scores`, as NAVSIM averages over scenes (zeros for none).
    pub fn mean(scores: &[PdmScores]) -> PdmScores {
        let n = scores.len().max(1) as f64;
        let mean = |f: fn(&PdmScores) -> f64| scores.iter().map(f).sum::<f64>() / n;
        PdmScores {
            pdms: mean(|s| s.pdms),
            nc: mean(|s| s.nc),
            dac: mean(|s| s.dac),
            ttc: mean(|s| s.ttc),
            ep: mean(|s| s.ep),
            comfort: mean(|s| s.comfort),
        }
    }
}

#[cfg(test)]
mod tests {
    //! The hand-built cases of NAVSIM's rules, each asserting an exact value.
    use super::*;
    use crate::pdm_score::PdmScorer;
    use crate::scene::{Agent, Ego, Lane, LineType, Map, TrackState};
    use tisa_core::kinematics::{rollout, Action, EgoState};

    /// A straight two-lane road along +x: lane 1 (the route, y = 0) and lane 2 (y = 3.5,
    /// oncoming); the drivable area is y ∈ [−1.75, 5.25]. Ego at the origin at `speed`.
    fn road(speed: f64) -> Scene {
        let lane = |id, y: f64, rev: bool| Lane {
            id,
            centerline: if rev {
                vec![[300.0, y], [-100.0, y]]
            } else {
                vec![[-100.0, y], [300.0, y]]
            },
            width: 3.5,
            successors: vec![],
            speed_limit: 10.0,
            left_line: LineType::Solid,
            right_line: LineType::Solid,
            in_junction: false,
        };
        Scene {
            ego: Ego {
                velocity: [speed, 0.0],
                ..Default::default()
            },
            map: Map {
                lanes: vec![lane(1, 0.0, false), lane(2, 3.5, true)],
                drivable: vec![vec![[-100.0, -1.75], [300.0, -1.75], [300.0, 5.25], [-100.0, 5.25]]],
                ..Default::default()
            },
            route: vec![1],
            ..Default::default()
        }
    }

    /// An agent moving at constant velocity (vx, 0) from `x`, with its 5 s future.
    fn car(id: u32, x: f64, y: f64, heading: f64, vx: f64, class: AgentClass) -> Agent {
        let at = |k: usize| TrackState {
            pose: Pose2::new(x + vx * k as f64 * 0.1, y, heading),
            velocity: [vx, 0.0],
        };
        Agent {
            id,
            class,
            length: 4.5,
            width: 2.0,
            height: 1.5,
            state: at(0),
            is_static: vx == 0.0,
            history: vec![],
            future: (1..=50).map(at).collect(),
        }
    }

    fn cv(speed: f64) -> Trajectory {
        let s = Scene {
            ego: Ego {
                velocity: [speed, 0.0],
                ..Default::default()
            },
            ..Default::default()
        };
        crate::baselines::constant_velocity(&s, 4.0)
    }

    fn score(scene: &Scene, plan: &Trajectory) -> PdmResult {
        PdmScorer::default().score(scene, plan).unwrap()
    }

    #[test]
    fn head_on_into_a_moving_car_is_nc_0() {
        let mut s = road(10.0);
        s.agents
            .push(car(1, 30.0, 0.0, std::f64::consts::PI, -10.0, AgentClass::Vehicle));
        let r = score(&s, &cv(10.0));
        assert_eq!(r.nc, 0.0);
        assert_eq!(r.pdms, 0.0);
        assert!(r.collision_time.is_some());
    }

    #[test]
    fn stopped_ego_rear_ended_is_nc_1() {
        let mut s = road(0.0);
        s.agents.push(car(1, -30.0, 0.0, 0.0, 10.0, AgentClass::Vehicle));
        let r = score(&s, &crate::baselines::stop(4.0));
        assert_eq!(r.nc, 1.0);
        assert_eq!(r.ttc, 1.0);
    }

    #[test]
    fn hitting_a_static_object_is_half() {
        let mut s = road(10.0);
        s.agents.push(car(1, 20.0, 0.0, 0.0, 0.0, AgentClass::StaticObject));
        assert_eq!(score(&s, &cv(10.0)).nc, 0.5);
        // A parked car is a vehicle: NAVSIM's agents score 0.
        let mut s = road(10.0);
        s.agents.push(car(1, 20.0, 0.0, 0.0, 0.0, AgentClass::Vehicle));
        assert_eq!(score(&s, &cv(10.0)).nc, 0.0);
    }

    /// A pedestrian or cyclist of `class` (its own size) moving at (vx, vy) from (x, y).
    fn vulnerable(id: u32, class: AgentClass, x: f64, y: f64, vx: f64, vy: f64) -> Agent {
        let heading = if vx == 0.0 && vy == 0.0 { 0.0 } else { vy.atan2(vx) };
        let at = |k: usize| TrackState {
            pose: Pose2::new(x + vx * k as f64 * 0.1, y + vy * k as f64 * 0.1, heading),
            velocity: [vx, vy],
        };
        let (length, width) = match class {
            AgentClass::Pedestrian => (0.6, 0.6),
            _ => (1.8, 0.7),
        };
        Agent {
            id,
            class,
            length,
            width,
            height: 1.7,
            state: at(0),
            is_static: false,
            history: vec![],
            future: (1..=50).map(at).collect(),
        }
    }

    #[test]
    fn hitting_a_pedestrian_or_a_cyclist_is_at_fault_like_a_vehicle() {
        // A pedestrian standing in the lane 20 m ahead (a stopped track): NC 0, not ½.
        let mut s = road(10.0);
        s.agents
            .push(vulnerable(1, AgentClass::Pedestrian, 20.0, 0.0, 0.0, 0.0));
        let r = score(&s, &cv(10.0));
        assert_eq!((r.nc, r.pdms), (0.0, 0.0));
        assert!(r.collision_time.is_some());
        // One crossing the lane that the front bumper meets: NC 0.
        let mut s = road(10.0);
        s.agents
            .push(vulnerable(1, AgentClass::Pedestrian, 25.0, -3.0, 0.0, 1.5));
        assert_eq!(score(&s, &cv(10.0)).nc, 0.0);
        // A slower cyclist ahead in the lane, run into from behind: NC 0.
        let mut s = road(10.0);
        s.agents.push(vulnerable(1, AgentClass::Cyclist, 15.0, 0.0, 4.0, 0.0));
        assert_eq!(score(&s, &cv(10.0)).nc, 0.0);
        // The same cyclist beside the lane, never touched: NC 1.
        let mut s = road(10.0);
        s.agents.push(vulnerable(1, AgentClass::Cyclist, 15.0, -2.6, 4.0, 0.0));
        assert_eq!(score(&s, &cv(10.0)).nc, 1.0);
    }

    #[test]
    fn the_at_fault_rules_hold_for_pedestrians_too() {
        // A pedestrian walking into the side of the ego, which keeps inside its lane and on
        // the road: a lateral hit, not at fault, as for a vehicle.
        let front = VehicleParams::default().front_length;
        let mut s = road(5.0);
        // At 5 m/s the ego's middle is at x = 10 + 1.5 at t = 2 s; the pedestrian gets there
        // from the right at 1.5 m/s.
        s.agents
            .push(vulnerable(1, AgentClass::Pedestrian, 11.5, -4.3, 0.0, 1.5));
        let plan = cv(5.0);
        let v = VehicleParams::default();
        let touches = (0..=40).any(|k| {
            let p = &s.agents[0].state_at(k).pose;
            let ego = v.corners(&plan.poses[k as usize]).map(|c| [c.x, c.y]);
            quads_overlap(&ego, &box_corners(p, 0.6, 0.6))
        });
        assert!(touches, "the pedestrian must actually reach the ego's side");
        let r = score(&s, &plan);
        assert_eq!(r.nc, 1.0, "{r:?}");
        // A stopped ego hit by a running pedestrian: not at fault.
        let mut s = road(0.0);
        s.agents
            .push(vulnerable(1, AgentClass::Pedestrian, front + 3.0, 0.0, -3.0, 0.0));
        assert_eq!(score(&s, &crate::baselines::stop(4.0)).nc, 1.0);
    }

    #[test]
    fn a_pedestrian_half_a_second_ahead_is_ttc_0() {
        let front = VehicleParams::default().front_length;
        let mut s = road(10.0);
        s.agents
            .push(vulnerable(1, AgentClass::Pedestrian, front + 5.0 + 0.3, 0.0, 0.0, 0.0));
        let r = score(&s, &cv(10.0));
        assert_eq!(r.ttc, 0.0);
        assert_eq!(r.ttc_time, Some(0.0));
    }

    #[test]
    fn pdm_closed_stops_for_a_pedestrian_crossing_its_lane() {
        use crate::forecast::Forecast;
        use crate::pdm_closed::plan;
        // Crossing 25 m ahead at 1.2 m/s, in the lane from t = 1 s to 3 s: walking at t, so
        // the constant-velocity forecast sees it coming as well as the oracle.
        let mut s = road(10.0);
        s.agents
            .push(vulnerable(1, AgentClass::Pedestrian, 25.0, -3.0, 0.0, 1.2));
        for forecast in [Forecast::ConstantVelocity, Forecast::Oracle] {
            let r = score(&s, &plan(&s, forecast).unwrap());
            assert_eq!(r.nc, 1.0, "{forecast:?}: {r:?}");
        }
        // It did not just drive on.
        let cv_r = score(&s, &cv(10.0));
        assert_eq!(cv_r.nc, 0.0);
    }

    #[test]
    fn only_the_oracle_pdm_closed_knows_that_a_standing_pedestrian_will_walk() {
        use crate::forecast::Forecast;
        use crate::pdm_closed::plan;
        // Standing at the kerb at t, walking into the lane from t = 1 s (its recorded future).
        let mut s = road(10.0);
        let mut p = vulnerable(1, AgentClass::Pedestrian, 25.0, -3.0, 0.0, 0.0);
        for (k, st) in p.future.iter_mut().enumerate() {
            let walked = 1.6 * ((k + 1) as f64 * 0.1 - 1.0).max(0.0);
            st.pose.y = -3.0 + walked;
            st.velocity = [0.0, if walked > 0.0 { 1.6 } else { 0.0 }];
        }
        s.agents.push(p);
        assert_eq!(score(&s, &plan(&s, Forecast::Oracle).unwrap()).nc, 1.0);
        let honest = plan(&s, Forecast::ConstantVelocity).unwrap();
        assert!(
            honest.speeds.last().is_some_and(|&v| v > 5.0),
            "the forecast has the pedestrian standing: PDM-Closed drives on"
        );
    }

    #[test]
    fn a_track_hit_once_not_at_fault_is_ignored_afterwards() {
        // A faster car rear-ends the ego (not at fault), then drives through it: the later
        // overlap, with the car beside and then ahead of the ego, is ignored.
        let mut s = road(5.0);
        s.agents.push(car(1, -6.0, 0.0, 0.0, 15.0, AgentClass::Vehicle));
        let r = score(&s, &cv(5.0));
        assert_eq!(r.nc, 1.0);
        assert_eq!(r.collision_time, None);
    }

    #[test]
    fn one_corner_over_the_kerb_for_one_state_is_dac_0() {
        let s = road(5.0);
        let mut plan = cv(5.0);
        assert_eq!(score(&s, &plan).dac, 1.0);
        // At state 20 the ego sits 0.7 m to the right: its right corners reach y = −1.85.
        plan.poses[20].y = -0.7;
        let r = score(&s, &plan);
        assert_eq!(r.dac, 0.0);
        assert_eq!(r.pdms, 0.0);
    }

    #[test]
    fn object_half_a_second_ahead_is_ttc_0_and_behind_is_ttc_1() {
        // Standing car whose rear is 5 m (0.5 s at 10 m/s) beyond the ego's front bumper.
        let front = VehicleParams::default().front_length;
        let mut s = road(10.0);
        s.agents
            .push(car(1, front + 5.0 + 2.25, 0.0, 0.0, 0.0, AgentClass::Vehicle));
        assert_eq!(score(&s, &cv(10.0)).ttc, 0.0);
        // The same car 5 m behind the rear bumper: never ahead of the moving ego.
        let rear = VehicleParams::default().rear_length;
        let mut s = road(10.0);
        s.agents
            .push(car(1, -(rear + 5.0 + 2.25), 0.0, 0.0, 0.0, AgentClass::Vehicle));
        let r = score(&s, &cv(10.0));
        assert_eq!((r.ttc, r.nc), (1.0, 1.0));
    }

    fn braking(speed: f64, decel: f64) -> Trajectory {
        let init = EgoState::initial(speed);
        let acts = vec![
            Action {
                accel: -decel,
                yaw_rate: 0.0
            };
            8
        ];
        Trajectory::from_states(&init, &rollout(&init, &acts, 0.5), 0.5, acts)
    }

    #[test]
    fn harsh_braking_is_c_0_and_gentle_braking_c_1() {
        let s = road(15.0);
        let r = score(&s, &braking(15.0, 6.0));
        assert_eq!(r.comfort, 0.0);
        assert!(!r.comfort_checks[0], "{:?}", r.comfort_checks);
        assert_eq!(score(&s, &braking(15.0, 1.0)).comfort, 1.0);
    }

    #[test]
    fn no_progress_while_pdm_closed_makes_20_m_is_ep_0() {
        let s = road(5.0);
        let r = score(&s, &crate::baselines::stop(4.0));
        assert!(
            r.reference_progress > 20.0,
            "PDM-Closed made {} m",
            r.reference_progress
        );
        assert_eq!(r.ep, 0.0);
        assert_eq!(r.nc, 1.0);
    }

    #[test]
    fn pdm_closed_under_5_m_is_ep_1() {
        // A standing car right in front: PDM-Closed cannot get anywhere.
        let front = VehicleParams::default().front_length;
        let mut s = road(0.0);
        s.agents
            .push(car(1, front + 1.0 + 2.25, 0.0, 0.0, 0.0, AgentClass::Vehicle));
        let r = score(&s, &crate::baselines::stop(4.0));
        assert!(
            r.reference_progress <= 5.0,
            "PDM-Closed made {} m",
            r.reference_progress
        );
        assert_eq!(r.ep, 1.0);
        assert_eq!(r.pdms, 1.0);
    }

    #[test]
    fn batch_names_the_bad_candidate() {
        let s = road(5.0);
        let mut bad = cv(5.0);
        bad.poses[3].x = f64::NAN;
        let e = PdmScorer::default()
            .score_batch(&s, &[cv(5.0), bad])
            .unwrap_err()
            .to_string();
        assert!(e.contains("candidates[1]"), "{e}");
    }

    #[test]
    fn pdm_scores_mean_each_number_and_are_zero_for_no_plans() {
        let a = PdmScores {
            pdms: 1.0,
            nc: 1.0,
            dac: 0.0,
            ttc: 0.5,
            ep: 0.25,
            comfort: 1.0,
        };
        let b = PdmScores {
            pdms: 0.0,
            nc: 0.5,
            dac: 1.0,
            ttc: 0.0,
            ep: 0.75,
            comfort: 0.0,
        };
        let m = PdmScores::mean(&[a, b]);
        assert_eq!(
            m,
            PdmScores {
                pdms: 0.5,
                nc: 0.75,
                dac: 0.5,
                ttc: 0.25,
                ep: 0.5,
                comfort: 0.5,
            }
        );
        assert_eq!(PdmScores::mean(&[]), PdmScores::default());
    }
}
