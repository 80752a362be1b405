//! The scene: one moment of the world around the ego, with its past and future.
//!
//! World frame throughout (metres, radians). This JSON is also the server's structured `scene`
//! input, so every field a caller may not have is optional (`serde(default)`): a minimal scene
//! is an ego state, some agents and a map, all in the ego frame (ego pose = identity). Every
//! struct refuses fields it does not know: a misspelled key is an error, not a default.

use crate::error::SceneError;
use serde::{Deserialize, Serialize};
use tisa_core::{Command, Pose2, VehicleParams};

/// Spacing of all tracks, seconds.
pub const SCENE_DT: f64 = 0.1;
/// History states before t stored per track (1.5 s).
pub const HISTORY_STEPS: usize = 15;
/// Future states after t stored per track (5 s).
pub const FUTURE_STEPS: usize = 50;

/// The synthetic world's road layout. Statistics only: it does not change a plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Layout {
    #[default]
    Straight,
    Curved,
    Intersection,
    TJunction,
    /// A straight road whose kerb-side forward lane ends and merges into its neighbour (lane
    /// drop); world version 3.
    Merge,
}

impl Layout {
    pub const ALL: [Layout; 5] = [
        Layout::Straight,
        Layout::Curved,
        Layout::Intersection,
        Layout::TJunction,
        Layout::Merge,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Layout::Straight => "straight",
            Layout::Curved => "curved",
            Layout::Intersection => "intersection",
            Layout::TJunction => "t_junction",
            Layout::Merge => "merge",
        }
    }

    pub fn from_index(i: u8) -> Option<Layout> {
        Layout::ALL.get(i as usize).copied()
    }

    pub fn index(self) -> u8 {
        Layout::ALL.iter().position(|&l| l == self).unwrap_or(0) as u8
    }
}

/// NAVSIM's object classes. Hitting a `static_object` scores ½, any other class 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum AgentClass {
    #[default]
    Vehicle,
    Pedestrian,
    Cyclist,
    /// NAVSIM's static objects (cones, barriers, generic objects): not an agent, so hitting one
    /// scores ½. Parked cars are vehicles.
    StaticObject,
}

impl AgentClass {
    /// The class id of `tisa_core::example::ObjectBox`.
    pub fn id(self) -> u8 {
        match self {
            AgentClass::Vehicle => 0,
            AgentClass::Pedestrian => 1,
            AgentClass::Cyclist => 2,
            AgentClass::StaticObject => 3,
        }
    }

    pub fn from_id(id: u8) -> Option<AgentClass> {
        match id {
            0 => Some(AgentClass::Vehicle),
            1 => Some(AgentClass::Pedestrian),
            2 => Some(AgentClass::Cyclist),
            3 => Some(AgentClass::StaticObject),
            _ => None,
        }
    }
}

/// A state of a track: a pose (an agent's box centre, the ego's rear axle) and its velocity, both
/// in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct TrackState {
    /// World frame: an agent's box centre, the ego's rear axle.
    pub pose: Pose2,
    /// (vx, vy) in the world frame, m/s (not the ego frame, even in the ego's history).
    #[serde(default)]
    #[cfg_attr(feature = "schema", schema(min_items = 2, max_items = 2))]
    pub velocity: [f64; 2],
}

impl TrackState {
    pub fn speed(&self) -> f64 {
        self.velocity[0].hypot(self.velocity[1])
    }
}

/// Another road user: an oriented box (centre pose) with its tracks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Agent {
    /// Unique within the scene.
    #[serde(deserialize_with = "crate::integer::one")]
    pub id: u32,
    /// Rendered (LiDAR intensity) and scored (a static object scores ½ when hit).
    #[serde(default)]
    pub class: AgentClass,
    /// Of the box along its heading, m.
    pub length: f64,
    /// Of the box across its heading, m.
    pub width: f64,
    /// Of the box, m (default 1.6); the rendered LiDAR sweep and camera see it.
    #[serde(default = "default_height")]
    pub height: f64,
    /// The state at t: the pose of the box centre (not a rear axle), world frame.
    pub state: TrackState,
    /// Parked or otherwise never moving: held where it is instead of moving on at constant
    /// velocity. Read only when scoring (`"select": "score"`).
    #[serde(default)]
    pub is_static: bool,
    /// States at t − k·0.1 s, oldest first, t itself excluded (box centres, world frame). Read by
    /// the past LiDAR sweep of models that have one (its pose 0.5 s before t; a shorter history
    /// is extrapolated back at constant velocity) and by the constant-acceleration forecast of
    /// `"select": "score"` (its last 0.5 s).
    #[serde(default)]
    pub history: Vec<TrackState>,
    /// States at t + k·0.1 s, k = 1, 2, … (the recorded future). Accepted but unused by the
    /// server: a plan sees only the present and the past.
    #[serde(default)]
    pub future: Vec<TrackState>,
}

