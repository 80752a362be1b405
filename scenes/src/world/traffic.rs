//! Traffic simulation at 0.1 s: IDM car-following along lane paths, pure-pursuit steering,
//! yielding at path conflicts in junctions and at lane drops, MOBIL lane changes (and scripted
//! cut-ins), nudging around obstacles that intrude into the lane, and pedestrians that walk
//! over zebra crossings, waiting for vehicles that cannot stop and being yielded to by those
//! that can. The ego expert is one of the vehicles.
//!
//! Every vehicle integrates `tisa_core::kinematics::step` (acceleration, yaw rate), so the
//! expert's ground truth is exactly representable by the planner's kinematic model. Lateral
//! manoeuvres (lane changes, nudges, keeping to the kerb) are a smooth lateral offset from the
//! lane path that the pure-pursuit steering follows.

use crate::geometry::{box_corners, dist, point_in_polygon, quads_overlap, segment_intersection, Path, P2};
use crate::scene::{AgentClass, TrackState, SCENE_DT};
use tisa_core::kinematics::{step, Action, EgoState};
use tisa_core::se2::wrap_angle;
use tisa_core::Pose2;

/// Intelligent Driver Model parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Idm {
    /// Desired speed as a fraction of the speed limit.
    pub speed_factor: f64,
    pub headway: f64,
    pub min_gap: f64,
    pub max_accel: f64,
    pub comfort_decel: f64,
}

impl Default for Idm {
    fn default() -> Self {
        Idm {
            speed_factor: 1.0,
            headway: 1.5,
            min_gap: 2.5,
            max_accel: 1.4,
            comfort_decel: 2.0,
        }
    }
}

impl Idm {
    /// The IDM acceleration at speed `v` towards desired speed `v0`, behind obstacles given as
    /// (bumper gap, obstacle speed along the path).
    pub fn accel(&self, v: f64, v0: f64, obstacles: &[(f64, f64)]) -> f64 {
        let free = if v0 > 0.1 { 1.0 - (v / v0).powi(4) } else { -1.0 };
        let mut interaction: f64 = 0.0;
        for &(gap, vl) in obstacles {
            let dv = v - vl;
            let s_star = self.min_gap
                + (v * self.headway + v * dv / (2.0 * (self.max_accel * self.comfort_decel).sqrt())).max(0.0);
            interaction = interaction.max((s_star / gap.max(0.2)).powi(2));
        }
        self.max_accel * (free - interaction)
    }
}

/// MOBIL lane-change parameters (Kesting, Treiber, Helbing 2007).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChange {
    /// Weight of the new follower's loss against one's own gain.
    pub politeness: f64,
    /// Acceleration gain (m/s²) that makes a change worth it.
    pub threshold: f64,
    /// The most the new follower may have to brake (m/s²).
    pub safe_decel: f64,
}

impl Default for LaneChange {
    fn default() -> Self {
        LaneChange {
            politeness: 0.3,
            threshold: 0.2,
            safe_decel: 2.0,
        }
    }
}

/// A scripted lane change into `target` (a cut-in): tried every step in
/// [`from_step`, `until_step`] and taken once vehicle `ahead_of` would be the new follower and
/// would not have to brake harder than `safe_decel`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForcedChange {
    pub target: usize,
    pub from_step: usize,
    pub until_step: usize,
    pub ahead_of: u32,
    pub safe_decel: f64,
}

/// A lane sequence vehicles can be on, with what the simulation needs to change onto it.
#[derive(Debug, Clone, PartialEq)]
pub struct RoutePath {
    pub path: Path,
    /// Speed limit at each path point.
    pub limits: Vec<f64>,
    /// (s_start, s_end, lane id) of the junction and merge lanes.
    pub spans: Vec<(f64, f64, u32)>,
    /// (s_start, s_end, crossing index) where the path runs over a zebra crossing.
    pub crosswalks: Vec<(f64, f64, usize)>,
    /// Arc length where this route's own lane stops existing beside its neighbour (a lane
    /// drop's taper start); no changing onto it past that.
    pub lane_end: Option<f64>,
    pub lane_width: f64,
}

/// A pedestrian's walk: along `path`, over the road between the arc lengths `kerbs`.
#[derive(Debug, Clone, PartialEq)]
pub struct Walker {
    pub path: Path,
    pub kerbs: (f64, f64),
    /// The zebra crossing walked over (index of `RoutePath::crosswalks`' third field), if any.
    pub crossing: Option<usize>,
    /// Desired walking speed (m/s).
    pub speed: f64,
    /// Stands still until this step.
    pub start_step: usize,
    /// Waiting at the kerb for a vehicle that cannot stop.
    pub waiting: bool,
    /// Waits at the kerb for a vehicle that cannot stop comfortably; without it the pedestrian
    /// steps out regardless (a sudden pedestrian, world version 5), and drivers must brake as
    /// hard as it takes.
    pub heeds_vehicles: bool,
}

impl Walker {
    /// On the drivable part of the crossing.
    pub fn on_road(&self, s: f64) -> bool {
        s > self.kerbs.0 && s < self.kerbs.1
    }
}

/// A lateral move around obstacles in the lane.
#[derive(Debug, Clone, PartialEq)]
pub struct Nudge {
    /// Lateral offset (m, left positive) on top of the base offset.
    pub target: f64,
    /// Indices of the obstacles being passed.
    pub ids: Vec<usize>,
}

/// A road user this vehicle does not perceive before a step (it is hidden, or the driver is
/// looking elsewhere): the expert of a reaction scene notices an obstacle only at t, so that
/// its state at t says nothing of what is ahead and only the sensors show it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unseen {
    pub id: u32,
    pub until_step: usize,
}

/// A scripted hard stop: from `from_step` the vehicle brakes at `decel` until it stands, and
/// then stays where it stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrakeScript {
    pub from_step: usize,
    pub decel: f64,
}

/// What a step of the simulation did, for scene tags.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Vehicle `id` changed from route `from` to `to`; `follower` is its new follower's id.
    LaneChange {
        step: usize,
        id: u32,
        from: usize,
        to: usize,
        follower: Option<u32>,
        forced: bool,
    },
    /// Vehicle `id` is stopping or slowing for a pedestrian at a crossing.
    YieldPedestrian { step: usize, id: u32 },
}

/// Comfortable lateral acceleration used to slow down for curves (m/s²).
const CURVE_LAT_ACCEL: f64 = 1.8;
/// Deceleration used to plan ahead for slower stretches (m/s²).
const PLAN_DECEL: f64 = 1.2;
/// Jerk limits of the acceleration command (m/s³): gentle unless braking hard is needed.
const JERK_UP: f64 = 2.0;
const JERK_DOWN: f64 = 3.0;
const MAX_BRAKE: f64 = 7.0;
const MAX_YAW_RATE: f64 = 0.9;
const MAX_YAW_ACCEL: f64 = 1.2;
/// Lateral-offset dynamics: natural frequency (1/s) and acceleration limit (m/s²).
const LAT_OMEGA: f64 = 1.1;
const LAT_ACCEL: f64 = 0.8;
/// How far into the neighbouring lane a nudge may reach (m).
const MAX_ENCROACH: f64 = 1.3;
/// Decelerations (m/s²) under which a vehicle stops for a pedestrian, and above which a
/// pedestrian waits at the kerb for a vehicle.
const PED_YIELD_DECEL: f64 = 3.0;
const PED_WAIT_DECEL: f64 = 2.5;
/// Steps between two lane changes of one vehicle.
const LANE_CHANGE_COOLDOWN: usize = 60;

