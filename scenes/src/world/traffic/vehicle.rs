//! A road user of the simulation: what every one has (its box, its place on a path, its
//! kinematic state), what it does (drives, walks, stands or replays a track: [`Behaviour`]),
//! and the route and walk paths it follows.

use super::driver::{speed_caps, Idm, LaneChange};
use super::scripts::{BrakeScript, ForcedChange, Unseen};
use crate::geometry::{box_corners, Path, P2};
use crate::scene::{AgentClass, Body, TrackState};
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

/// A road user: its box, where it is on its path and how it moves, and what it does each step
/// (its [`Behaviour`]).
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
    /// (s_start, s_end, crossing) of zebra crossings on the path.
    pub crosswalks: Vec<(f64, f64, usize)>,
    /// Index of the simulation's route this road user is on (lane changes need one).
    pub route: Option<usize>,
    pub lane_width: f64,
    pub s: f64,
    /// Lateral offset from the path (m, left positive); a driver's steering follows it.
    pub offset: f64,
    pub pose: Pose2,
    pub v: f64,
    pub a: f64,
    pub yaw_rate: f64,
    pub behaviour: Behaviour,
}

/// What a road user does each step.
#[derive(Debug, Clone)]
pub enum Behaviour {
    /// Drives along its path: car-following, steering, lane changes, nudges and yielding, or
    /// the actions given from outside (`Driver::control`).
    Drives(Box<Driver>),
    /// Walks its own path (a pedestrian).
    Walks(Walker),
    /// Stands where it is for the whole scene (a parked car).
    Stands,
    /// Is not simulated but replays a track.
    Replays(Replay),
}

/// A track a road user replays instead of being simulated.
#[derive(Debug, Clone, PartialEq)]
pub struct Replay {
    /// Box-centre states, one per step (the first is the initial state); the last is held
    /// after the end.
    pub track: Vec<TrackState>,
    /// The road user replayed stands (a parked car stays one in what the simulation reports).
    pub stands: bool,
}

/// What only a driving vehicle has: its driving style, the manoeuvres under way and the
/// generator's scripts.
#[derive(Debug, Clone)]
pub struct Driver {
    pub idm: Idm,
    /// Speed cap at each path point (speed limit × factor, curves).
    pub speed_cap: Vec<f64>,
    /// MOBIL lane changes; `None`: keeps its lane.
    pub lane_change: Option<LaneChange>,
    pub forced_change: Option<ForcedChange>,
    /// Step of the last lane change.
    pub last_change: Option<usize>,
    /// The rate of the lateral offset, the resting offset (cyclists keep to the kerb) and the
    /// rate limit.
    pub offset_rate: f64,
    pub base_offset: f64,
    pub lateral_speed: f64,
    /// Clearance kept when nudging past an obstacle; `None`: never nudges.
    pub nudge_clearance: Option<f64>,
    pub nudge: Option<Nudge>,
    /// Obstacles it could nudge past but not now (it waits further back).
    pub wait_back: Vec<usize>,
    pub yields_to_pedestrians: bool,
    /// A road user it ignores until a step.
    pub unseen: Option<Unseen>,
    pub brake: Option<BrakeScript>,
    /// Driven from outside the simulation (the closed-loop ego): the next step applies this
    /// action instead of one the driver decides. The others see it as any vehicle on its path.
    pub control: Option<Action>,
}

impl Driver {
    /// A driver of `idm` on a path with speed caps `speed_cap`, keeping its lane, no scripts.
    fn new(idm: Idm, speed_cap: Vec<f64>) -> Driver {
        Driver {
            idm,
            speed_cap,
            lane_change: None,
            forced_change: None,
            last_change: None,
            offset_rate: 0.0,
            base_offset: 0.0,
            lateral_speed: 1.0,
            nudge_clearance: None,
            nudge: None,
            wait_back: vec![],
            yields_to_pedestrians: false,
            unseen: None,
            brake: None,
            control: None,
        }
    }

    /// The lateral offset the lateral dynamics head for.
    pub(super) fn offset_target(&self) -> f64 {
        self.base_offset + self.nudge.as_ref().map_or(0.0, |n| n.target)
    }
}