fn default_height() -> f64 {
    1.6
}

/// What a road user is, apart from where it is: its id, class and box, and whether it ever
/// moves. An [`Agent`] is a body with its track.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub id: u32,
    pub class: AgentClass,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    pub is_static: bool,
}

impl Agent {
    /// `body` at `state` (t), with its states before t and its recorded future after.
    pub fn new(body: Body, state: TrackState, history: Vec<TrackState>, future: Vec<TrackState>) -> Agent {
        Agent {
            id: body.id,
            class: body.class,
            length: body.length,
            width: body.width,
            height: body.height,
            state,
            is_static: body.is_static,
            history,
            future,
        }
    }

    /// The state `k` steps of 0.1 s after t (k < 0: history). Beyond the stored track the last
    /// known state is extrapolated at constant velocity.
    pub fn state_at(&self, k: i64) -> TrackState {
        if k == 0 {
            return self.state;
        }
        if k > 0 {
            let ku = k as usize;
            if ku <= self.future.len() {
                return self.future[ku - 1];
            }
            let (last, at) = match self.future.last() {
                Some(s) => (*s, self.future.len()),
                None => (self.state, 0),
            };
            if self.is_static {
                return last;
            }
            let dt = (ku - at) as f64 * SCENE_DT;
            let mut s = last;
            s.pose.x += last.velocity[0] * dt;
            s.pose.y += last.velocity[1] * dt;
            return s;
        }
        let back = (-k) as usize;
        if back <= self.history.len() {
            self.history[self.history.len() - back]
        } else {
            self.history.first().copied().unwrap_or(self.state)
        }
    }
}

/// The kind of line painted at a lane's edge, 0.15 m wide (`raster::LINE_WIDTH`); a dashed line
/// is painted 3 m in every 9 m (`raster::DASH_ON`, `DASH_PERIOD`), measured from the start of
/// the lane's centreline. Double and mixed lines are `solid`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum LineType {
    #[default]
    None,
    Dashed,
    Solid,
}

impl LineType {
    pub fn from_index(i: u8) -> Option<LineType> {
        [LineType::None, LineType::Dashed, LineType::Solid]
            .get(i as usize)
            .copied()
    }

    pub fn index(self) -> u8 {
        match self {
            LineType::None => 0,
            LineType::Dashed => 1,
            LineType::Solid => 2,
        }
    }
}

/// A lane or a junction connector: a centreline with one width.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Lane {
    /// An integer id, unique within the map (map string ids to integers when converting).
    #[serde(deserialize_with = "crate::integer::one")]
    pub id: u32,
    /// Centreline in the direction of travel, world frame: [x, y] points, m, at least 2.
    pub centerline: Vec<[f64; 2]>,
    /// m; the lane is the centreline ± width/2 (its painted lines, and the scorer's
    /// "multiple lanes").
    pub width: f64,
    /// Ids of the lanes that continue this one, each a lane of this map. Checked, but unused by
    /// the server.
    #[serde(default, deserialize_with = "crate::integer::many")]
    pub successors: Vec<u32>,
    /// m/s (default 13.9). Checked, but unused by the server (PDM-Closed's target speed).
    #[serde(default = "default_speed_limit")]
    pub speed_limit: f64,
    /// The line along the lane's left edge, seen in its direction of travel (rendered).
    #[serde(default)]
    pub left_line: LineType,
    /// The line along the lane's right edge, seen in its direction of travel (rendered).
    #[serde(default)]
    pub right_line: LineType,
    /// A connector inside a junction. Accepted but unused by the server.
    #[serde(default)]
    pub in_junction: bool,
}

fn default_speed_limit() -> f64 {
    13.9
}