#[derive(Debug, Clone)]
pub struct Vehicle {
    pub id: u32,
    pub is_ego: bool,
    pub class: AgentClass,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    /// Reference point → front bumper, → rear bumper, → box centre (along the heading).
    pub front: f64,
    pub rear: f64,
    pub center_offset: f64,
    pub path: Path,
    /// (s_start, s_end) of the path's junction (and lane-drop) lanes, and their lane ids.
    pub junction_spans: Vec<(f64, f64, u32)>,
    /// Speed cap at each path point (speed limit × factor, curves).
    pub speed_cap: Vec<f64>,
    pub s: f64,
    pub pose: Pose2,
    pub v: f64,
    pub a: f64,
    pub yaw_rate: f64,
    pub idm: Idm,
    pub is_static: bool,
    /// When not empty, the vehicle is not simulated but replays these box-centre states, one
    /// per step (the first is the initial state); the last is held after the end.
    pub replay: Vec<TrackState>,
    /// Index of the simulation's route this vehicle is on (lane changes need one).
    pub route: Option<usize>,
    /// MOBIL lane changes; `None`: keeps its lane.
    pub lane_change: Option<LaneChange>,
    pub forced_change: Option<ForcedChange>,
    /// Step of the last lane change.
    pub last_change: Option<usize>,
    /// Lateral offset from the path (m, left positive) that steering follows, its rate, the
    /// resting offset (cyclists keep to the kerb) and the rate limit.
    pub offset: f64,
    pub offset_rate: f64,
    pub base_offset: f64,
    pub lateral_speed: f64,
    /// Clearance kept when nudging past an obstacle; `None`: never nudges.
    pub nudge_clearance: Option<f64>,
    pub nudge: Option<Nudge>,
    /// Obstacles it could nudge past but not now (it waits further back).
    pub wait_back: Vec<usize>,
    /// (s_start, s_end, crossing) of zebra crossings on the path.
    pub crosswalks: Vec<(f64, f64, usize)>,
    pub yields_to_pedestrians: bool,
    pub lane_width: f64,
    /// A pedestrian: walks its own path instead of driving.
    pub walker: Option<Walker>,
    /// A road user it ignores until a step.
    pub unseen: Option<Unseen>,
    pub brake: Option<BrakeScript>,
    /// Driven from outside the simulation (the closed-loop ego): the next step applies this
    /// action instead of one the vehicle decides. The others see it as any vehicle on its path.
    pub control: Option<Action>,
}

/// The acceleration that stops a vehicle at speed `v` before a line `gap` m ahead of its
/// front bumper: nothing while the stop needs less than 40 % of `comfort`, then the constant
/// deceleration that stops it half a metre short (a little more, so it settles), and a slow
/// creep over the last metres.
pub fn stop_accel(v: f64, gap: f64, comfort: f64) -> f64 {
    let room = gap - 0.5;
    let mut a = f64::INFINITY;
    if room <= 0.05 {
        a = if v > 0.05 { -MAX_BRAKE } else { 0.0 };
    } else {
        let need = v * v / (2.0 * room);
        if need >= 0.4 * comfort {
            a = -(1.15 * need).min(MAX_BRAKE);
        }
        if room < 2.5 {
            a = a.min(0.5 * (room - 0.1) - v);
        }
    }
    a
}

fn speed_caps(path: &Path, limits: &[f64], idm: &Idm) -> Vec<f64> {
    let curv = path.curvatures();
    let last = limits.last().copied().unwrap_or(10.0);
    curv.iter()
        .enumerate()
        .map(|(i, k)| {
            let lim = limits.get(i).copied().unwrap_or(last);
            (lim * idm.speed_factor).min((CURVE_LAT_ACCEL / k.max(1e-6)).sqrt())
        })
        .collect()
}

impl Vehicle {
    /// Places a vehicle on `path` at arc length `s`, heading along it.
    #[allow(clippy::too_many_arguments)]
    pub fn on_path(
        id: u32,
        class: AgentClass,
        dims: (f64, f64, f64),
        path: Path,
        limits: &[f64],
        junction_spans: Vec<(f64, f64, u32)>,
        s: f64,
        v: f64,
        idm: Idm,
    ) -> Vehicle {
        let (length, width, height) = dims;
        let speed_cap = speed_caps(&path, limits, &idm);
        let pose = path.pose_at(s);
        Vehicle {
            id,
            is_ego: false,
            class,
            length,
            width,
            height,
            front: length / 2.0,
            rear: length / 2.0,
            center_offset: 0.0,
            path,
            junction_spans,
            speed_cap,
            s,
            pose,
            v,
            a: 0.0,
            yaw_rate: 0.0,
            idm,
            is_static: false,
            replay: vec![],
            route: None,
            lane_change: None,
            forced_change: None,
            last_change: None,
            offset: 0.0,
            offset_rate: 0.0,
            base_offset: 0.0,
            lateral_speed: 1.0,
            nudge_clearance: None,
            nudge: None,
            wait_back: vec![],
            crosswalks: vec![],
            yields_to_pedestrians: false,
            lane_width: 3.5,
            walker: None,
            unseen: None,
            brake: None,
            control: None,
        }
    }

    /// A vehicle on route `index` of `route`, at arc length `s` and lateral offset `offset`.
    #[allow(clippy::too_many_arguments)]
    pub fn on_route(
        id: u32,
        class: AgentClass,
        dims: (f64, f64, f64),
        index: usize,
        route: &RoutePath,
        s: f64,
        offset: f64,
        v: f64,
        idm: Idm,
    ) -> Vehicle {
        let mut me = Vehicle::on_path(
            id,
            class,
            dims,
            route.path.clone(),
            &route.limits,
            route.spans.clone(),
            s,
            v,
            idm,
        );
        me.route = Some(index);
        me.crosswalks = route.crosswalks.clone();
        me.lane_width = route.lane_width;
        me.offset = offset;
        me.base_offset = offset;
        me.pose = me.pose.compose(&Pose2::new(0.0, offset, 0.0));
        me
    }

    /// A pedestrian at arc length `s` of its walk.
    pub fn walking(id: u32, dims: (f64, f64, f64), walker: Walker, s: f64) -> Vehicle {
        let mut me = Vehicle::on_path(
            id,
            AgentClass::Pedestrian,
            dims,
            walker.path.clone(),
            &[walker.speed; 2],
            vec![],
            s,
            0.0,
            Idm::default(),
        );
        me.walker = Some(walker);
        me
    }

    /// A vehicle that replays a recorded track (box-centre states at 0.1 s).
    pub fn replaying(id: u32, class: AgentClass, dims: (f64, f64, f64), track: Vec<TrackState>) -> Vehicle {
        let first = track.first().copied().unwrap_or_default();
        let mut v = Vehicle::on_path(
            id,
            class,
            dims,
            Path::new(&[]),
            &[],
            vec![],
            0.0,
            first.speed(),
            Idm::default(),
        );
        v.pose = first.pose;
        v.replay = track;
        v
    }

    pub fn center(&self) -> Pose2 {
        self.pose.compose(&Pose2::new(self.center_offset, 0.0, 0.0))
    }

    pub fn track_state(&self) -> TrackState {
        let (s, c) = self.pose.heading.sin_cos();
        let p = self.pose;
        TrackState {
            pose: Pose2::new(p.x, p.y, wrap_angle(p.heading)),
            velocity: [self.v * c, self.v * s],
        }
    }

    /// The box-centre track state (what agents store).
    pub fn center_state(&self) -> TrackState {
        let mut t = self.track_state();
        let c = self.center();
        t.pose = Pose2::new(c.x, c.y, t.pose.heading);
        t
    }

    /// The speed this vehicle wants now, looking ahead for slower stretches.
    fn desired_speed(&self) -> f64 {
        let pts = &self.path.s;
        let start = pts.partition_point(|&x| x < self.s).saturating_sub(1);
        let mut v = f64::INFINITY;
        for (s, cap) in pts.iter().zip(&self.speed_cap).skip(start) {
            let d = (s - self.s).max(0.0);
            if d > 120.0 {
                break;
            }
            v = v.min((cap * cap + 2.0 * PLAN_DECEL * d).sqrt());
        }
        if v.is_finite() {
            v
        } else {
            self.speed_cap.last().copied().unwrap_or(10.0)
        }
    }

    fn is_walker(&self) -> bool {
        self.walker.is_some()
    }

    /// Drives (rather than walks, stands or replays).
    fn drives(&self) -> bool {
        !self.is_static && self.replay.is_empty() && self.walker.is_none()
    }

    /// The box corners at the current pose.
    pub fn corners(&self) -> [P2; 4] {
        box_corners(&self.center(), self.length, self.width)
    }

    /// The offset the lateral dynamics head for.
    fn offset_target(&self) -> f64 {
        self.base_offset + self.nudge.as_ref().map_or(0.0, |n| n.target)
    }