impl Vehicle {
    /// Places a driving vehicle on `path` at arc length `s`, heading along it.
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
        let speed_cap = speed_caps(&path, limits, &idm);
        let behaviour = Behaviour::Drives(Box::new(Driver::new(idm, speed_cap)));
        Vehicle::placed(id, class, dims, path, junction_spans, s, v, behaviour)
    }

    /// A road user of `behaviour` on `path` at arc length `s`, heading along it.
    #[allow(clippy::too_many_arguments)]
    fn placed(
        id: u32,
        class: AgentClass,
        dims: (f64, f64, f64),
        path: Path,
        junction_spans: Vec<(f64, f64, u32)>,
        s: f64,
        v: f64,
        behaviour: Behaviour,
    ) -> Vehicle {
        let (length, width, height) = dims;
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
            crosswalks: vec![],
            route: None,
            lane_width: 3.5,
            s,
            offset: 0.0,
            pose,
            v,
            a: 0.0,
            yaw_rate: 0.0,
            behaviour,
        }
    }

    /// A driving vehicle on route `index` of `route`, at arc length `s` and lateral offset
    /// `offset`.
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
        if let Behaviour::Drives(d) = &mut me.behaviour {
            d.base_offset = offset;
        }
        me.pose = me.pose.compose(&Pose2::new(0.0, offset, 0.0));
        me
    }

    /// A pedestrian at arc length `s` of its walk.
    pub fn walking(id: u32, dims: (f64, f64, f64), walker: Walker, s: f64) -> Vehicle {
        let path = walker.path.clone();
        Vehicle::placed(
            id,
            AgentClass::Pedestrian,
            dims,
            path,
            vec![],
            s,
            0.0,
            Behaviour::Walks(walker),
        )
    }

    /// A parked car (or other standing road user) at `pose`, on `path` at arc length `s`.
    pub fn standing(id: u32, class: AgentClass, dims: (f64, f64, f64), path: Path, s: f64, pose: Pose2) -> Vehicle {
        let mut me = Vehicle::placed(id, class, dims, path, vec![], s, 0.0, Behaviour::Stands);
        me.pose = pose;
        me
    }

    /// A road user that replays a recorded track (box-centre states at 0.1 s).
    pub fn replaying(id: u32, class: AgentClass, dims: (f64, f64, f64), track: Vec<TrackState>) -> Vehicle {
        let first = track.first().copied().unwrap_or_default();
        let replay = Behaviour::Replays(Replay { track, stands: false });
        let mut me = Vehicle::placed(id, class, dims, Path::new(&[]), vec![], 0.0, first.speed(), replay);
        me.pose = first.pose;
        me
    }

    /// From now on replays `track` (box-centre states, one per step counted from the
    /// simulation's start) instead of being simulated; a standing road user stays one.
    pub fn replay(&mut self, track: Vec<TrackState>) {
        let stands = self.is_static();
        self.behaviour = Behaviour::Replays(Replay { track, stands });
    }

    /// The driving state, if this road user drives.
    pub fn driver(&self) -> Option<&Driver> {
        match &self.behaviour {
            Behaviour::Drives(d) => Some(d),
            _ => None,
        }
    }

    pub fn driver_mut(&mut self) -> Option<&mut Driver> {
        match &mut self.behaviour {
            Behaviour::Drives(d) => Some(d),
            _ => None,
        }
    }

    /// The walk, if this road user walks.
    pub fn walker(&self) -> Option<&Walker> {
        match &self.behaviour {
            Behaviour::Walks(w) => Some(w),
            _ => None,
        }
    }

    /// Stands for the whole scene (what the simulation reports as `is_static`), or replays a
    /// road user that did.
    /// What a scene or an episode records of it besides its states.
    pub fn body(&self) -> Body {
        Body {
            id: self.id,
            class: self.class,
            length: self.length,
            width: self.width,
            height: self.height,
            is_static: self.is_static(),
        }
    }

    pub fn is_static(&self) -> bool {
        matches!(
            self.behaviour,
            Behaviour::Stands | Behaviour::Replays(Replay { stands: true, .. })
        )
    }

    pub(super) fn is_walker(&self) -> bool {
        matches!(self.behaviour, Behaviour::Walks(_))
    }

    /// Drives (rather than walks, stands or replays).
    pub fn drives(&self) -> bool {
        matches!(self.behaviour, Behaviour::Drives(_))
    }

    /// The car-following model: a driver's own, and the default one for a road user that
    /// does not drive (MOBIL asks how any follower would brake for a vehicle changing in).
    pub fn idm(&self) -> Idm {
        self.driver().map_or_else(Idm::default, |d| d.idm)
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

    /// The speed this road user wants now: a driver's looks ahead for slower stretches of its
    /// path; any other keeps the speed it has.
    pub(super) fn desired_speed(&self) -> f64 {
        let Some(driver) = self.driver() else {
            return self.v;
        };
        let pts = &self.path.s;
        let start = pts.partition_point(|&x| x < self.s).saturating_sub(1);
        let mut v = f64::INFINITY;
        for (s, cap) in pts.iter().zip(&driver.speed_cap).skip(start) {
            let d = (s - self.s).max(0.0);
            if d > 120.0 {
                break;
            }
            v = v.min((cap * cap + 2.0 * PLAN_DECEL * d).sqrt());
        }
        if v.is_finite() {
            v
        } else {
            driver.speed_cap.last().copied().unwrap_or(10.0)
        }
    }

    /// The box corners at the current pose.
    pub fn corners(&self) -> [P2; 4] {
        box_corners(&self.center(), self.length, self.width)
    }

    /// Moves the vehicle onto `route`, keeping its pose: the lateral offset becomes its
    /// distance from the new path and then decays (the lane change itself).
    pub(super) fn switch_route(&mut self, index: usize, route: &RoutePath, step: usize) {
        let (s, lat) = route.path.project([self.pose.x, self.pose.y]);
        self.path = route.path.clone();
        self.junction_spans = route.spans.clone();
        self.crosswalks = route.crosswalks.clone();
        self.lane_width = route.lane_width;
        self.s = s;
        self.offset = lat;
        self.route = Some(index);
        if let Behaviour::Drives(d) = &mut self.behaviour {
            d.speed_cap = speed_caps(&self.path, &route.limits, &d.idm);
            d.offset_rate = 0.0;
            d.last_change = Some(step);
            d.nudge = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::simulation::Simulation;
    use super::super::test_car::car;
    use super::*;

    fn track(x0: f64, steps: usize) -> Vec<TrackState> {
        (0..=steps)
            .map(|k| TrackState {
                pose: Pose2::new(x0 + k as f64 * 0.5, 0.0, 0.0),
                velocity: [5.0, 0.0],
            })
            .collect()
    }

    #[test]
    fn a_replayed_road_user_follows_its_track_and_a_parked_one_stays_static() {
        let path = Path::new(&[[0.0, 0.0], [100.0, 0.0]]);
        let mut parked = Vehicle::standing(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            path,
            20.0,
            Pose2::new(20.0, 0.0, 0.0),
        );
        let mut driving = car(2, 40.0, 5.0, 1.0);
        assert!(parked.is_static() && !parked.drives());
        assert!(driving.drives() && !driving.is_static());
        parked.replay(vec![parked.center_state(); 4]);
        driving.replay(track(40.0, 3));
        assert!(
            parked.is_static() && !parked.drives(),
            "a replayed parked car is still reported static"
        );
        assert!(!driving.is_static() && !driving.drives() && driving.driver().is_none());
        let mut sim = Simulation::new(vec![parked, driving]);
        for k in 1..=6 {
            sim.step();
            // The track's state of the step, and its last one held after its end.
            let x = 40.0 + k.min(3) as f64 * 0.5;
            assert_eq!(sim.vehicles[1].pose, Pose2::new(x, 0.0, 0.0), "step {k}");
            assert_eq!(sim.vehicles[1].v, 5.0);
            assert_eq!(sim.vehicles[0].pose, Pose2::new(20.0, 0.0, 0.0));
        }
    }

    #[test]
    fn only_drivers_have_a_car_following_model_of_their_own() {
        let mut c = car(1, 0.0, 5.0, 0.5);
        assert_eq!(c.idm().speed_factor, 0.5);
        c.behaviour = Behaviour::Stands;
        assert_eq!(c.idm(), Idm::default());
        // A road user that does not drive wants the speed it has.
        c.v = 3.0;
        assert_eq!(c.desired_speed(), 3.0);
    }
}