/// The map around the ego, world frame. A polygon is [[x, y], …] (m), at least 3 points, not
/// closed (the first point is not repeated).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Map {
    /// Lanes and junction connectors (their painted lines are rendered; scored with
    /// `"select": "score"`).
    #[serde(default)]
    pub lanes: Vec<Lane>,
    /// Drivable-area polygons (simple polygons, any orientation); their union is drivable.
    /// Rendered, and the drivable-area metric when scoring.
    #[serde(default)]
    pub drivable: Vec<Vec<[f64; 2]>>,
    /// Pedestrian crossings (painted zebras), polygons. Rendered.
    #[serde(default)]
    pub crosswalks: Vec<Vec<[f64; 2]>>,
    /// Junction areas (NAVSIM's intersection layer, used by the TTC rule), polygons. Read only
    /// when scoring.
    #[serde(default)]
    pub intersections: Vec<Vec<[f64; 2]>>,
}

impl Map {
    pub fn lane(&self, id: u32) -> Option<&Lane> {
        self.lanes.iter().find(|l| l.id == id)
    }
}

/// What happens in a generated scene, for filtering and statistics (world version 3; a scene
/// read from a version-2 shard or from JSON without the field has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum SceneTag {
    /// A vehicle near the ego changed lanes during the recorded 6.5 s.
    LaneChange,
    /// A vehicle changed into the ego's lane ahead of it (the ego was its new follower).
    CutIn,
    /// The map has a lane drop (the `merge` layout).
    Merge,
    /// A pedestrian was on a zebra crossing within 50 m of the ego.
    PedestrianCrossing,
    /// The expert stopped or slowed for a pedestrian at a crossing.
    YieldToPedestrian,
    /// The expert moved sideways within the drivable area to pass an obstacle in its lane.
    Nudge,
    /// A cyclist is among the agents.
    Cyclist,
    /// A vehicle stands in the ego's lane ahead and the expert notices it only at t (world
    /// version 4).
    StoppedLead,
    /// The vehicle ahead in the ego's lane brakes hard to a stop around t (world version 4).
    BrakingLead,
    /// A pedestrian steps onto the zebra ahead around t without waiting for the ego, and the
    /// expert notices them only then (world version 5).
    SuddenPedestrian,
}

impl SceneTag {
    /// In bit order: new tags go at the end, so stored bit sets keep their meaning.
    pub const ALL: [SceneTag; 10] = [
        SceneTag::LaneChange,
        SceneTag::CutIn,
        SceneTag::Merge,
        SceneTag::PedestrianCrossing,
        SceneTag::YieldToPedestrian,
        SceneTag::Nudge,
        SceneTag::Cyclist,
        SceneTag::StoppedLead,
        SceneTag::BrakingLead,
        SceneTag::SuddenPedestrian,
    ];

    pub fn name(self) -> &'static str {
        match self {
            SceneTag::LaneChange => "lane_change",
            SceneTag::CutIn => "cut_in",
            SceneTag::Merge => "merge",
            SceneTag::PedestrianCrossing => "pedestrian_crossing",
            SceneTag::YieldToPedestrian => "yield_to_pedestrian",
            SceneTag::Nudge => "nudge",
            SceneTag::Cyclist => "cyclist",
            SceneTag::StoppedLead => "stopped_lead",
            SceneTag::BrakingLead => "braking_lead",
            SceneTag::SuddenPedestrian => "sudden_pedestrian",
        }
    }

    /// The tags as a bit set (bit k = `ALL[k]`), as shards store them.
    pub fn to_bits(tags: &[SceneTag]) -> u32 {
        tags.iter()
            .map(|t| 1u32 << SceneTag::ALL.iter().position(|a| a == t).unwrap_or(0))
            .fold(0, |a, b| a | b)
    }

    /// The tags of a bit set, in `ALL` order; unknown bits are an error.
    pub fn from_bits(bits: u32) -> Result<Vec<SceneTag>, String> {
        if bits >> SceneTag::ALL.len() != 0 {
            return Err(format!("unknown scene tag bits {bits:#x}"));
        }
        Ok(SceneTag::ALL
            .iter()
            .enumerate()
            .filter(|(k, _)| bits & (1 << k) != 0)
            .map(|(_, t)| *t)
            .collect())
    }
}