    /// Moves the vehicle onto `route`, keeping its pose: the lateral offset becomes its
    /// distance from the new path and then decays (the lane change itself).
    fn switch_route(&mut self, index: usize, route: &RoutePath, step: usize) {
        let (s, lat) = route.path.project([self.pose.x, self.pose.y]);
        self.path = route.path.clone();
        self.speed_cap = speed_caps(&self.path, &route.limits, &self.idm);
        self.junction_spans = route.spans.clone();
        self.crosswalks = route.crosswalks.clone();
        self.lane_width = route.lane_width;
        self.s = s;
        self.offset = lat;
        self.offset_rate = 0.0;
        self.route = Some(index);
        self.last_change = Some(step);
        self.nudge = None;
    }
}

/// A crossing of two vehicles' paths inside a junction, or the point where a lane drop's taper
/// comes within a vehicle width of the lane it merges into.
#[derive(Debug, Clone, Copy)]
struct Conflict {
    other: usize,
    /// Where each path comes within a vehicle width of the other (the boxes can touch).
    s_self: f64,
    s_other: f64,
    /// Where the other is clear of this path again (its rear past it).
    clear_other: f64,
    /// This side is the merging (taper) lane; the other has the right of way.
    merging: bool,
    /// The other side is the merging lane.
    other_merging: bool,
}

type Seg = ((f64, f64), (P2, P2));
/// A conflict found between two spans: the points on each path, which side merges, and the
/// spans' starts.
type Found = (f64, f64, bool, bool, (f64, f64));

fn segments(p: &Path, s0: f64, s1: f64) -> impl Iterator<Item = Seg> + '_ {
    (0..p.pts.len().saturating_sub(1))
        .filter(move |&i| p.s[i + 1] > s0 + 1e-6 && p.s[i] < s1 - 1e-6)
        .map(move |i| ((p.s[i], p.s[i + 1]), (p.pts[i], p.pts[i + 1])))
}

/// The first arc length along `a`'s span [a0, a1] where its path comes within `reach` of
/// `b`'s path, and the arc length on `b` there.
fn merge_point(a: &Path, a0: f64, a1: f64, b: &Path, reach: f64) -> Option<(f64, f64)> {
    let mut s = a0;
    while s <= a1 {
        let p = a.pose_at(s);
        let (sb, lat) = b.project([p.x, p.y]);
        if lat.abs() < reach {
            return Some((s, sb));
        }
        s += 0.5;
    }
    None
}

/// The conflicts of vehicles `i` and `j` (as seen from `i`, then from `j`).
fn conflict_pair(vs: &[Vehicle], i: usize, j: usize, merges: &[(u32, u32)]) -> Option<(Conflict, Conflict)> {
    let (a, b) = (&vs[i], &vs[j]);
    if !a.drives() || !b.drives() || a.junction_spans.is_empty() || b.junction_spans.is_empty() {
        return None;
    }
    let is_merge = |la: u32, lb: u32| {
        merges
            .iter()
            .any(|&(t, th)| (la == t && lb == th) || (la == th && lb == t))
    };
    let mut best: Option<Found> = None;
    for &(a0, a1, la) in &a.junction_spans {
        for &(b0, b1, lb) in &b.junction_spans {
            if la == lb {
                continue; // same connector: plain car-following
            }
            if is_merge(la, lb) {
                let a_tapers = merges.iter().any(|&(t, _)| t == la);
                let reach = 0.5 * (a.width + b.width) + 0.4;
                let found = if a_tapers {
                    merge_point(&a.path, a0, a1, &b.path, reach)
                } else {
                    merge_point(&b.path, b0, b1, &a.path, reach).map(|(sb, sa)| (sa, sb))
                };
                if let Some((ca, cb)) = found {
                    if best.is_none_or(|(x, ..)| ca < x) {
                        best = Some((ca, cb, a_tapers, !a_tapers, (a0, b0)));
                    }
                }
                continue;
            }
            for (sa, pa) in segments(&a.path, a0, a1) {
                for (sb, pb) in segments(&b.path, b0, b1) {
                    if let Some((u, w)) = segment_intersection(pa.0, pa.1, pb.0, pb.1) {
                        let ca = sa.0 + u * (sa.1 - sa.0);
                        let cb = sb.0 + w * (sb.1 - sb.0);
                        if best.is_none_or(|(x, ..)| ca < x) {
                            best = Some((ca, cb, false, false, (a0, b0)));
                        }
                    }
                }
            }
        }
    }
    let (ca, cb, am, bm, (a0, b0)) = best?;
    // Paths that start together (a diverge) are not a conflict.
    let diverge = !am
        && !bm
        && a.junction_spans.iter().any(|s| (s.0 - ca).abs() < 0.5)
        && b.junction_spans.iter().any(|s| (s.0 - cb).abs() < 0.5);
    if diverge {
        return None;
    }
    let (sa, sb, clear_a, clear_b) = if am || bm {
        (ca, cb, ca, cb)
    } else {
        // Crossing or joining paths: the boxes meet before the centrelines do (much before
        // where two turns join one lane), and part after it.
        let reach = 0.5 * (a.width + b.width) + 0.4;
        let near = |p: &Path, from: f64, to: f64, q: &Path, q_to: f64| {
            let mut s = from;
            while s < to {
                let pt = p.pose_at(s);
                let (sq, lat) = q.project_window([pt.x, pt.y], q_to - 40.0, q_to + 5.0);
                if lat.abs() < reach && sq <= q_to + 1.0 {
                    return s;
                }
                s += 0.5;
            }
            to
        };
        (
            near(&a.path, (ca - 40.0).max(a0 - 10.0), ca, &b.path, cb),
            near(&b.path, (cb - 40.0).max(b0 - 10.0), cb, &a.path, ca),
            ca + reach,
            cb + reach,
        )
    };
    Some((
        Conflict {
            other: j,
            s_self: sa,
            s_other: sb,
            clear_other: clear_b,
            merging: am,
            other_merging: bm,
        },
        Conflict {
            other: i,
            s_self: sb,
            s_other: sa,
            clear_other: clear_a,
            merging: bm,
            other_merging: am,
        },
    ))
}

fn conflicts_of(vs: &[Vehicle], merges: &[(u32, u32)]) -> Vec<Vec<Conflict>> {
    let mut out = vec![vec![]; vs.len()];
    for i in 0..vs.len() {
        for j in (i + 1)..vs.len() {
            if let Some((ci, cj)) = conflict_pair(vs, i, j, merges) {
                out[i].push(ci);
                out[j].push(cj);
            }
        }
    }
    out
}

/// A vehicle found ahead of or behind a point of a path.
#[derive(Debug, Clone, Copy)]
struct Neighbour {
    index: usize,
    /// Bumper-to-bumper gap (m).
    gap: f64,
    /// Speed along the path.
    v: f64,
}

#[derive(Clone)]
pub struct Simulation {
    pub vehicles: Vec<Vehicle>,
    conflicts: Vec<Vec<Conflict>>,
    /// Steps taken so far.
    pub steps: usize,
    /// The routes vehicles can be on and change between.
    pub routes: Vec<RoutePath>,
    /// For each route, the routes beside it in the same direction (lane-change targets).
    pub neighbours: Vec<Vec<usize>>,
    /// Lane drops: (taper lane, the lane it merges into).
    pub merges: Vec<(u32, u32)>,
    /// Drivable-area polygons (a nudge must keep the footprint on them); empty: unchecked.
    pub drivable: Vec<Vec<P2>>,
    /// What happened, in order.
    pub events: Vec<Event>,
}

/// What one road user decides before a step (for a pedestrian, `accel` is its next speed).
struct Decision {
    accel: f64,
    yaw_rate: f64,
    change: Option<(usize, Option<u32>, bool)>,
    nudge: Option<Option<Nudge>>,
    wait_back: Vec<usize>,
    yielding: bool,
    walker_waiting: bool,
}

impl Simulation {
    pub fn new(vehicles: Vec<Vehicle>) -> Simulation {
        let conflicts = conflicts_of(&vehicles, &[]);
        Simulation {
            vehicles,
            conflicts,
            steps: 0,
            routes: vec![],
            neighbours: vec![],
            merges: vec![],
            drivable: vec![],
            events: vec![],
        }
    }

