//! A road user of the simulation (driving, walking, standing or replaying a track), its
//! construction and kinematic state, and the route and walk paths it follows.

use super::driver::{speed_caps, Idm, LaneChange};
use super::scripts::{BrakeScript, ForcedChange, Unseen};
use crate::geometry::{box_corners, Path, P2};
use crate::scene::{AgentClass, TrackState};
use tisa_core::kinematics::Action;
use tisa_core::se2::wrap_angle;
use tisa_core::Pose2;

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

/// Deceleration used to plan ahead for slower stretches (m/s²).
const PLAN_DECEL: f64 = 1.2;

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
    pub(super) fn desired_speed(&self) -> f64 {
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

    pub(super) fn is_walker(&self) -> bool {
        self.walker.is_some()
    }

    /// Drives (rather than walks, stands or replays).
    pub(super) fn drives(&self) -> bool {
        !self.is_static && self.replay.is_empty() && self.walker.is_none()
    }

    /// The box corners at the current pose.
    pub fn corners(&self) -> [P2; 4] {
        box_corners(&self.center(), self.length, self.width)
    }

    /// The offset the lateral dynamics head for.
    pub(super) fn offset_target(&self) -> f64 {
        self.base_offset + self.nudge.as_ref().map_or(0.0, |n| n.target)
    }

    /// Moves the vehicle onto `route`, keeping its pose: the lateral offset becomes its
    /// distance from the new path and then decays (the lane change itself).
    pub(super) fn switch_route(&mut self, index: usize, route: &RoutePath, step: usize) {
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