/// The ego at t, with its past and (in generated scenes) its expert future.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema), schema(as = SceneEgo))]
#[serde(deny_unknown_fields)]
pub struct Ego {
    /// Rear-axle pose in the world frame (default the origin: the world at the ego). The plan
    /// comes back in the ego frame at t, whose origin is this rear axle.
    #[serde(default)]
    pub pose: Pose2,
    /// (vx, vy) in the ego frame (x forward, y left), m/s: `[speed, 0]` driving straight.
    #[serde(default)]
    #[cfg_attr(feature = "schema", schema(min_items = 2, max_items = 2))]
    pub velocity: [f64; 2],
    /// (ax, ay) in the ego frame, m/s² (ay = speed × yaw rate).
    #[serde(default)]
    #[cfg_attr(feature = "schema", schema(min_items = 2, max_items = 2))]
    pub acceleration: [f64; 2],
    /// NAVSIM's driving command, the turn the route takes at the next junction (default
    /// `straight`).
    #[serde(default)]
    pub command: Command,
    /// The footprint relative to the rear axle (default NAVSIM's Pacifica: wheelbase 3.089,
    /// width 2.297, front_length 4.049, rear_length 1.127, so the box centre is
    /// (front_length − rear_length) / 2 = 1.461 m ahead of the axle). Read only when scoring.
    #[serde(default)]
    pub vehicle: VehicleParams,
    /// Rear-axle states at t − k·0.1 s, oldest first, t itself excluded (velocity in the world
    /// frame). Read by the past LiDAR sweep of models that have one (where the ego was 0.5 s
    /// before t; a shorter history is extrapolated back at the velocity at t).
    #[serde(default)]
    pub history: Vec<TrackState>,
    /// The expert's rear-axle states at t + k·0.1 s, k = 1, 2, … (the ground truth). Accepted
    /// but unused by the server.
    #[serde(default)]
    pub future: Vec<TrackState>,
}

/// One moment t of a drive (docs/scene-format.md). The world frame is right-handed, x and y in
/// metres with y 90° counter-clockwise from x (x forward, y left along the road), headings in
/// radians counter-clockwise from +x; the world drives on the right. A simulator whose y axis
/// points down (or right) must mirror: negate y, headings, vy, ay and yaw rates going in, and
/// the plan's y and headings coming back. Tracks are sampled every 0.1 s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The generator seed (0 for scenes that came from elsewhere). It seeds the noise of the
    /// rendered LiDAR sweep, so it changes the plan.
    #[serde(default, deserialize_with = "crate::integer::one")]
    pub id: u64,
    /// Statistics only: it does not change the plan.
    #[serde(default)]
    pub layout: Layout,
    pub ego: Ego,
    /// Other road users and static obstacles, rendered and (with `"select": "score"`) scored.
    #[serde(default)]
    pub agents: Vec<Agent>,
    #[serde(default)]
    pub map: Map,
    /// Lane ids of the ego's route, in driving order, each a lane of `map.lanes`. Read only
    /// when scoring (progress along the joined centrelines; empty: straight ahead).
    #[serde(default, deserialize_with = "crate::integer::many")]
    pub route: Vec<u32>,
    /// What happens in the scene (sorted, no duplicates). Statistics only: it does not change
    /// the plan.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tags: Vec<SceneTag>,
}

fn finite_pose(p: &Pose2) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.heading.is_finite()
}

fn finite_state(s: &TrackState) -> bool {
    finite_pose(&s.pose) && s.velocity.iter().all(|v| v.is_finite())
}

fn bad(field: String, why: &str) -> SceneError {
    SceneError::Invalid {
        field,
        reason: why.to_string(),
    }
}

impl Scene {
    pub fn has_tag(&self, tag: SceneTag) -> bool {
        self.tags.contains(&tag)
    }