    /// A simulation with the map's routes (for lane changes), lane drops and drivable area.
    pub fn with_world(
        vehicles: Vec<Vehicle>,
        routes: Vec<RoutePath>,
        neighbours: Vec<Vec<usize>>,
        merges: Vec<(u32, u32)>,
        drivable: Vec<Vec<P2>>,
    ) -> Simulation {
        let conflicts = conflicts_of(&vehicles, &merges);
        Simulation {
            vehicles,
            conflicts,
            steps: 0,
            routes,
            neighbours,
            merges,
            drivable,
            events: vec![],
        }
    }

    /// Whether vehicle `i` perceives road user `j` now.
    fn perceives(&self, i: usize, j: usize) -> bool {
        let id = self.vehicles[j].id;
        self.vehicles[i]
            .unseen
            .is_none_or(|u| u.id != id || self.steps >= u.until_step)
    }

    fn refresh_conflicts(&mut self, i: usize) {
        for row in &mut self.conflicts {
            row.retain(|c| c.other != i);
        }
        self.conflicts[i].clear();
        for j in 0..self.vehicles.len() {
            if j == i {
                continue;
            }
            let (a, b) = (i.min(j), i.max(j));
            if let Some((ca, cb)) = conflict_pair(&self.vehicles, a, b, &self.merges) {
                self.conflicts[a].push(ca);
                self.conflicts[b].push(cb);
            }
        }
    }

    /// Projection of vehicle `j`'s box onto `path` near `s`: (arc length, lateral offset,
    /// half extent along, half extent across, heading difference).
    fn project_other(path: &Path, s: f64, o: &Vehicle, behind: f64) -> (f64, f64, f64, f64, f64) {
        let c = o.center();
        let (sj, lat) = path.project_window([c.x, c.y], s - behind, s + 90.0);
        let dh = wrap_angle(c.heading - path.pose_at(sj).heading);
        let (sd, cd) = dh.sin_cos();
        let half_along = 0.5 * (o.length * cd.abs() + o.width * sd.abs());
        let half_across = 0.5 * (o.length * sd.abs() + o.width * cd.abs());
        (sj, lat, half_along, half_across, dh)
    }

    /// Whether nudge obstacle `j` will be clear of `me` when it gets there.
    fn passes_clear(me: &Vehicle, gap: f64, lat: f64, half_across: f64) -> bool {
        if me.nudge.is_none() {
            return false;
        }
        let target = me.offset_target();
        let t_reach = gap.max(0.0) / me.v.max(0.3);
        let t_done = (target - me.offset).abs() / 0.6 + 1.0;
        let lat_then = if t_reach >= t_done {
            target
        } else {
            me.offset + (target - me.offset) * (t_reach / t_done)
        };
        (lat - lat_then).abs() >= 0.5 * me.width + half_across + 0.15
    }

    /// The gap (bumper to bumper along `i`'s path) and the along-path speed of the nearest
    /// road user ahead that is, or is about to be, in `i`'s corridor: overlapping it, changing
    /// into its lane, drifting into it, or (pedestrians, cyclists) crossing it.
    fn leader_of(&self, i: usize) -> Option<Neighbour> {
        let me = &self.vehicles[i];
        let my_lat = me.offset;
        let mut best: Option<Neighbour> = None;
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || !self.perceives(i, j) {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > 90.0 {
                continue;
            }
            let (sj, lat, half_along, half_across, dh) = Self::project_other(&me.path, me.s, o, 5.0);
            if sj <= me.s {
                continue;
            }
            let mut gap = sj - me.s - me.front - half_along;
            let lat_rel = lat - my_lat;
            let reach = 0.5 * me.width + half_across + 0.3;
            let mut in_lane = lat_rel.abs() <= reach;
            if in_lane && me.nudge.as_ref().is_some_and(|n| n.ids.contains(&j)) {
                in_lane = !Self::passes_clear(me, gap, lat, half_across);
            }
            if !in_lane && o.route.is_some() && o.route == me.route && !o.is_walker() && lat_rel.abs() < 5.5 {
                in_lane = true; // changing into my lane: as good as a turn signal
            }
            let vlat = o.v * dh.sin();
            if !in_lane && dh.abs() < 0.6 && vlat.abs() > 0.3 && lat_rel * vlat < 0.0 {
                // Drifting towards my corridor: where will it be in 1.2 s?
                let pred = lat_rel + vlat * 1.2;
                in_lane = pred.abs() <= reach || pred.signum() != lat_rel.signum();
            }
            if !in_lane
                && matches!(o.class, AgentClass::Pedestrian | AgentClass::Cyclist)
                && dh.abs() >= 0.6
                && vlat.abs() > 0.2
                && lat_rel * vlat < 0.0
            {
                // Crossing my path: in my corridor before I get past?
                let t_in = (lat_rel.abs() - reach - 0.3).max(0.0) / vlat.abs();
                let horizon = (gap.max(0.0) / me.v.max(1.0) + 1.5).min(4.0);
                in_lane = t_in <= horizon;
            }
            if !in_lane {
                continue;
            }
            if me.wait_back.contains(&j) {
                gap -= 6.0;
            }
            let v_along = o.v * dh.cos();
            if best.is_none_or(|b| gap < b.gap) {
                best = Some(Neighbour {
                    index: j,
                    gap,
                    v: v_along,
                });
            }
        }
        best
    }

    /// The nearest vehicles ahead and behind point `s` of route `cand` (a lane `width` wide),
    /// from `i`'s point of view (its own front and rear bumpers).
    fn neighbours_on(
        &self,
        i: usize,
        cand: usize,
        path: &Path,
        s: f64,
        width: f64,
    ) -> (Option<Neighbour>, Option<Neighbour>) {
        let me = &self.vehicles[i];
        let (mut ahead, mut behind): (Option<Neighbour>, Option<Neighbour>) = (None, None);
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || o.is_walker() || !self.perceives(i, j) {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > 100.0 {
                continue;
            }
            let (sj, lat) = path.project_window([c.x, c.y], s - 90.0, s + 90.0);
            if (sj - s).abs() > 90.0 {
                continue;
            }
            let dh = wrap_angle(c.heading - path.pose_at(sj).heading);
            let (sd, cd) = dh.sin_cos();
            let half_along = 0.5 * (o.length * cd.abs() + o.width * sd.abs());
            let half_across = 0.5 * (o.length * sd.abs() + o.width * cd.abs());
            // In that lane, or changing into it.
            if lat.abs() > 0.5 * width + half_across - 0.2 && o.route != Some(cand) {
                continue;
            }
            let v = o.v * cd;
            if sj >= s {
                let gap = sj - s - me.front - half_along;
                if ahead.is_none_or(|a| gap < a.gap) {
                    ahead = Some(Neighbour { index: j, gap, v });
                }
            } else {
                let gap = s - sj - me.rear - half_along;
                if behind.is_none_or(|b| gap < b.gap) {
                    behind = Some(Neighbour { index: j, gap, v });
                }
            }
        }
        (ahead, behind)
    }

    /// Distance to a stop before a conflict point where another vehicle has the right of way.
    fn yield_gap(&self, i: usize) -> Option<f64> {
        let me = &self.vehicles[i];
        let mut best: Option<f64> = None;
        for c in self.conflicts[i].iter().filter(|c| self.perceives(i, c.other)) {
            let o = &self.vehicles[c.other];
            let d_me = c.s_self - me.s;
            if d_me - me.front < -1.0 || d_me > 70.0 {
                continue; // passed it, or far away
            }
            if o.s - o.rear > c.clear_other + 1.5 {
                continue; // the other has cleared it
            }
            // Committed: cannot stop before the point any more.
            let stop_dist = me.v * me.v / (2.0 * 5.0);
            if d_me - me.front - 1.0 < stop_dist && me.v > 1.0 {
                continue;
            }
            let d_o = c.s_other - o.s;
            if d_o > 90.0 {
                continue;
            }
            let inside = |d: f64, v: &Vehicle| d - v.front < 2.0;
            let (me_in, o_in) = (inside(d_me, me), inside(d_o, o));
            let t_me = (d_me - me.front).max(0.0) / me.v.max(1.0);
            let t_o = (d_o - o.front).max(0.0) / o.v.max(1.0);
            let other_first = if c.merging {
                // Merging: only into a gap of 1.5 s before the other arrives.
                (o_in || !me_in) && t_o < t_me + 1.5
            } else if c.other_merging {
                (o_in && !me_in) || t_o + 1.5 < t_me
            } else if me_in != o_in {
                o_in
            } else if (t_o - t_me).abs() > 0.3 {
                t_o < t_me
            } else {
                o.id < me.id
            };
            if other_first {
                let gap = d_me - me.front - 1.5;
                if best.is_none_or(|g| gap < g) {
                    best = Some(gap);
                }
            }
        }
        best
    }

    /// Distance to a stop before a zebra crossing where a pedestrian is on it, or about to
    /// step onto it, and still has to pass `i`'s corridor.
    fn crosswalk_gap(&self, i: usize) -> Option<f64> {
        let me = &self.vehicles[i];
        if !me.yields_to_pedestrians || me.crosswalks.is_empty() {
            return None;
        }
        let mut best: Option<f64> = None;
        for &(s0, s1, crossing) in &me.crosswalks {
            let d = s0 - me.s - me.front;
            if !(-0.5..=60.0).contains(&d) {
                continue;
            }
            // Cannot stop comfortably any more: go on, as pedestrians wait for such vehicles,
            // except for one who does not.
            let too_late = me.v > 1.0 && d - 1.0 < me.v * me.v / (2.0 * PED_YIELD_DECEL);
            let corridor = 0.5 * me.width + 1.0;
            for (j, o) in self.vehicles.iter().enumerate() {
                let Some(w) = &o.walker else { continue };
                if (too_late && w.heeds_vehicles) || !self.perceives(i, j) {
                    continue;
                }
                if w.crossing != Some(crossing) || o.s >= w.kerbs.1 {
                    continue;
                }
                let on_road = w.on_road(o.s);
                if !on_road && (w.kerbs.0 - o.s > 2.0 || self.steps < w.start_step) {
                    continue; // not (yet) about to cross
                }
                let c = o.center();
                let (sp, latp) = me.path.project_window([c.x, c.y], s0 - 10.0, s1 + 10.0);
                let dir = wrap_angle(c.heading - me.path.pose_at(sp).heading).sin();
                let lat_rel = latp - me.offset;
                let cleared = (dir > 0.0 && lat_rel > corridor) || (dir < 0.0 && lat_rel < -corridor);
                if cleared {
                    continue;
                }
                if lat_rel.abs() > corridor {
                    // Still to come: do I get past before it reaches my corridor?
                    let t_arrive = (lat_rel.abs() - corridor) / w.speed.max(0.5);
                    let t_clear = (s1 - me.s + me.rear + 1.0) / me.v.max(2.0);
                    if t_clear + 1.0 < t_arrive {
                        continue;
                    }
                }
                let gap = d - 1.0;
                if best.is_none_or(|g| gap < g) {
                    best = Some(gap);
                }
            }
        }
        best
    }

    fn accel(&self, i: usize, leader: Option<Neighbour>, crosswalk: Option<f64>) -> f64 {
        let me = &self.vehicles[i];
        if let Some(b) = me.brake.filter(|b| self.steps >= b.from_step) {
            return if me.v > 0.0 { -b.decel } else { 0.0 };
        }
        let p = me.idm;
        let v0 = me.desired_speed().max(0.0);
        let obstacles: Vec<(f64, f64)> = leader.map(|l| (l.gap, l.v)).into_iter().collect();
        let mut target = p.accel(me.v, v0, &obstacles).clamp(-MAX_BRAKE, p.max_accel);
        // Stop lines (yielding at a conflict or a crossing): a near-constant deceleration to
        // the line once it needs a fair share of the comfortable one, and creeping up to it.
        for gap in [self.yield_gap(i), crosswalk].into_iter().flatten() {
            target = target.min(stop_accel(me.v, gap, p.comfort_decel));
        }
        // Jerk-limited, except when hard braking is needed.
        let lo = if target < -3.0 {
            -MAX_BRAKE
        } else {
            me.a - JERK_DOWN * SCENE_DT
        };
        target.clamp(lo, me.a + JERK_UP * SCENE_DT)
    }

    fn yaw_rate(&self, i: usize) -> f64 {
        let me = &self.vehicles[i];
        let look = (3.0 + 0.6 * me.v).clamp(4.0, 15.0);
        // The offset the lateral dynamics will have reached by the look-ahead point.
        let t_look = look / me.v.max(1.0);
        let target_off = me.offset_target();
        let mut off = me.offset + me.offset_rate * t_look;
        if (target_off - me.offset) * (target_off - off) < 0.0 {
            off = target_off;
        }
        let target = me.path.pose_at(me.s + look).compose(&Pose2::new(0.0, off, 0.0));
        let local = me.pose.relative(&target);
        let alpha = local.y.atan2(local.x);
        let curvature = 2.0 * alpha.sin() / look;
        let w = (me.v * curvature).clamp(-MAX_YAW_RATE, MAX_YAW_RATE);
        let dw = MAX_YAW_ACCEL * SCENE_DT;
        w.clamp(me.yaw_rate - dw, me.yaw_rate + dw)
    }

    /// MOBIL: the route to change onto now, the new follower's id, and whether it is a
    /// scripted change.
    fn lane_change(&self, i: usize, leader: Option<Neighbour>) -> Option<(usize, Option<u32>, bool)> {
        let me = &self.vehicles[i];
        let route = me.route?;
        let forced = me
            .forced_change
            .filter(|f| (f.from_step..=f.until_step).contains(&self.steps));
        let lc = me.lane_change;
        if lc.is_none() && forced.is_none() {
            return None;
        }
        if me.v < 2.0 || me.nudge.is_some() || (me.offset - me.base_offset).abs() > 0.3 {
            return None;
        }
        if forced.is_none() && !(self.steps + me.id as usize).is_multiple_of(5) {
            return None;
        }
        if me.last_change.is_some_and(|l| self.steps < l + LANE_CHANGE_COOLDOWN) {
            return None;
        }
        let in_junction_soon = |spans: &[(f64, f64, u32)], s: f64| {
            spans
                .iter()
                .any(|&(a, b, lane)| !self.merges.iter().any(|m| m.0 == lane || m.1 == lane) && s > a - 40.0 && s < b)
        };
        if in_junction_soon(&me.junction_spans, me.s) {
            return None;
        }
        let v0 = me.desired_speed().max(0.0);
        let here = leader.map(|l| vec![(l.gap, l.v)]).unwrap_or_default();
        let a_here = me.idm.accel(me.v, v0, &here);
        // The lane ends ahead: the closer, the stronger the urge to leave it.
        let urge = self.routes.get(route).and_then(|r| r.lane_end).map_or(0.0, |end| {
            let d = end - me.s;
            if d < 250.0 {
                0.6 + 4.0 * (1.0 - d.max(0.0) / 250.0)
            } else {
                0.0
            }
        });
        let candidates: Vec<usize> = match forced {
            Some(f) => vec![f.target],
            None => self.neighbours.get(route).cloned().unwrap_or_default(),
        };
        let mut best: Option<(f64, usize, Option<u32>)> = None;
        for cand in candidates {
            let Some(rp) = self.routes.get(cand) else { continue };
            let (st, lat) = rp.path.project([me.pose.x, me.pose.y]);
            let dh = wrap_angle(me.pose.heading - rp.path.pose_at(st).heading);
            if !(2.0..=5.5).contains(&lat.abs()) || dh.abs() > 0.3 {
                continue;
            }
            if rp.lane_end.is_some_and(|e| st > e - 80.0) || in_junction_soon(&rp.spans, st) {
                continue;
            }
            let (ahead, behind) = self.neighbours_on(i, cand, &rp.path, st, rp.lane_width);
            let strict = forced.is_none();
            if let Some(a) = ahead {
                if a.gap < if strict { 2.0 + 0.4 * me.v } else { 1.5 + 0.2 * me.v } {
                    continue;
                }
            }
            let there = ahead.map(|a| vec![(a.gap, a.v)]).unwrap_or_default();
            let a_there = me.idm.accel(me.v, v0, &there);
            // Not into a gap it would have to brake hard in itself.
            let own_safe = forced.map_or(lc.map_or(2.0, |l| l.safe_decel), |fc| fc.safe_decel);
            if a_there < -own_safe {
                continue;
            }
            let mut follower_loss = 0.0;
            let mut follower_id = None;
            if let Some(b) = behind {
                let f = &self.vehicles[b.index];
                let min_gap = if strict { 2.5 + 0.4 * f.v } else { 1.5 + 0.2 * f.v };
                if b.gap < min_gap {
                    continue;
                }
                let fv0 = if f.drives() { f.desired_speed() } else { f.v };
                let f_new = f.idm.accel(f.v, fv0, &[(b.gap, me.v)]);
                let safe = forced.map_or(lc.map_or(2.0, |l| l.safe_decel), |fc| fc.safe_decel);
                if f_new < -safe {
                    continue;
                }
                let f_old = match self.leader_of(b.index) {
                    Some(l) => f.idm.accel(f.v, fv0, &[(l.gap, l.v)]),
                    None => f.idm.accel(f.v, fv0, &[]),
                };
                follower_loss = f_old - f_new;
                follower_id = Some(f.id);
            }
            if let Some(fc) = forced {
                if follower_id != Some(fc.ahead_of) {
                    continue;
                }
                return Some((cand, follower_id, true));
            }
            let Some(lc) = lc else { continue };
            let gain = a_there - a_here - lc.politeness * follower_loss + urge;
            if gain > lc.threshold && best.is_none_or(|(g, ..)| gain > g) {
                best = Some((gain, cand, follower_id));
            }
        }
        best.map(|(_, c, f)| (c, f, false))
    }