    /// Checks what a caller-provided scene must satisfy; the error names the field.
    pub fn validate(&self) -> Result<(), SceneError> {
        let e = &self.ego;
        if !finite_pose(&e.pose) {
            return Err(bad("ego.pose".into(), "must be finite"));
        }
        if !e.velocity.iter().chain(e.acceleration.iter()).all(|v| v.is_finite()) {
            return Err(bad("ego.velocity/acceleration".into(), "must be finite"));
        }
        let v = &e.vehicle;
        if !(v.width > 0.0 && v.front_length > 0.0 && v.rear_length >= 0.0 && v.wheelbase > 0.0) {
            return Err(bad("ego.vehicle".into(), "dimensions must be positive"));
        }
        for (name, track) in [("history", &e.history), ("future", &e.future)] {
            if let Some(i) = track.iter().position(|s| !finite_state(s)) {
                return Err(bad(format!("ego.{name}[{i}]"), "must be finite"));
            }
        }
        for (i, a) in self.agents.iter().enumerate() {
            if !(a.length > 0.0 && a.width > 0.0 && a.height > 0.0 && a.length.is_finite() && a.width.is_finite()) {
                return Err(bad(
                    format!("agents[{i}]"),
                    "length, width and height must be positive and finite",
                ));
            }
            if !finite_state(&a.state) {
                return Err(bad(format!("agents[{i}].state"), "must be finite"));
            }
            if a.history.iter().chain(a.future.iter()).any(|s| !finite_state(s)) {
                return Err(bad(format!("agents[{i}].history/future"), "must be finite"));
            }
        }
        let mut ids = std::collections::HashSet::new();
        for (i, l) in self.map.lanes.iter().enumerate() {
            if !ids.insert(l.id) {
                return Err(bad(format!("map.lanes[{i}].id"), "duplicate lane id"));
            }
            if l.centerline.len() < 2 {
                return Err(bad(format!("map.lanes[{i}].centerline"), "needs at least 2 points"));
            }
            if l.centerline.iter().flatten().any(|v| !v.is_finite()) {
                return Err(bad(format!("map.lanes[{i}].centerline"), "must be finite"));
            }
            if !(l.width > 0.0 && l.width.is_finite() && l.speed_limit > 0.0 && l.speed_limit.is_finite()) {
                return Err(bad(format!("map.lanes[{i}]"), "width and speed_limit must be positive"));
            }
        }
        for (i, l) in self.map.lanes.iter().enumerate() {
            if let Some(s) = l.successors.iter().find(|s| !ids.contains(s)) {
                return Err(bad(
                    format!("map.lanes[{i}].successors"),
                    &format!("unknown lane id {s}"),
                ));
            }
        }
        for (name, polys) in [
            ("drivable", &self.map.drivable),
            ("crosswalks", &self.map.crosswalks),
            ("intersections", &self.map.intersections),
        ] {
            for (i, p) in polys.iter().enumerate() {
                if p.len() < 3 || p.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(bad(
                        format!("map.{name}[{i}]"),
                        "a polygon needs at least 3 finite points",
                    ));
                }
            }
        }
        if let Some(r) = self.route.iter().find(|r| !ids.contains(r)) {
            return Err(bad("route".into(), &format!("unknown lane id {r}")));
        }
        Ok(())
    }

    /// The ego's route centreline (world frame), the lanes' centrelines joined in order.
    pub fn route_centerline(&self) -> Vec<[f64; 2]> {
        let mut pts: Vec<[f64; 2]> = Vec::new();
        for id in &self.route {
            if let Some(l) = self.map.lane(*id) {
                for p in &l.centerline {
                    let dup = pts.last().is_some_and(|q| (q[0] - p[0]).hypot(q[1] - p[1]) < 1e-3);
                    if !dup {
                        pts.push(*p);
                    }
                }
            }
        }
        pts
    }

    /// Rounds every stored number to f32 precision: what the shard codec keeps, so a scene read
    /// back equals the scene generated.
    pub fn quantize(&mut self) {
        fn q(v: &mut f64) {
            *v = *v as f32 as f64;
        }
        fn qp(p: &mut Pose2) {
            q(&mut p.x);
            q(&mut p.y);
            q(&mut p.heading);
        }
        fn qs(s: &mut TrackState) {
            qp(&mut s.pose);
            s.velocity.iter_mut().for_each(q);
        }
        let e = &mut self.ego;
        qp(&mut e.pose);
        e.velocity.iter_mut().chain(e.acceleration.iter_mut()).for_each(q);
        q(&mut e.vehicle.wheelbase);
        q(&mut e.vehicle.width);
        q(&mut e.vehicle.front_length);
        q(&mut e.vehicle.rear_length);
        e.history.iter_mut().chain(e.future.iter_mut()).for_each(qs);
        for a in &mut self.agents {
            q(&mut a.length);
            q(&mut a.width);
            q(&mut a.height);
            qs(&mut a.state);
            a.history.iter_mut().chain(a.future.iter_mut()).for_each(qs);
        }
        for l in &mut self.map.lanes {
            l.centerline.iter_mut().flatten().for_each(q);
            q(&mut l.width);
            q(&mut l.speed_limit);
        }
        self.map
            .drivable
            .iter_mut()
            .chain(self.map.crosswalks.iter_mut())
            .chain(self.map.intersections.iter_mut())
            .flatten()
            .flatten()
            .for_each(q);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimal_json_parses_and_validates() {
        let json = r#"{"ego": {"velocity": [5.0, 0.0], "command": "left"},
            "agents": [{"id": 1, "length": 4.5, "width": 1.9, "state": {"pose": {"x": 10, "y": 0, "heading": 0}, "velocity": [3, 0]}}],
            "map": {"lanes": [{"id": 7, "centerline": [[0,0],[50,0]], "width": 3.5}], "drivable": [[[-5,-2],[60,-2],[60,2],[-5,2]]]},
            "route": [7]}"#;
        let s: Scene = serde_json::from_str(json).unwrap();
        s.validate().unwrap();
        assert_eq!(s.ego.command, Command::Left);
        // No future: constant-velocity extrapolation.
        assert!((s.agents[0].state_at(10).pose.x - 13.0).abs() < 1e-9);
        assert_eq!(s.route_centerline().len(), 2);
    }

    #[test]
    fn version_3_fields_are_optional_in_json_and_round_trip() {
        // Old JSON (no tags) parses to a scene without tags and serialises without the field.
        let old = r#"{"ego": {}, "layout": "straight"}"#;
        let s: Scene = serde_json::from_str(old).unwrap();
        assert!(s.tags.is_empty());
        assert!(!serde_json::to_string(&s).unwrap().contains("tags"));
        // A world-3 scene: the merge layout, tags, pedestrians and cyclists.
        let mut g = crate::generate(3);
        g.layout = Layout::Merge;
        g.tags = vec![SceneTag::CutIn, SceneTag::PedestrianCrossing];
        let json = serde_json::to_string(&g).unwrap();
        assert!(json.contains(r#""layout":"merge""#) && json.contains(r#""tags":["cut_in","pedestrian_crossing"]"#));
        let back: Scene = serde_json::from_str(&json).unwrap();
        assert_eq!(back.tags, g.tags);
        assert_eq!(back.layout, Layout::Merge);
        let ped = r#"{"ego": {}, "agents": [{"id": 2, "class": "pedestrian", "length": 0.6, "width": 0.6,
            "state": {"pose": {"x": 8, "y": 1, "heading": 1.57}, "velocity": [0, 1.3]}}]}"#;
        let s: Scene = serde_json::from_str(ped).unwrap();
        s.validate().unwrap();
        assert_eq!(s.agents[0].class, AgentClass::Pedestrian);
        assert_eq!(
            SceneTag::from_bits(SceneTag::to_bits(&SceneTag::ALL)).unwrap(),
            SceneTag::ALL.to_vec()
        );
    }

    #[test]
    fn ids_may_be_written_as_integral_floats_as_json_schema_allows() {
        let json = r#"{"id": 9.0, "ego": {}, "agents": [{"id": 1.0, "length": 4, "width": 2,
            "state": {"pose": {"x": 0, "y": 0, "heading": 0}}}],
            "map": {"lanes": [{"id": 7.0, "centerline": [[0, 0], [1, 0]], "width": 3, "successors": [7.0]}]},
            "route": [7.0]}"#;
        let s: Scene = serde_json::from_str(json).unwrap();
        assert_eq!((s.id, s.agents[0].id, s.map.lanes[0].id), (9, 1, 7));
        assert_eq!((s.route.clone(), s.map.lanes[0].successors.clone()), (vec![7], vec![7]));
        let e = serde_json::from_str::<Scene>(r#"{"ego": {}, "route": [7.5]}"#).unwrap_err();
        assert!(e.to_string().contains("floating point `7.5`"), "{e}");
    }

    #[test]
    fn misspelled_keys_are_refused_at_every_level() {
        for json in [
            r#"{"ego": {"velocty": [20, 0]}}"#,
            r#"{"ego": {}, "agent": []}"#,
            r#"{"ego": {"pose": {"x": 0, "y": 0, "heading": 0, "z": 1}}}"#,
            r#"{"ego": {"vehicle": {"wheelbase": 3, "width": 2, "front_length": 4, "rear_length": 1, "mass": 2000}}}"#,
            r#"{"ego": {"history": [{"pose": {"x": 0, "y": 0, "heading": 0}, "speed": 3}]}}"#,
            r#"{"ego": {}, "agents": [{"id": 1, "length": 4, "width": 2, "state": {"pose": {"x": 0, "y": 0, "heading": 0}}, "colour": "red"}]}"#,
            r#"{"ego": {}, "map": {"lanes": [], "kerbs": []}}"#,
            r#"{"ego": {}, "map": {"lanes": [{"id": 1, "centerline": [[0, 0], [1, 0]], "width": 3, "centreline": []}]}}"#,
        ] {
            let e = serde_json::from_str::<Scene>(json).expect_err(json).to_string();
            assert!(e.contains("unknown field"), "{json}: {e}");
        }
    }

    #[test]
    fn validation_names_the_field() {
        let s = Scene {
            route: vec![3],
            ..Default::default()
        };
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("route") && e.contains("unknown lane id 3"), "{e}");
    }
}