    /// The nudge `i` should be making now: `Some(Some(n))` to start or extend one,
    /// `Some(None)` to end it, `None` to leave things as they are; and the obstacles it could
    /// pass but not yet (traffic beside), which it waits further back from.
    fn plan_nudge(&self, i: usize) -> (Option<Option<Nudge>>, Vec<usize>) {
        let me = &self.vehicles[i];
        let Some(clearance) = me.nudge_clearance else {
            return (None, vec![]);
        };
        let hw = 0.5 * me.width;
        // End a nudge once every obstacle in it is behind.
        let mut ending = false;
        if let Some(n) = &me.nudge {
            let passed = n.ids.iter().all(|&j| {
                let (sj, _, half_along, _, _) = Self::project_other(&me.path, me.s, &self.vehicles[j], 30.0);
                sj + half_along + 1.0 < me.s - me.rear
            });
            ending = passed;
        } else if (me.offset - me.base_offset).abs() > 0.5 {
            return (None, vec![]); // in the middle of a lane change
        }
        let v0 = me.desired_speed();
        let look = (12.0 + 3.5 * me.v).min(70.0);
        let mut found: Vec<(usize, f64, f64, f64)> = vec![]; // (index, s, half along, required offset)
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i || o.is_walker() || !self.perceives(i, j) {
                continue;
            }
            let slow_cyclist = o.class == AgentClass::Cyclist && o.v < 0.7 * v0 && me.class != AgentClass::Cyclist;
            let standing = o.is_static;
            if !standing && !slow_cyclist {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > look + 15.0 {
                continue;
            }
            let (sj, lat, half_along, half_across, dh) = Self::project_other(&me.path, me.s, o, 2.0);
            if sj - half_along < me.s - me.rear || sj - me.s > look || (slow_cyclist && dh.abs() > 0.5) {
                continue;
            }
            let lat_rel = lat - me.base_offset;
            if lat_rel.abs() > hw + half_across + 0.2 {
                continue; // not in the way
            }
            let clear = if standing { clearance } else { clearance + 0.5 };
            let req = if lat_rel < 0.0 {
                lat_rel + half_across + clear + hw
            } else {
                lat_rel - half_across - clear - hw
            };
            found.push((j, sj, half_along, req));
        }
        if let Some(n) = &me.nudge {
            if found.is_empty() || found.iter().all(|f| n.ids.contains(&f.0)) {
                return (ending.then_some(None), vec![]);
            }
        }
        if found.is_empty() {
            return (None, vec![]);
        }
        let side = found[0].3.signum();
        if found.iter().any(|f| f.3.signum() != side) {
            return (None, vec![]); // obstacles on both sides: stay behind
        }
        let mut req = found
            .iter()
            .map(|f| f.3)
            .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a });
        if let Some(n) = &me.nudge {
            if n.target.signum() == side && n.target.abs() > req.abs() {
                req = n.target;
            }
        }
        let in_lane = (0.5 * me.lane_width - hw - 0.1).max(0.0);
        let ids: Vec<usize> = found.iter().map(|f| f.0).collect();
        if req.abs() > in_lane + MAX_ENCROACH {
            return (None, vec![]);
        }
        // The footprint beside each obstacle must stay on the drivable area.
        let lat = me.base_offset + req;
        if !self.drivable.is_empty() {
            for &(_, sj, half_along, _) in &found {
                for ds in [-half_along, 0.0, half_along] {
                    let p = me.path.pose_at(sj + ds).compose(&Pose2::new(0.0, lat, 0.0));
                    let corners = box_corners(&p, me.length, me.width);
                    if !corners
                        .iter()
                        .all(|c| self.drivable.iter().any(|d| point_in_polygon(*c, d)))
                    {
                        return (None, vec![]);
                    }
                }
            }
        }
        // Reaching into the next lane: it must stay free while passing.
        if req.abs() > in_lane {
            let slowest = found.iter().map(|f| self.vehicles[f.0].v).fold(0.0, f64::max);
            let v_pass = me.v.max(4.0).min(v0.max(4.0)).max(slowest + 2.0);
            let end = found
                .iter()
                .map(|f| (f.1 + f.2 + me.rear + 3.0 - me.s) / (v_pass - self.vehicles[f.0].v).max(0.5))
                .fold(0.0, f64::max)
                + 1.5;
            if end > 10.0 {
                return (None, vec![]);
            }
            let mut t = 0.0;
            while t <= end {
                let p = me
                    .path
                    .pose_at(me.s + v_pass * t)
                    .compose(&Pose2::new(me.center_offset, lat, 0.0));
                let mine = box_corners(&p, me.length + 2.0, me.width + 0.8);
                for (k, o) in self.vehicles.iter().enumerate() {
                    if k == i || ids.contains(&k) || o.is_static {
                        continue;
                    }
                    let c = o.center();
                    if dist([c.x, c.y], [p.x, p.y]) > 40.0 + o.v * t {
                        continue;
                    }
                    let q = Pose2::new(
                        c.x + o.v * c.heading.cos() * t,
                        c.y + o.v * c.heading.sin() * t,
                        c.heading,
                    );
                    if quads_overlap(&mine, &box_corners(&q, o.length + 1.0, o.width + 0.4)) {
                        let waiting = ids.iter().copied().filter(|&k| self.vehicles[k].is_static).collect();
                        return (None, waiting);
                    }
                }
                t += 0.5;
            }
        }
        let mut all = ids;
        if let Some(n) = &me.nudge {
            for id in &n.ids {
                if !all.contains(id) {
                    all.push(*id);
                }
            }
        }
        (Some(Some(Nudge { target: req, ids: all })), vec![])
    }

    /// Whether pedestrian `i` at the kerb should let a vehicle pass first: one that is on the
    /// crossing, or coming and unable to stop comfortably before it.
    fn walker_waits(&self, i: usize) -> bool {
        let me = &self.vehicles[i];
        let Some(w) = &me.walker else { return false };
        let Some(crossing) = w.crossing else { return false };
        self.vehicles.iter().any(|o| {
            o.crosswalks.iter().any(|&(s0, s1, c)| {
                if c != crossing || (!o.drives() && o.replay.is_empty()) {
                    return false;
                }
                let d = s0 - o.s - o.front;
                if o.s - o.rear > s1 {
                    return false; // passed
                }
                if d <= 0.0 {
                    return true; // on it
                }
                o.v > 0.5 && d < o.v * o.v / (2.0 * PED_WAIT_DECEL) + 2.0 && d / o.v < 8.0
            })
        })
    }

    /// A pedestrian's speed for the next step.
    fn walker_speed(&self, i: usize) -> (f64, bool) {
        let me = &self.vehicles[i];
        let Some(w) = &me.walker else { return (0.0, false) };
        if self.steps < w.start_step {
            return (0.0, false);
        }
        let mut want = w.speed;
        let mut waiting = false;
        let end = w.path.length();
        if me.s >= end - 0.2 {
            want = 0.0;
        }
        let to_kerb = w.kerbs.0 - me.s;
        if w.crossing.is_some() && to_kerb > -0.05 && to_kerb < 0.6 + me.v * SCENE_DT {
            waiting = w.heeds_vehicles && self.walker_waits(i);
            if waiting {
                want = 0.0;
            }
        }
        // Do not walk into a vehicle.
        let ahead = me.pose.compose(&Pose2::new(0.8, 0.0, 0.0));
        let mine = box_corners(&ahead, me.length + 0.6, me.width);
        if self
            .vehicles
            .iter()
            .enumerate()
            .any(|(k, o)| k != i && !o.is_walker() && quads_overlap(&mine, &o.corners()))
        {
            want = 0.0;
        }
        let dv = (want - me.v).clamp(-2.0 * SCENE_DT, 1.0 * SCENE_DT);
        let mut v = (me.v + dv).max(0.0);
        if waiting {
            // Stop at the kerb, not on the road.
            v = v.min((to_kerb - 0.05).max(0.0) / SCENE_DT);
        }
        (v, waiting)
    }

    fn decide(&self, i: usize) -> Decision {
        let me = &self.vehicles[i];
        let mut d = Decision {
            accel: 0.0,
            yaw_rate: 0.0,
            change: None,
            nudge: None,
            wait_back: vec![],
            yielding: false,
            walker_waiting: false,
        };
        if me.is_walker() {
            let (v, waiting) = self.walker_speed(i);
            d.accel = v;
            d.walker_waiting = waiting;
            return d;
        }
        if !me.drives() {
            return d;
        }
        if let Some(c) = me.control {
            d.accel = c.accel;
            d.yaw_rate = c.yaw_rate;
            return d;
        }
        let leader = self.leader_of(i);
        let crosswalk = self.crosswalk_gap(i);
        d.yielding = crosswalk.is_some_and(|g| g < 40.0);
        d.accel = self.accel(i, leader, crosswalk);
        d.yaw_rate = self.yaw_rate(i);
        if !self.routes.is_empty() {
            d.change = self.lane_change(i, leader);
        }
        let (nudge, wait) = self.plan_nudge(i);
        d.nudge = nudge;
        d.wait_back = wait;
        d
    }

    /// Advances every vehicle by one step of 0.1 s.
    pub fn step(&mut self) {
        let decisions: Vec<Decision> = (0..self.vehicles.len()).map(|i| self.decide(i)).collect();
        self.steps += 1;
        let step_no = self.steps;
        let mut changed = vec![];
        for (i, d) in decisions.into_iter().enumerate() {
            let v = &mut self.vehicles[i];
            if let Some(s) = v.replay.get(step_no.min(v.replay.len().saturating_sub(1))) {
                v.pose = s.pose;
                v.v = s.speed();
                continue;
            }
            if v.is_static {
                continue;
            }
            if let Some(w) = &mut v.walker {
                w.waiting = d.walker_waiting;
                v.v = d.accel;
                v.s += v.v * SCENE_DT;
                let p = w.path.pose_at(v.s);
                v.pose = Pose2::new(p.x, p.y, p.heading);
                continue;
            }
            if d.yielding {
                self.events.push(Event::YieldPedestrian {
                    step: step_no,
                    id: v.id,
                });
            }
            if let Some(n) = d.nudge {
                v.nudge = n;
            }
            v.wait_back = d.wait_back;
            let state = EgoState {
                x: v.pose.x,
                y: v.pose.y,
                v: v.v,
                heading: v.pose.heading,
            };
            let (a, w) = (d.accel, d.yaw_rate);
            let next = step(&state, Action { accel: a, yaw_rate: w }, SCENE_DT);
            // A stop within the step means the deceleration actually applied was less.
            v.a = if next.v == 0.0 && a < 0.0 { -v.v / SCENE_DT } else { a };
            v.yaw_rate = w;
            v.v = next.v;
            v.pose = Pose2::new(next.x, next.y, next.heading);
            let (s, _) = v
                .path
                .project_window([next.x, next.y], v.s - 1.0, v.s + v.v * SCENE_DT + 3.0);
            v.s = s.max(v.s);
            // The lateral offset: critically damped towards its target, rate-limited.
            let target = v.offset_target();
            let acc = (LAT_OMEGA * LAT_OMEGA * (target - v.offset) - 2.0 * LAT_OMEGA * v.offset_rate)
                .clamp(-LAT_ACCEL, LAT_ACCEL);
            // Slower sideways at low speed: the heading of the move stays that of a lane change.
            let lat_max = v.lateral_speed.min(0.4 + 0.1 * v.v);
            v.offset_rate = (v.offset_rate + acc * SCENE_DT).clamp(-lat_max, lat_max);
            v.offset += v.offset_rate * SCENE_DT;
            if let Some((to, follower, forced)) = d.change {
                changed.push((i, to, follower, forced));
            }
        }
        for (i, to, follower, forced) in changed {
            let Some(route) = self.routes.get(to).cloned() else {
                continue;
            };
            let from = self.vehicles[i].route.unwrap_or(to);
            self.vehicles[i].switch_route(to, &route, step_no);
            if forced {
                self.vehicles[i].forced_change = None;
            }
            self.refresh_conflicts(i);
            self.events.push(Event::LaneChange {
                step: step_no,
                id: self.vehicles[i].id,
                from,
                to,
                follower,
                forced,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(id: u32, s: f64, v: f64, speed_factor: f64) -> Vehicle {
        let path = Path::new(&[[0.0, 0.0], [1000.0, 0.0]]);
        let idm = Idm {
            speed_factor,
            ..Idm::default()
        };
        Vehicle::on_path(
            id,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            path,
            &[15.0, 15.0],
            vec![],
            s,
            v,
            idm,
        )
    }

    #[test]
    fn follower_keeps_a_gap_behind_a_slow_leader() {
        let mut sim = Simulation::new(vec![car(1, 40.0, 5.0, 0.33), car(2, 0.0, 15.0, 1.0)]);
        for _ in 0..300 {
            sim.step();
        }
        let (l, f) = (&sim.vehicles[0], &sim.vehicles[1]);
        let gap = l.s - f.s - 4.5;
        assert!(gap > 3.0 && gap < 20.0, "gap {gap}");
        assert!((f.v - l.v).abs() < 0.5, "speeds {} {}", f.v, l.v);
    }

    #[test]
    fn stops_behind_a_standing_car() {
        let mut standing = car(1, 60.0, 0.0, 1.0);
        standing.is_static = true;
        let mut sim = Simulation::new(vec![standing, car(2, 0.0, 12.0, 1.0)]);
        for _ in 0..200 {
            sim.step();
        }
        let f = &sim.vehicles[1];
        assert!(
            f.v < 0.1 && f.s < 60.0 - 4.5 && f.s > 60.0 - 4.5 - 6.0,
            "s {} v {}",
            f.s,
            f.v
        );
    }

    #[test]
    fn crossing_paths_yield() {
        let pa = Path::new(&[[-100.0, 0.0], [100.0, 0.0]]);
        let pb = Path::new(&[[0.0, -100.0], [0.0, 100.0]]);
        let idm = Idm::default();
        let a = Vehicle::on_path(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            pa,
            &[10.0; 2],
            vec![(90.0, 110.0, 10)],
            60.0,
            10.0,
            idm,
        );
        let b = Vehicle::on_path(
            2,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            pb,
            &[10.0; 2],
            vec![(90.0, 110.0, 11)],
            62.0,
            10.0,
            idm,
        );
        let mut sim = Simulation::new(vec![a, b]);
        let mut min_d = f64::INFINITY;
        for _ in 0..150 {
            sim.step();
            let (p, q) = (sim.vehicles[0].pose, sim.vehicles[1].pose);
            min_d = min_d.min(p.distance(&q));
        }
        assert!(min_d > 4.0, "vehicles came within {min_d} m");
    }

    /// Two parallel lanes along +x (route 0 at y = 0, route 1 at y = 3.5), 3.5 m wide.
    fn two_lanes() -> Vec<RoutePath> {
        [0.0, 3.5]
            .iter()
            .map(|&y| RoutePath {
                path: Path::new(&[[-100.0, y], [1000.0, y]]),
                limits: vec![15.0; 2],
                spans: vec![],
                crosswalks: vec![],
                lane_end: None,
                lane_width: 3.5,
            })
            .collect()
    }

    fn min_distance_gap(a: &Vehicle, b: &Vehicle) -> bool {
        quads_overlap(&a.corners(), &b.corners())
    }

    #[test]
    fn mobil_overtakes_a_slow_leader_smoothly() {
        let routes = two_lanes();
        let slow = Vehicle::on_route(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            0,
            &routes[0],
            60.0,
            0.0,
            5.0,
            Idm {
                speed_factor: 0.33,
                ..Idm::default()
            },
        );
        let mut fast = Vehicle::on_route(
            2,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            0,
            &routes[0],
            10.0,
            0.0,
            12.0,
            Idm::default(),
        );
        fast.lane_change = Some(LaneChange::default());
        let mut sim = Simulation::with_world(vec![slow, fast], routes, vec![vec![1], vec![0]], vec![], vec![]);
        let mut max_lat_acc: f64 = 0.0;
        for _ in 0..200 {
            sim.step();
            assert!(!min_distance_gap(&sim.vehicles[0], &sim.vehicles[1]), "collision");
            let f = &sim.vehicles[1];
            max_lat_acc = max_lat_acc.max((f.v * f.yaw_rate).abs());
        }
        let f = &sim.vehicles[1];
        assert_eq!(f.route, Some(1), "never changed lanes");
        assert!(matches!(sim.events[0], Event::LaneChange { from: 0, to: 1, .. }));
        assert!((f.pose.y - 3.5).abs() < 0.2, "ends at y = {}", f.pose.y);
        assert!(f.s > sim.vehicles[0].s + 10.0, "did not pass the slow car");
        assert!(max_lat_acc < 1.5, "lateral acceleration {max_lat_acc} m/s²");
        // The heading never swings more than a lane change needs.
        assert!(f.pose.heading.abs() < 0.2);
    }

    #[test]
    fn a_scripted_cut_in_takes_a_safe_gap_and_the_follower_brakes_without_collision() {
        let routes = two_lanes();
        // The follower (id 0) in lane 0; the cutter beside it in lane 1, slightly ahead, slower.
        let mut follower = Vehicle::on_route(
            0,
            AgentClass::Vehicle,
            (4.9, 2.3, 1.8),
            0,
            &routes[0],
            0.0,
            0.0,
            12.0,
            Idm {
                speed_factor: 0.8,
                ..Idm::default()
            },
        );
        follower.is_ego = true;
        let mut cutter = Vehicle::on_route(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            1,
            &routes[1],
            20.0,
            0.0,
            13.0,
            Idm {
                speed_factor: 0.7,
                ..Idm::default()
            },
        );
        cutter.forced_change = Some(ForcedChange {
            target: 0,
            from_step: 5,
            until_step: 80,
            ahead_of: 0,
            safe_decel: 3.0,
        });
        let mut sim = Simulation::with_world(vec![follower, cutter], routes, vec![vec![1], vec![0]], vec![], vec![]);
        let mut min_accel: f64 = 0.0;
        let mut changed_at = None;
        for _ in 0..120 {
            sim.step();
            let (f, c) = (&sim.vehicles[0], &sim.vehicles[1]);
            assert!(!min_distance_gap(f, c), "collision at step {}", sim.steps);
            if changed_at.is_none() && c.route == Some(0) {
                changed_at = Some(sim.steps);
                let gap = c.s - c.rear - (f.s + f.front);
                assert!(gap > 5.0, "cut in with a gap of {gap} m");
            }
            if changed_at.is_some() {
                min_accel = min_accel.min(sim.vehicles[0].a);
            }
        }
        changed_at.expect("the cut-in happened");
        assert!(sim.events.iter().any(|e| matches!(
            e,
            Event::LaneChange {
                follower: Some(0),
                forced: true,
                ..
            }
        )));
        assert!(
            min_accel < -0.5,
            "the follower did not brake for the cut-in ({min_accel})"
        );
        assert!(sim.vehicles[1].s > sim.vehicles[0].s, "the cutter ended behind");
    }

    fn crossing_walker(start_s: f64) -> Vehicle {
        // Walks from y = −7 to y = +7 over x = 40; the road is y ∈ [−4.5, 4.5].
        let walker = Walker {
            path: Path::new(&[[40.0, -7.0], [40.0, 7.0]]),
            kerbs: (2.5, 11.5),
            crossing: Some(0),
            speed: 1.3,
            start_step: 0,
            waiting: false,
            heeds_vehicles: true,
        };
        Vehicle::walking(9, (0.6, 0.6, 1.7), walker, start_s)
    }

    #[test]
    fn a_vehicle_stops_for_a_pedestrian_on_the_crossing_and_then_goes() {
        let mut c = car(1, 0.0, 10.0, 1.0);
        c.yields_to_pedestrians = true;
        c.crosswalks = vec![(38.0, 42.0, 0)];
        let mut sim = Simulation::new(vec![c, crossing_walker(0.5)]);
        let mut slowest = f64::INFINITY;
        for _ in 0..250 {
            sim.step();
            let (v, p) = (&sim.vehicles[0], &sim.vehicles[1]);
            assert!(!quads_overlap(&v.corners(), &p.corners()), "hit the pedestrian");
            // While the pedestrian is in front of it, the car stays off the crossing.
            if p.pose.y.abs() < 2.0 {
                assert!(v.s + v.front < 38.0, "on the crossing with the pedestrian in front");
                slowest = slowest.min(v.v);
            }
        }
        assert!(
            slowest < 0.5,
            "did not stop or creep for the pedestrian ({slowest} m/s)"
        );
        assert!(sim.vehicles[0].s > 60.0, "never went on");
        assert!(sim
            .events
            .iter()
            .any(|e| matches!(e, Event::YieldPedestrian { id: 1, .. })));
    }

    #[test]
    fn a_pedestrian_waits_for_a_vehicle_that_cannot_stop() {
        let mut c = car(1, 20.0, 14.0, 1.0);
        c.yields_to_pedestrians = true;
        c.crosswalks = vec![(38.0, 42.0, 0)];
        // At the kerb as the car is 14 m away at 14 m/s.
        let mut sim = Simulation::new(vec![c, crossing_walker(2.3)]);
        let mut waited = false;
        for _ in 0..60 {
            sim.step();
            let (v, p) = (&sim.vehicles[0], &sim.vehicles[1]);
            assert!(!quads_overlap(&v.corners(), &p.corners()), "collision");
            waited |= p.walker.as_ref().is_some_and(|w| w.waiting);
        }
        assert!(waited, "the pedestrian never waited");
        assert!(
            sim.vehicles[0].a > -3.0 || sim.vehicles[0].v > 10.0,
            "the car braked hard anyway"
        );
        assert!(
            sim.vehicles[1].walker.as_ref().unwrap().on_road(sim.vehicles[1].s),
            "never crossed"
        );
    }

    #[test]
    fn nudges_past_an_intruding_parked_car_when_the_next_lane_is_free() {
        // Lane 0 along y = 0 (3.5 m wide); drivable y ∈ [−4.5, 5.25] (parking strip on the right).
        let mut parked = car(1, 50.0, 0.0, 1.0);
        parked.is_static = true;
        parked.pose = Pose2::new(50.0, -2.0, 0.0); // its left side 1.05 m into the lane
        let mut me = car(2, 0.0, 10.0, 1.0);
        me.width = 2.3;
        me.nudge_clearance = Some(0.5);
        let mut sim = Simulation::new(vec![parked, me]);
        sim.drivable = vec![vec![[-100.0, -4.5], [1000.0, -4.5], [1000.0, 5.25], [-100.0, 5.25]]];
        let mut max_y: f64 = 0.0;
        for _ in 0..150 {
            sim.step();
            let v = &sim.vehicles[1];
            assert!(
                !quads_overlap(&v.corners(), &sim.vehicles[0].corners()),
                "hit the parked car"
            );
            max_y = max_y.max(v.pose.y);
        }
        let v = &sim.vehicles[1];
        assert!(
            v.s > 80.0 && v.v > 5.0,
            "stuck behind the parked car: s {} v {}",
            v.s,
            v.v
        );
        assert!(max_y > 0.5 && max_y < 1.9, "lateral offset {max_y}");
        assert!(
            v.pose.y.abs() < 0.2,
            "did not come back to the lane centre: {}",
            v.pose.y
        );
    }
}
