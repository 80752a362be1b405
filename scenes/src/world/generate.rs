//! Scene generation from a seed: layout, traffic placement (vehicles, cut-ins, parked cars that
//! intrude into the lane, cyclists, pedestrians at zebra crossings and on sidewalks),
//! simulation, and the scene record with its tags.

use crate::geometry::{box_corners, dist, point_in_polygon, quads_overlap, segment_intersection, Path, P2};
use crate::layouts::{self, BuiltMap};
use crate::scene::{Agent, AgentClass, Ego, Layout, Map, Scene, SceneTag, TrackState, FUTURE_STEPS, HISTORY_STEPS};
use crate::traffic::{
    BrakeScript, Event, ForcedChange, Idm, LaneChange, RoutePath, Simulation, Unseen, Vehicle, Walker,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tisa_core::{Command, Pose2, VehicleParams};

/// Simulated steps before the history starts, so that the recorded motion is settled.
const WARMUP_STEPS: usize = 20;
/// Agents further than this from the ego at every recorded time are left out of the scene.
const KEEP_RADIUS: f64 = 80.0;
/// The step of t in the simulation.
pub(crate) const T0: usize = WARMUP_STEPS + HISTORY_STEPS;

/// How often the generator sets up each kind of situation (probabilities per scene where the
/// layout allows it).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenarios {
    /// A vehicle beside the ego is scripted to cut in ahead of it (roads with a lane beside
    /// the ego's in its direction).
    pub cut_in: f64,
    /// A zebra crossing ahead of the ego on a road, with pedestrians.
    pub road_crossing: f64,
    /// A parked car ahead of the ego sticks out into its lane (roads with kerb parking).
    pub intruding_parked_car: f64,
    /// Cyclists along the kerb lane.
    pub cyclists: f64,
    /// Pedestrians strolling along the sidewalks.
    pub strollers: f64,
    /// A vehicle stands in the ego's lane ahead, and the expert notices it only at t (world
    /// version 4): the ego's state at t does not show it, only the sensors do.
    pub stopped_lead: f64,
    /// The vehicle ahead of the ego in its lane brakes hard to a stop around t (version 4).
    pub braking_lead: f64,
    /// Of the stopped leads, the share the expert noticed 1.5–3 s before t instead (version
    /// 5): at t it is braking, slow or standing behind the car, and it closes the last metres
    /// at a crawl.
    pub stopped_lead_early: f64,
    /// Of the scenes with a zebra on the ego's route, the share where a pedestrian standing at
    /// its kerb steps out around t (1 s before to 0.5 s after) without waiting for the ego,
    /// and the expert notices them only then (version 5).
    pub sudden_pedestrian: f64,
}

impl Default for Scenarios {
    fn default() -> Self {
        Scenarios::world(WORLD_VERSION)
    }
}

/// The world version `generate` makes by default.
pub const WORLD_VERSION: u8 = 4;

impl Scenarios {
    /// The scenario mix of a world version: 3 has no reaction scenes, 4 adds stopped and
    /// braking leads, 5 sudden pedestrians and stopped leads noticed earlier. A scenario of
    /// probability 0 draws nothing from the scene's random stream, so the scenes of an older
    /// version are the ones its generator made.
    pub fn world(version: u8) -> Scenarios {
        let reactions = version >= 4;
        let late_reactions = version >= 5;
        Scenarios {
            cut_in: 0.3,
            road_crossing: 0.35,
            intruding_parked_car: 0.4,
            cyclists: 0.3,
            strollers: 0.4,
            stopped_lead: if reactions { 0.35 } else { 0.0 },
            braking_lead: if reactions { 0.2 } else { 0.0 },
            stopped_lead_early: if late_reactions { 0.4 } else { 0.0 },
            sudden_pedestrian: if late_reactions { 0.7 } else { 0.0 },
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct GenConfig {
    /// The world version this configuration makes (recorded in the shards).
    pub world: u8,
    /// Relative frequency of each layout.
    pub layout_weights: Vec<(Layout, f64)>,
    pub scenarios: Scenarios,
}

impl Default for GenConfig {
    fn default() -> Self {
        GenConfig::world(WORLD_VERSION)
    }
}

impl GenConfig {
    /// The generator of a world version (3, 4 or 5); an unknown version is an error.
    pub fn for_version(version: u8) -> Result<GenConfig, String> {
        match version {
            3..=5 => Ok(GenConfig::world(version)),
            v => Err(format!(
                "unknown world version {v}: this build makes versions 3, 4 and 5"
            )),
        }
    }

    fn world(version: u8) -> GenConfig {
        GenConfig {
            world: version,
            layout_weights: vec![
                (Layout::Straight, 0.22),
                (Layout::Curved, 0.22),
                (Layout::Intersection, 0.31),
                (Layout::TJunction, 0.13),
                (Layout::Merge, 0.12),
            ],
            scenarios: Scenarios::world(version),
        }
    }
}

/// A draw of probability `p` that takes nothing from the stream when `p` is 0.
fn chance(rng: &mut ChaCha8Rng, p: f64) -> bool {
    p > 0.0 && rng.random_bool(p.clamp(0.0, 1.0))
}

/// The path of a lane sequence (extended straight past its end), the speed limit at each path
/// point, and the spans of its junction lanes and of the lanes in `extra` (a lane drop's).
fn route_path_with(map: &crate::scene::Map, lanes: &[u32], extra: &[u32]) -> (Path, Vec<f64>, Vec<(f64, f64, u32)>) {
    let mut pts: Vec<P2> = vec![];
    let mut limits = vec![];
    let mut spans = vec![];
    let mut acc = 0.0;
    for id in lanes {
        let Some(l) = map.lane(*id) else { continue };
        let start = acc;
        for p in &l.centerline {
            match pts.last() {
                Some(q) if dist(*q, *p) <= 1e-3 => continue,
                Some(q) => acc += dist(*q, *p),
                None => {}
            }
            pts.push(*p);
            limits.push(l.speed_limit);
        }
        if l.in_junction || extra.contains(&l.id) {
            spans.push((start, acc, l.id));
        }
    }
    let path = Path::new(&pts).extended(150.0);
    limits.resize(path.pts.len(), limits.last().copied().unwrap_or(10.0));
    (path, limits, spans)
}

/// Where `path` runs over each zebra crossing: (s_start, s_end, crossing index).
fn crosswalk_spans(path: &Path, map: &Map, built: &BuiltMap) -> Vec<(f64, f64, usize)> {
    let mut out = vec![];
    for (k, c) in built.crossings.iter().enumerate() {
        let Some(poly) = map.crosswalks.get(c.polygon) else {
            continue;
        };
        let mut arcs = vec![];
        for i in 0..path.pts.len().saturating_sub(1) {
            let (a, b) = (path.pts[i], path.pts[i + 1]);
            let len = path.s[i + 1] - path.s[i];
            if point_in_polygon(a, poly) {
                arcs.push(path.s[i]);
            }
            for e in 0..poly.len() {
                if let Some((u, _)) = segment_intersection(a, b, poly[e], poly[(e + 1) % poly.len()]) {
                    arcs.push(path.s[i] + u * len);
                }
            }
        }
        if arcs.len() >= 2 {
            let lo = arcs.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = arcs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            out.push((lo, hi, k));
        }
    }
    out
}

/// Every route of the map as the simulation sees it.
pub(crate) fn route_paths(built: &BuiltMap) -> Vec<RoutePath> {
    let merge_lanes: Vec<u32> = built
        .merge
        .iter()
        .flat_map(|m| [m.taper_lane, m.through_lane])
        .collect();
    built
        .routes
        .iter()
        .enumerate()
        .map(|(k, r)| {
            let (path, limits, spans) = route_path_with(&built.map, &r.lanes, &merge_lanes);
            let crosswalks = crosswalk_spans(&path, &built.map, built);
            let lane_end = built.merge.filter(|m| m.ending_route == k).map(|m| m.taper_start);
            let lane_width = built.map.lane(r.lanes[0]).map_or(3.5, |l| l.width);
            RoutePath {
                path,
                limits,
                spans,
                crosswalks,
                lane_end,
                lane_width,
            }
        })
        .collect()
}

/// For each route, the routes beside it in the same direction (roads only).
fn route_neighbours(built: &BuiltMap, paths: &[RoutePath]) -> Vec<Vec<usize>> {
    let road = matches!(built.layout, Layout::Straight | Layout::Curved | Layout::Merge);
    (0..paths.len())
        .map(|a| {
            if !road {
                return vec![];
            }
            let probe = paths[a].path.pose_at(150.0);
            (0..paths.len())
                .filter(|&b| b != a && built.routes[b].entry == built.routes[a].entry)
                .filter(|&b| {
                    let (s, lat) = paths[b].path.project([probe.x, probe.y]);
                    let dh = tisa_core::se2::wrap_angle(paths[b].path.pose_at(s).heading - probe.heading);
                    (2.5..5.0).contains(&lat.abs()) && dh.abs() < 0.2
                })
                .collect()
        })
        .collect()
}

fn agent_dims(rng: &mut ChaCha8Rng) -> (f64, f64, f64) {
    let r: f64 = rng.random();
    if r < 0.8 {
        (
            rng.random_range(4.2..5.0),
            rng.random_range(1.75..2.0),
            rng.random_range(1.4..1.7),
        )
    } else if r < 0.92 {
        (
            rng.random_range(5.0..6.0),
            rng.random_range(2.0..2.2),
            rng.random_range(1.9..2.4),
        )
    } else {
        (
            rng.random_range(8.0..12.0),
            rng.random_range(2.4..2.6),
            rng.random_range(3.0..3.5),
        )
    }
}

fn pedestrian_dims(rng: &mut ChaCha8Rng) -> (f64, f64, f64) {
    (
        rng.random_range(0.5..0.8),
        rng.random_range(0.5..0.75),
        rng.random_range(1.5..1.95),
    )
}

fn cyclist_dims(rng: &mut ChaCha8Rng) -> (f64, f64, f64) {
    (
        rng.random_range(1.6..1.9),
        rng.random_range(0.6..0.75),
        rng.random_range(1.6..1.9),
    )
}

fn agent_idm(rng: &mut ChaCha8Rng) -> Idm {
    let slow = rng.random_bool(0.15);
    Idm {
        speed_factor: if slow {
            rng.random_range(0.3..0.6)
        } else {
            rng.random_range(0.75..1.1)
        },
        headway: rng.random_range(1.0..2.0),
        min_gap: rng.random_range(1.5..3.0),
        max_accel: rng.random_range(1.0..2.0),
        comfort_decel: rng.random_range(1.5..3.0),
    }
}

fn agent_lane_change(rng: &mut ChaCha8Rng) -> LaneChange {
    LaneChange {
        politeness: rng.random_range(0.0..0.6),
        threshold: rng.random_range(0.1..0.5),
        safe_decel: rng.random_range(1.5..2.5),
    }
}

/// True when a new vehicle at `center` (on `path` at `s`) keeps a safe distance to all placed ones.
fn fits(placed: &[Vehicle], path: &Path, s: f64, v: f64, dims: (f64, f64, f64)) -> bool {
    let c = path.pose_at(s);
    let mine = box_corners(&c, dims.0 + 2.0, dims.1 + 1.0);
    placed.iter().all(|o| {
        let oc = o.center();
        let d = dist([c.x, c.y], [oc.x, oc.y]);
        if d > 60.0 {
            return true;
        }
        let (so, lat) = path.project_window([oc.x, oc.y], s - 60.0, s + 60.0);
        if lat.abs() < 2.5 {
            let need = 0.5 * (dims.0 + o.length) + 3.0 + 1.2 * v.max(o.v);
            (so - s).abs() >= need
        } else {
            !quads_overlap(&mine, &box_corners(&oc, o.length + 2.0, o.width + 1.0))
        }
    })
}

/// The ego on route `spec_index`, and the arc length of its rear axle at t (planned).
fn ego_vehicle(built: &BuiltMap, routes: &[RoutePath], spec_index: usize, rng: &mut ChaCha8Rng) -> (Vehicle, f64) {
    let spec = &built.routes[spec_index];
    let route = &routes[spec_index];
    let params = VehicleParams::default();
    let idm = Idm {
        speed_factor: rng.random_range(0.85..1.05),
        headway: rng.random_range(1.2..1.8),
        min_gap: rng.random_range(2.0..3.0),
        max_accel: rng.random_range(1.0..1.6),
        comfort_decel: rng.random_range(1.5..2.5),
    };
    let first_len = built
        .map
        .lane(spec.lanes[0])
        .map(|l| Path::new(&l.centerline).length())
        .unwrap_or(100.0);
    let limit = route.limits.first().copied().unwrap_or(10.0);
    let v = limit * idm.speed_factor * rng.random_range(0.6..1.0);
    let lead_in = (WARMUP_STEPS + HISTORY_STEPS) as f64 * 0.1 * v;
    let path_len = route.path.length();
    let s_t0 = match built.layout {
        Layout::Straight | Layout::Curved => rng.random_range(100.0..(path_len - 250.0).max(110.0)),
        Layout::Intersection | Layout::TJunction => {
            if rng.random_bool(0.15) {
                first_len + rng.random_range(0.0..8.0)
            } else {
                first_len - rng.random_range(3.0..60.0)
            }
        }
        Layout::Merge => {
            let m = built.merge.expect("a merge layout has its lane drop");
            m.taper_start + rng.random_range(-70.0..0.8 * (m.taper_end - m.taper_start))
        }
    };
    let s0 = (s_t0 - lead_in).max(0.0);
    let mut ego = Vehicle::on_route(
        0,
        AgentClass::Vehicle,
        (params.length(), params.width, 1.8),
        spec_index,
        route,
        s0,
        0.0,
        v,
        idm,
    );
    ego.is_ego = true;
    ego.front = params.front_length;
    ego.rear = params.rear_length;
    ego.center_offset = (params.front_length - params.rear_length) / 2.0;
    if let Some(driver) = ego.driver_mut() {
        // The expert's style: how wide it passes obstacles.
        driver.nudge_clearance = Some(rng.random_range(0.4..0.8));
        driver.yields_to_pedestrians = true;
    }
    (ego, s_t0)
}

/// A vehicle beside the ego, slightly ahead, scripted to cut in ahead of it.
fn cut_in_vehicle(
    routes: &[RoutePath],
    neighbours: &[Vec<usize>],
    ego: &Vehicle,
    rng: &mut ChaCha8Rng,
    next_id: &mut u32,
) -> Option<Vehicle> {
    let ego_route = ego.route?;
    let beside = neighbours.get(ego_route)?;
    let usable: Vec<usize> = beside
        .iter()
        .copied()
        .filter(|&r| routes[r].lane_end.is_none_or(|e| e > ego.s + 150.0) || routes[ego_route].lane_end.is_some())
        .collect();
    if usable.is_empty() {
        return None;
    }
    let r = usable[rng.random_range(0..usable.len())];
    let dims = agent_dims(rng);
    let dims = if dims.0 > 6.0 { (4.6, 1.85, 1.5) } else { dims };
    let start = ego.path.pose_at(ego.s);
    let (s_beside, _) = routes[r].path.project([start.x, start.y]);
    let gap0 = rng.random_range(6.0..16.0);
    let s = s_beside + ego.front + gap0 + dims.0 / 2.0;
    let mut idm = agent_idm(rng);
    idm.speed_factor = ego.idm().speed_factor * rng.random_range(0.8..1.0);
    idm.headway = rng.random_range(0.8..1.3);
    let v = ego.v * rng.random_range(1.0..1.2);
    let mut cutter = Vehicle::on_route(*next_id, AgentClass::Vehicle, dims, r, &routes[r], s, 0.0, v, idm);
    let from_step = rng.random_range(T0 - 10..T0 + 15);
    let driver = cutter.driver_mut()?;
    driver.forced_change = Some(ForcedChange {
        target: ego_route,
        from_step,
        until_step: from_step + 30,
        ahead_of: ego.id,
        safe_decel: rng.random_range(2.5..3.5),
    });
    driver.lateral_speed = rng.random_range(1.1..1.5);
    driver.nudge_clearance = Some(0.4);
    driver.yields_to_pedestrians = true;
    *next_id += 1;
    Some(cutter)
}

/// The gap (m, bumper to bumper) in which a vehicle at `v` stops braking at `decel`, plus a
/// metre.
pub fn stopping_gap(v: f64, decel: f64) -> f64 {
    v * v / (2.0 * decel) + 1.0
}

/// Whether arc length `s` ± `half` of `route` lies in or near one of its junction or merge lanes.
fn near_junction(route: &RoutePath, s: f64, half: f64) -> bool {
    route
        .spans
        .iter()
        .any(|&(a, b, _)| s + half > a - 3.0 && s - half < b + 3.0)
}

/// When the expert first perceives a stopped lead.
#[derive(Debug, Clone, Copy)]
enum Noticed {
    /// At t, or up to half a second before: a stop the ego's state cannot predict.
    AtT,
    /// 1.5–3 s before t, from where the ego was then (`s`, `v`): at t it is braking, slow or
    /// standing behind the car.
    Early { steps: usize, s: f64, v: f64 },
}

/// A vehicle standing in the ego's lane ahead of `ego` (the ego as it is at t, or when it
/// notices the car), which the expert does not perceive before. Its gap from where the ego
/// notices it leaves room to stop at 6.5 m/s² or less (at t), or at about 4 m/s² (early).
fn stopped_lead(
    routes: &[RoutePath],
    ego: &Vehicle,
    noticed: Noticed,
    rng: &mut ChaCha8Rng,
    next_id: &mut u32,
) -> Option<(Vehicle, Unseen)> {
    let r = ego.route?;
    let route = &routes[r];
    let dims = agent_dims(rng);
    let (from, gaps) = match noticed {
        Noticed::AtT => {
            let lo = stopping_gap(ego.v, 6.5).max(2.0);
            (ego.s, lo..lo.max(35.0) + 10.0)
        }
        Noticed::Early { s, v, .. } => {
            let lo = stopping_gap(v, 4.0).max(3.0);
            (s, lo..lo + 8.0)
        }
    };
    // A few draws, for junction approaches where the far gaps land in the junction.
    let s = (0..3)
        .map(|_| from + ego.front + rng.random_range(gaps.clone()) + dims.0 / 2.0)
        .find(|&s| !near_junction(route, s, dims.0) && s < route.path.length() - 160.0)?;
    let idm = Idm {
        speed_factor: 0.0,
        ..agent_idm(rng)
    };
    let car = Vehicle::on_route(*next_id, AgentClass::Vehicle, dims, r, route, s, 0.0, 0.0, idm);
    let early = match noticed {
        Noticed::Early { steps, .. } => steps,
        Noticed::AtT if rng.random_bool(0.5) => 0,
        Noticed::AtT => rng.random_range(1..=5),
    };
    let unseen = Unseen {
        id: *next_id,
        until_step: T0 - early,
    };
    *next_id += 1;
    Some((car, unseen))
}

/// The vehicle ahead of the ego in its lane, at a following distance and the ego's speed,
/// scripted to brake hard to a stop between 1 s before and 1 s after t.
fn braking_lead(routes: &[RoutePath], ego: &Vehicle, rng: &mut ChaCha8Rng, next_id: &mut u32) -> Option<Vehicle> {
    let r = ego.route?;
    let route = &routes[r];
    let dims = agent_dims(rng);
    let gap = 2.0 + ego.v * rng.random_range(0.9..1.8);
    let s = ego.s + ego.front + gap + dims.0 / 2.0;
    let limit = route.limits.first().copied().unwrap_or(10.0).max(1.0);
    let mut idm = agent_idm(rng);
    idm.speed_factor = (ego.v / limit).clamp(0.3, 1.1) * rng.random_range(0.95..1.05);
    let mut lead = Vehicle::on_route(*next_id, AgentClass::Vehicle, dims, r, route, s, 0.0, ego.v, idm);
    let driver = lead.driver_mut()?;
    driver.brake = Some(BrakeScript {
        from_step: rng.random_range(T0 - 10..=T0 + 10),
        decel: rng.random_range(3.0..7.0),
    });
    driver.yields_to_pedestrians = true;
    *next_id += 1;
    Some(lead)
}

/// A pedestrian standing at a kerb of a zebra on the ego's route, who steps out between 1 s
/// before t and 0.5 s after without waiting for the ego: the expert notices them only when they
/// start, and must brake as hard as it takes. Only at a zebra that `ego` (as it is at t)
/// reaches within 3.5 s at its speed and can still stop before at 6 m/s².
fn sudden_pedestrian(built: &BuiltMap, ego: &Vehicle, rng: &mut ChaCha8Rng, next_id: &mut u32) -> Option<Vehicle> {
    let (gap, crossing) = ego
        .crosswalks
        .iter()
        .map(|&(s0, _, crossing)| (s0 - ego.s - ego.front, crossing))
        .find(|&(gap, _)| ego.v >= 4.0 && gap >= stopping_gap(ego.v, 6.0) && gap <= 3.5 * ego.v)?;
    let c = built.crossings.get(crossing)?;
    let len = dist(c.walk[0], c.walk[1]);
    // From the right kerb more often: the ego drives in a right-hand lane.
    let (a, b, kerbs) = if rng.random_bool(0.6) {
        (c.walk[0], c.walk[1], c.kerbs)
    } else {
        (c.walk[1], c.walk[0], (len - c.kerbs.1, len - c.kerbs.0))
    };
    let to_lane = ego.path.crossed_by(a, b)?;
    let speed = rng.random_range(1.1..1.7);
    let stand = kerbs.0 - 0.3;
    // Steps out so as to reach the ego's corridor about when the ego, not braking, would be
    // there (0.6 s of it to get going).
    let corridor = 0.5 * ego.width + 1.0;
    let walk_time = (to_lane - corridor - stand).max(0.0) / speed + 0.6;
    let start = gap / ego.v - walk_time + rng.random_range(-0.5..0.8);
    let start_step = (T0 as f64 + (10.0 * start).round()).clamp((T0 - 10) as f64, (T0 + 5) as f64) as usize;
    let dir = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
    let walker = Walker {
        path: Path::new(&[a, [b[0] + 3.0 * dir[0], b[1] + 3.0 * dir[1]]]),
        kerbs,
        crossing: Some(crossing),
        speed,
        start_step,
        waiting: false,
        heeds_vehicles: false,
    };
    let dims = pedestrian_dims(rng);
    let walker = Vehicle::walking(*next_id, dims, walker, stand);
    *next_id += 1;
    Some(walker)
}

/// Draws the traffic on the lanes: vehicles following their routes, changing lanes on roads.
fn place_traffic(
    built: &BuiltMap,
    routes: &[RoutePath],
    rng: &mut ChaCha8Rng,
    vehicles: &mut Vec<Vehicle>,
    next_id: &mut u32,
) {
    let ego_pose = vehicles[0].pose;
    let junction = matches!(built.layout, Layout::Intersection | Layout::TJunction);
    let density = rng.random_range(0.4..2.2); // vehicles per 100 m of lane (roads)
                                              // Group routes by their first lane; a vehicle on that lane picks one of them.
    let mut firsts: Vec<u32> = built.routes.iter().map(|r| r.lanes[0]).collect();
    firsts.sort_unstable();
    firsts.dedup();
    for first in firsts {
        let options: Vec<usize> = (0..built.routes.len())
            .filter(|&k| built.routes[k].lanes[0] == first)
            .collect();
        let Some(lane) = built.map.lane(first) else { continue };
        let lane_len = Path::new(&lane.centerline).length();
        let (count, range) = if junction {
            let incoming = options.iter().any(|&k| built.routes[k].lanes.len() > 1);
            let n = if incoming {
                rng.random_range(0..=3)
            } else {
                rng.random_range(0..=1)
            };
            (n, (0.0, (lane_len - 2.0).max(1.0)))
        } else {
            // Along the whole route (a lane drop's route ends in its neighbour's lane: only
            // up to the end of the taper).
            let k = options[0];
            let rp = &routes[k];
            let own: f64 = built.routes[k]
                .lanes
                .iter()
                .filter_map(|id| built.map.lane(*id))
                .map(|l| Path::new(&l.centerline).length())
                .sum();
            let cap = match built.merge {
                Some(m) if m.ending_route == k => m.taper_end - 10.0,
                _ => own - 150.0,
            };
            let (s_ego, _) = rp.path.project([ego_pose.x, ego_pose.y]);
            let lo = (s_ego - 100.0).max(0.0);
            let hi = (s_ego + 140.0).min(cap).max(lo + 1.0);
            (((hi - lo) / 100.0 * density).round() as usize, (lo, hi))
        };
        for _ in 0..count {
            let k = options[rng.random_range(0..options.len())];
            let rp = &routes[k];
            let dims = agent_dims(rng);
            let mut idm = agent_idm(rng);
            let standing = !junction && rng.random_bool(0.06);
            if standing {
                idm.speed_factor = 0.0;
            }
            for _try in 0..10 {
                let s = rng.random_range(range.0..range.1);
                let v = if standing {
                    0.0
                } else {
                    rp.limits[0] * idm.speed_factor * rng.random_range(0.6..1.0)
                };
                if fits(vehicles, &rp.path, s, v, dims) {
                    let mut veh = Vehicle::on_route(*next_id, AgentClass::Vehicle, dims, k, rp, s, 0.0, v, idm);
                    if let Some(driver) = veh.driver_mut() {
                        if !junction && !standing {
                            driver.lane_change = Some(agent_lane_change(rng));
                        }
                        driver.nudge_clearance = Some(rng.random_range(0.3..0.7));
                        driver.yields_to_pedestrians = true;
                    }
                    vehicles.push(veh);
                    *next_id += 1;
                    break;
                }
            }
        }
    }
}

/// Parked cars along the parking strips; with `intrude`, one ahead of the ego's position at t
/// (`ahead_of`) sticks out into the lane.
fn place_parked(
    built: &BuiltMap,
    rng: &mut ChaCha8Rng,
    vehicles: &mut Vec<Vehicle>,
    next_id: &mut u32,
    intrude: Option<P2>,
) -> Option<u32> {
    let ego_pose = vehicles[0].pose;
    let mut intruder = None;
    for strip in &built.parking {
        let path = Path::new(strip);
        let (s_ego, _) = path.project([ego_pose.x, ego_pose.y]);
        let target = intrude.map(|p| path.project(p)).filter(|(_, lat)| lat.abs() < 12.0);
        let mut s = (s_ego - 80.0).max(5.0);
        let fill = rng.random_range(0.3..0.9);
        while s < (s_ego + 140.0).min(path.length() - 5.0) {
            let dims = (
                rng.random_range(4.0..5.0),
                rng.random_range(1.7..1.95),
                rng.random_range(1.4..1.8),
            );
            let s_c = s + dims.0 / 2.0;
            let slot = path.pose_at(s_c);
            let on_crossing = built.crossings.iter().any(|c| {
                dist([slot.x, slot.y], mid(c.walk)) < 0.5 * dist(c.walk[0], c.walk[1]) + 1.0
                    && near_line(c.walk, [slot.x, slot.y]) < 6.0
            });
            let wanted = target.is_some_and(|(st, _)| intruder.is_none() && s_c > st + 15.0 && s_c < st + 55.0);
            if !on_crossing && (wanted || rng.random_bool(fill)) {
                let mut lateral = rng.random_range(-0.2..0.2);
                let mut tilt = rng.random_range(-0.05..0.05);
                if wanted {
                    // Its inner side `intrusion` m into the lane (left of the strip's direction).
                    let intrusion = rng.random_range(0.4..1.3);
                    lateral = 1.25 - 0.5 * dims.1 + intrusion;
                    tilt = rng.random_range(0.0..0.1);
                    intruder = Some(*next_id);
                }
                let p = slot.compose(&Pose2::new(0.0, lateral, tilt));
                vehicles.push(Vehicle::standing(
                    *next_id,
                    AgentClass::Vehicle,
                    dims,
                    path.clone(),
                    s_c,
                    p,
                ));
                *next_id += 1;
            }
            s += dims.0 + rng.random_range(1.0..8.0);
        }
    }
    intruder
}

fn mid(w: [P2; 2]) -> P2 {
    [0.5 * (w[0][0] + w[1][0]), 0.5 * (w[0][1] + w[1][1])]
}

/// Distance from `p` to the infinite line through `w`'s two points.
fn near_line(w: [P2; 2], p: P2) -> f64 {
    let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
    let n = dx.hypot(dy).max(1e-9);
    ((p[0] - w[0][0]) * dy - (p[1] - w[0][1]) * dx).abs() / n
}

/// Cyclists riding near the kerb of kerb-side lanes.
fn place_cyclists(
    built: &BuiltMap,
    routes: &[RoutePath],
    rng: &mut ChaCha8Rng,
    vehicles: &mut Vec<Vehicle>,
    next_id: &mut u32,
) {
    let ego_pose = vehicles[0].pose;
    let junction = matches!(built.layout, Layout::Intersection | Layout::TJunction);
    let n = rng.random_range(1..=2);
    for _ in 0..n {
        let k = built.kerb_routes[rng.random_range(0..built.kerb_routes.len())];
        let speed = rng.random_range(3.5..7.0);
        let rp = RoutePath {
            limits: vec![speed; routes[k].limits.len()],
            ..routes[k].clone()
        };
        let dims = cyclist_dims(rng);
        let offset = -(0.5 * rp.lane_width - 0.45 - 0.5 * dims.1).max(0.0);
        let (lo, hi) = if junction {
            let first = built.map.lane(built.routes[k].lanes[0]);
            (0.0, first.map_or(50.0, |l| Path::new(&l.centerline).length() - 5.0))
        } else {
            let (s_ego, _) = rp.path.project([ego_pose.x, ego_pose.y]);
            ((s_ego - 60.0).max(0.0), (s_ego + 120.0).max(1.0))
        };
        let idm = Idm {
            speed_factor: 1.0,
            headway: rng.random_range(0.8..1.5),
            min_gap: 1.5,
            max_accel: 1.0,
            comfort_decel: 1.5,
        };
        for _try in 0..10 {
            let s = rng.random_range(lo..hi.max(lo + 1.0));
            let v = speed * rng.random_range(0.7..1.0);
            if fits(vehicles, &rp.path, s, v, dims) {
                let mut c = Vehicle::on_route(*next_id, AgentClass::Cyclist, dims, k, &rp, s, offset, v, idm);
                if let Some(driver) = c.driver_mut() {
                    driver.yields_to_pedestrians = true;
                }
                vehicles.push(c);
                *next_id += 1;
                break;
            }
        }
    }
}

/// Pedestrians heading for the crossings (from either side, some waiting a while first) and
/// strolling along the sidewalks.
fn place_pedestrians(
    built: &BuiltMap,
    rng: &mut ChaCha8Rng,
    vehicles: &mut Vec<Vehicle>,
    next_id: &mut u32,
    road_crossing: Option<usize>,
    strollers: bool,
) {
    let ego_pose = vehicles[0].pose;
    for (k, c) in built.crossings.iter().enumerate() {
        let n = if Some(k) == road_crossing {
            rng.random_range(1..=3)
        } else {
            [0, 0, 1, 1, 2][rng.random_range(0..5)]
        };
        let width = built
            .map
            .crosswalks
            .get(c.polygon)
            .map_or(3.0, |p| dist(p[0], p[1]).min(dist(p[1], p[2])));
        let (a, b) = (c.walk[0], c.walk[1]);
        let len = dist(a, b);
        let along = [(b[1] - a[1]) / len, -(b[0] - a[0]) / len];
        for _ in 0..n {
            let shift = rng.random_range(-0.5..0.5) * (width - 0.8).max(0.0);
            let (mut p0, mut p1) = (
                [a[0] + shift * along[0], a[1] + shift * along[1]],
                [b[0] + shift * along[0], b[1] + shift * along[1]],
            );
            let mut kerbs = c.kerbs;
            if rng.random_bool(0.5) {
                std::mem::swap(&mut p0, &mut p1);
                kerbs = (len - c.kerbs.1, len - c.kerbs.0);
            }
            // Start back on the sidewalk, extended so they keep walking after crossing.
            let back = rng.random_range(0.3..6.0);
            let dir = [(p1[0] - p0[0]) / len, (p1[1] - p0[1]) / len];
            let start = [p0[0] - back * dir[0], p0[1] - back * dir[1]];
            let end = [p1[0] + 3.0 * dir[0], p1[1] + 3.0 * dir[1]];
            let walker = Walker {
                path: Path::new(&[start, end]),
                kerbs: (kerbs.0 + back, kerbs.1 + back),
                crossing: Some(k),
                speed: rng.random_range(0.9..1.7),
                start_step: if rng.random_bool(0.3) {
                    rng.random_range(0..40)
                } else {
                    0
                },
                waiting: false,
                heeds_vehicles: true,
            };
            let dims = pedestrian_dims(rng);
            vehicles.push(Vehicle::walking(*next_id, dims, walker, 0.0));
            *next_id += 1;
        }
    }
    if strollers && !built.sidewalks.is_empty() {
        let n = rng.random_range(1..=3);
        for _ in 0..n {
            let line = &built.sidewalks[rng.random_range(0..built.sidewalks.len())];
            let path = Path::new(line);
            let (s_ego, _) = path.project([ego_pose.x, ego_pose.y]);
            let lo = (s_ego - 40.0).max(0.0);
            let hi = (s_ego + 60.0).min(path.length() - 5.0);
            if hi <= lo {
                continue;
            }
            let s = rng.random_range(lo..hi);
            let speed = rng.random_range(0.8..1.5);
            let walker = Walker {
                path,
                kerbs: (f64::MAX, f64::MAX),
                crossing: None,
                speed,
                start_step: 0,
                waiting: false,
                heeds_vehicles: true,
            };
            let dims = pedestrian_dims(rng);
            let mut w = Vehicle::walking(*next_id, dims, walker, s);
            w.v = speed;
            vehicles.push(w);
            *next_id += 1;
        }
    }
}

fn layout_of(cfg: &GenConfig, rng: &mut ChaCha8Rng) -> Layout {
    let total: f64 = cfg.layout_weights.iter().map(|(_, w)| w.max(0.0)).sum();
    let mut r = rng.random_range(0.0..total.max(1e-9));
    for (l, w) in &cfg.layout_weights {
        if r < w.max(0.0) {
            return *l;
        }
        r -= w.max(0.0);
    }
    cfg.layout_weights.last().map(|(l, _)| *l).unwrap_or(Layout::Straight)
}

/// Generates the scene of `seed` with the default configuration.
pub fn generate(seed: u64) -> Scene {
    generate_with(seed, &GenConfig::default())
}

/// The ego's route: kerb-side when a parked car is to stick out into its lane, mostly the
/// ending lane or its neighbour at a lane drop, any otherwise.
fn ego_route(built: &BuiltMap, rng: &mut ChaCha8Rng, kerb_side: bool) -> usize {
    let pick = rng
        .random_range(0..built.ego_routes.len().max(1))
        .min(built.ego_routes.len().saturating_sub(1));
    let any = built.ego_routes[pick];
    if let Some(m) = built.merge {
        let r: f64 = rng.random();
        return if r < 0.5 {
            m.ending_route
        } else if r < 0.8 {
            m.through_route
        } else {
            any
        };
    }
    if kerb_side {
        // Roads: the forward routes are ordered from the centre out.
        return built.ego_routes.last().copied().unwrap_or(any);
    }
    any
}

/// Generates one scene, deterministically from `seed`.
pub fn generate_with(seed: u64, cfg: &GenConfig) -> Scene {
    generate_traced(seed, cfg).0
}

/// What a simulation recorded: every road user's state at each step (the ego's at its rear
/// axle, the others' at their box centres), the ego's controls and arc length, and what the
/// tags need.
struct Recording {
    sim: Simulation,
    /// The simulation as it stood after step `T0`, when asked for.
    at_t: Option<Simulation>,
    records: Vec<Vec<TrackState>>,
    ego_controls: Vec<(f64, f64, f64)>,
    crossing_seen: bool,
    nudged: bool,
}

impl Recording {
    /// Whether the ego's box overlaps road user `id`'s from t on.
    fn ego_hits(&self, id: u32) -> bool {
        let Some(j) = self.sim.vehicles.iter().position(|v| v.id == id) else {
            return false;
        };
        let p = VehicleParams::default();
        let (ego, other) = (&self.records[0], &self.records[j]);
        let o = &self.sim.vehicles[j];
        (T0..ego.len().min(other.len())).any(|k| {
            let me = box_corners(&p.center(&ego[k].pose), p.length(), p.width);
            quads_overlap(&me, &box_corners(&other[k].pose, o.length, o.width))
        })
    }
}

/// Runs `sim` for `steps` steps, recording the start and every step; with `keep_t`, a copy of
/// the simulation after step `T0` too (cloning does not touch the run, so the scene is the same).
fn record_run(mut sim: Simulation, steps: usize, keep_t: bool) -> Recording {
    let mut rec = Recording {
        records: vec![Vec::with_capacity(steps + 1); sim.vehicles.len()],
        ego_controls: Vec::with_capacity(steps + 1),
        crossing_seen: false,
        nudged: false,
        sim: Simulation::new(vec![]),
        at_t: None,
    };
    let record = |sim: &Simulation, rec: &mut Recording| {
        for (r, v) in rec.records.iter_mut().zip(&sim.vehicles) {
            r.push(if v.is_ego { v.track_state() } else { v.center_state() });
        }
        let e = &sim.vehicles[0];
        rec.ego_controls.push((e.a, e.yaw_rate, e.s));
        if sim.steps >= WARMUP_STEPS {
            if let Some(driver) = e.driver().filter(|d| d.nudge.is_some()) {
                let (_, lat) = e.path.project_window([e.pose.x, e.pose.y], e.s - 2.0, e.s + 2.0);
                rec.nudged |= (lat - driver.base_offset).abs() > 0.25;
            }
            rec.crossing_seen |= sim.vehicles.iter().any(|v| {
                v.walker().is_some_and(|w| w.crossing.is_some() && w.on_road(v.s)) && v.pose.distance(&e.pose) < 50.0
            });
        }
    };
    record(&sim, &mut rec);
    for _ in 0..steps {
        sim.step();
        record(&sim, &mut rec);
        if keep_t && sim.steps == T0 {
            rec.at_t = Some(sim.clone());
        }
    }
    rec.sim = sim;
    rec
}

/// A generated scene and what its simulation did (steps counted from the simulation's start;
/// t is step `T0`).
pub(crate) fn generate_traced(seed: u64, cfg: &GenConfig) -> (Scene, Vec<Event>) {
    let run = generate_run(seed, cfg, false);
    (run.scene, run.events)
}

/// The world as the generator has it at t: the simulation after step `T0`, with every road
/// user's behaviour, scripts and perception, what each did up to then, and what the driving
/// command needs. Closed-loop episodes start from it (`crate::closed_loop`).
#[derive(Clone)]
pub struct WorldAtT {
    /// The scene `generate_with` makes from the same seed and configuration.
    pub scene: Scene,
    /// The simulation after step `T0` (`sim.steps == T0`); the ego, the expert, is `vehicles[0]`.
    pub sim: Simulation,
    /// Each vehicle's states at steps 0 ..= `T0`, in `sim.vehicles` order: the ego's at its
    /// rear axle, the others' at their box centres (as scenes store them).
    pub past: Vec<Vec<TrackState>>,
    /// The turn the ego's route takes; [`command_at`] gives the command of any moment.
    pub route_command: Command,
}

/// Re-simulates the scene of `seed` up to t and hands over its simulation there.
pub fn world_at_t(seed: u64, cfg: &GenConfig) -> WorldAtT {
    match generate_run(seed, cfg, true) {
        GeneratedRun {
            scene,
            at_t: Some(AtT {
                sim,
                past,
                route_command,
            }),
            ..
        } => WorldAtT {
            scene,
            sim,
            past,
            route_command,
        },
        // `record_run` with `keep_t` always passes step T0 (it runs T0 + FUTURE_STEPS steps).
        GeneratedRun { at_t: None, .. } => unreachable!("a generated run passes step T0"),
    }
}

/// NAVSIM's driving command as the world defines it: the route's turn while the ego (its rear
/// axle at arc length `s` of its route path) has not passed the first junction (or merge)
/// span of the path and is within 60 m of it; straight otherwise.
pub fn command_at(route_command: Command, spans: &[(f64, f64, u32)], s: f64) -> Command {
    match route_command {
        Command::Straight | Command::Unknown => Command::Straight,
        turn => match spans.first() {
            Some(&(start, end, _)) if s < end && start - s < 60.0 => turn,
            _ => Command::Straight,
        },
    }
}

/// The simulation of t and the vehicles' states up to it, with the route's command.
struct AtT {
    sim: Simulation,
    past: Vec<Vec<TrackState>>,
    route_command: Command,
}

/// A generated scene, what its simulation did, and (when asked for) the simulation at t.
struct GeneratedRun {
    scene: Scene,
    events: Vec<Event>,
    at_t: Option<AtT>,
}

fn generate_run(seed: u64, cfg: &GenConfig, keep_t: bool) -> GeneratedRun {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let layout = layout_of(cfg, &mut rng);
    let built = layouts::build(layout, &mut rng);
    let wanted = Wanted::draw(&cfg.scenarios, layout, &built, &mut rng);
    let mut cast = Cast::place(built, &wanted, &mut rng);
    cast.add_unseen_hazard(&wanted, &mut rng);
    let run = cast.run(keep_t);
    scene_of(seed, layout, cast, run)
}

/// What the scenario draws of one scene asked for, drawn in this order from its stream.
struct Wanted {
    intruder: bool,
    crossing: bool,
    cut_in: bool,
    cyclists: bool,
    strollers: bool,
    stopped_lead: bool,
    braking_lead: bool,
    stopped_lead_early: bool,
    sudden_pedestrian: bool,
}

impl Wanted {
    fn draw(sc: &Scenarios, layout: Layout, built: &BuiltMap, rng: &mut ChaCha8Rng) -> Wanted {
        let road = matches!(layout, Layout::Straight | Layout::Curved);
        let right_strip = built.parking.iter().position(|strip| {
            let r = Path::new(&built.reference);
            strip.first().is_some_and(|p| r.project(*p).1 < 0.0)
        });
        let intruder = road && right_strip.is_some() && rng.random_bool(sc.intruding_parked_car.clamp(0.0, 1.0));
        let crossing = road && rng.random_bool(sc.road_crossing.clamp(0.0, 1.0));
        let cut_in = rng.random_bool(sc.cut_in.clamp(0.0, 1.0));
        let cyclists = !built.kerb_routes.is_empty() && rng.random_bool(sc.cyclists.clamp(0.0, 1.0));
        let strollers = rng.random_bool(sc.strollers.clamp(0.0, 1.0));
        let stopped_lead = chance(rng, sc.stopped_lead);
        let braking_lead = !stopped_lead && chance(rng, sc.braking_lead);
        let stopped_lead_early = stopped_lead && chance(rng, sc.stopped_lead_early);
        let sudden_pedestrian = !stopped_lead && !braking_lead && chance(rng, sc.sudden_pedestrian);
        Wanted {
            intruder,
            crossing,
            cut_in,
            cyclists,
            strollers,
            stopped_lead,
            braking_lead,
            stopped_lead_early,
            sudden_pedestrian,
        }
    }
}

/// A scene's world before it runs: the map, the routes, and the road users at the start (the
/// ego, the expert, first), with the one the ego must react to, if any.
struct Cast {
    built: BuiltMap,
    /// The ego's route (an index into `built.routes` and `routes`).
    spec_index: usize,
    routes: Vec<RoutePath>,
    neighbours: Vec<Vec<usize>>,
    vehicles: Vec<Vehicle>,
    next_id: u32,
    reaction: Option<(u32, SceneTag)>,
}

impl Cast {
    /// The ego, a crossing ahead of it where wanted, and every road user but the hazards that
    /// depend on where the ego is at t.
    fn place(mut built: BuiltMap, wanted: &Wanted, rng: &mut ChaCha8Rng) -> Cast {
        let spec_index = ego_route(&built, rng, wanted.intruder);
        // The ego's route before crossings exist, to place a crossing ahead of it at t.
        let mut routes = route_paths(&built);
        let (mut ego, s_t0) = ego_vehicle(&built, &routes, spec_index, rng);
        let at_t0 = routes[spec_index].path.pose_at(s_t0);
        let mut road_crossing = None;
        if wanted.crossing {
            let (s_ref, _) = Path::new(&built.reference).project([at_t0.x, at_t0.y]);
            let ahead = rng.random_range(10.0..50.0);
            let width = rng.random_range(3.0..4.5);
            road_crossing = layouts::add_crossing(&mut built, s_ref + ahead, width);
            routes = route_paths(&built);
        }
        ego.crosswalks = routes[spec_index].crosswalks.clone();
        let neighbours = route_neighbours(&built, &routes);
        let mut vehicles = vec![ego];
        let mut next_id = 1;
        if wanted.cut_in {
            if let Some(c) = cut_in_vehicle(&routes, &neighbours, &vehicles[0], rng, &mut next_id) {
                if fits(&vehicles[1..], &c.path, c.s, c.v, (c.length, c.width, c.height)) {
                    vehicles.push(c);
                }
            }
        }
        let mut reaction = None;
        if wanted.braking_lead {
            if let Some(lead) = braking_lead(&routes, &vehicles[0], rng, &mut next_id) {
                if fits(
                    &vehicles[1..],
                    &lead.path,
                    lead.s,
                    lead.v,
                    (lead.length, lead.width, lead.height),
                ) {
                    reaction = Some((lead.id, SceneTag::BrakingLead));
                    vehicles.push(lead);
                }
            }
        }
        place_traffic(&built, &routes, rng, &mut vehicles, &mut next_id);
        place_parked(
            &built,
            rng,
            &mut vehicles,
            &mut next_id,
            wanted.intruder.then_some([at_t0.x, at_t0.y]),
        );
        if wanted.cyclists {
            place_cyclists(&built, &routes, rng, &mut vehicles, &mut next_id);
        }
        place_pedestrians(
            &built,
            rng,
            &mut vehicles,
            &mut next_id,
            road_crossing,
            wanted.strollers,
        );
        Cast {
            built,
            spec_index,
            routes,
            neighbours,
            vehicles,
            next_id,
            reaction,
        }
    }

    /// A simulation of `vehicles` in this cast's world.
    fn simulation(&self, vehicles: Vec<Vehicle>) -> Simulation {
        let merges: Vec<(u32, u32)> = self
            .built
            .merge
            .iter()
            .map(|m| (m.taper_lane, m.through_lane))
            .collect();
        Simulation::with_world(
            vehicles,
            self.routes.clone(),
            self.neighbours.clone(),
            merges,
            self.built.map.drivable.clone(),
        )
    }

    /// The hazards the expert does not see coming (a stopped lead, a sudden pedestrian): where
    /// the ego is at t decides where they go, so a dry run to t finds it first.
    fn add_unseen_hazard(&mut self, wanted: &Wanted, rng: &mut ChaCha8Rng) {
        if wanted.stopped_lead {
            let dry = record_run(self.simulation(self.vehicles.clone()), T0, false);
            let noticed = if wanted.stopped_lead_early {
                let steps = rng.random_range(15..=30);
                let (_, _, s) = dry.ego_controls[T0 - steps];
                let v = dry.records[0][T0 - steps].speed();
                Noticed::Early { steps, s, v }
            } else {
                Noticed::AtT
            };
            if let Some((car, unseen)) =
                stopped_lead(&self.routes, &dry.sim.vehicles[0], noticed, rng, &mut self.next_id)
            {
                if fits(
                    &self.vehicles[1..],
                    &car.path,
                    car.s,
                    0.0,
                    (car.length, car.width, car.height),
                ) {
                    self.reaction = Some((car.id, SceneTag::StoppedLead));
                    if let Some(driver) = self.vehicles[0].driver_mut() {
                        driver.unseen = Some(unseen);
                    }
                    self.vehicles.push(car);
                }
            }
        }
        if wanted.sudden_pedestrian && !self.vehicles[0].crosswalks.is_empty() {
            let dry = record_run(self.simulation(self.vehicles.clone()), T0, false);
            if let Some(walker) = sudden_pedestrian(&self.built, &dry.sim.vehicles[0], rng, &mut self.next_id) {
                self.reaction = Some((walker.id, SceneTag::SuddenPedestrian));
                self.vehicles.push(walker);
            }
        }
    }

    /// Runs the scene from warm-up to the end of the future; an unseen hazard the expert hits
    /// after all is taken out and the scene run again without it.
    fn run(&mut self, keep_t: bool) -> Recording {
        let total = WARMUP_STEPS + HISTORY_STEPS + FUTURE_STEPS;
        let run = record_run(self.simulation(self.vehicles.clone()), total, keep_t);
        let Some((id, SceneTag::StoppedLead | SceneTag::SuddenPedestrian)) = self.reaction else {
            return run;
        };
        if !run.ego_hits(id) {
            return run;
        }
        // Seen too late after all (traffic before t moved the ego, or the expert could not
        // stop): the scene goes on without it.
        self.vehicles.retain(|v| v.id != id);
        if let Some(driver) = self.vehicles[0].driver_mut() {
            driver.unseen = None;
        }
        self.reaction = None;
        record_run(self.simulation(self.vehicles.clone()), total, keep_t)
    }
}

/// The scene of a run: the ego and the road users near it at t with their pasts and futures,
/// the map and route, and the tags of what happened.
fn scene_of(seed: u64, layout: Layout, cast: Cast, run: Recording) -> GeneratedRun {
    let total = WARMUP_STEPS + HISTORY_STEPS + FUTURE_STEPS;
    let spec = &cast.built.routes[cast.spec_index];
    let Recording {
        sim,
        at_t,
        records,
        ego_controls,
        crossing_seen,
        nudged,
    } = run;
    let at_t = at_t.map(|sim| AtT {
        sim,
        past: records.iter().map(|r| r[..=T0].to_vec()).collect(),
        route_command: spec.command,
    });
    let ego_track = &records[0];
    let (a, w, s_t0) = ego_controls[T0];
    let now = ego_track[T0];
    let speed = now.speed();
    let e = &sim.vehicles[0];
    let command = command_at(spec.command, &e.junction_spans, s_t0);
    let ego_scene = Ego {
        pose: now.pose,
        velocity: [speed, 0.0],
        acceleration: [a, speed * w],
        command,
        vehicle: VehicleParams::default(),
        history: ego_track[WARMUP_STEPS..T0].to_vec(),
        future: ego_track[T0 + 1..].to_vec(),
    };
    let ego_pos = |k: usize| [ego_track[k].pose.x, ego_track[k].pose.y];
    let mut agents = vec![];
    for (v, track) in sim.vehicles.iter().zip(&records).skip(1) {
        let near = (WARMUP_STEPS..=total).any(|k| dist(ego_pos(k), [track[k].pose.x, track[k].pose.y]) < KEEP_RADIUS);
        if !near {
            continue;
        }
        agents.push(Agent::new(
            v.body(),
            track[T0],
            track[WARMUP_STEPS..T0].to_vec(),
            track[T0 + 1..].to_vec(),
        ));
    }
    let kept = |id: u32| agents.iter().any(|a| a.id == id);
    let mut tags = vec![];
    for ev in &sim.events {
        match *ev {
            Event::LaneChange { step, id, follower, .. } if step >= WARMUP_STEPS && kept(id) => {
                let index = sim.vehicles.iter().position(|v| v.id == id);
                let near = index
                    .and_then(|i| records[i].get(step))
                    .is_some_and(|s| dist(ego_pos(step), [s.pose.x, s.pose.y]) < 50.0);
                if near {
                    tags.push(SceneTag::LaneChange);
                }
                if follower == Some(0) {
                    tags.push(SceneTag::CutIn);
                }
            }
            Event::YieldPedestrian { step, id: 0 } if step >= WARMUP_STEPS => tags.push(SceneTag::YieldToPedestrian),
            _ => {}
        }
    }
    if layout == Layout::Merge {
        tags.push(SceneTag::Merge);
    }
    if crossing_seen {
        tags.push(SceneTag::PedestrianCrossing);
    }
    if nudged {
        tags.push(SceneTag::Nudge);
    }
    if agents.iter().any(|a| a.class == AgentClass::Cyclist) {
        tags.push(SceneTag::Cyclist);
    }
    if let Some((_, tag)) = cast.reaction.filter(|(id, _)| kept(*id)) {
        tags.push(tag);
    }
    tags.sort_unstable();
    tags.dedup();
    let mut scene = Scene {
        id: seed,
        layout,
        ego: ego_scene,
        agents,
        route: spec.lanes.clone(),
        map: cast.built.map,
        tags,
    };
    scene.quantize();
    GeneratedRun {
        scene,
        events: sim.events,
        at_t,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PINNED_V3_CRC: u32 = 1_590_226_219;

    /// The checksum of the first 50 test scenes of world version 3, as the version-3 build
    /// wrote them: version 3 stays reproducible after version 4 added its scenarios.
    #[test]
    fn world_version_3_is_the_version_3_generator() {
        let v3 = GenConfig::for_version(3).unwrap();
        let mut crc = crc32fast::Hasher::new();
        for i in 0..50 {
            let seed = crate::shard::scene_seed(crate::Split::Test, 0, i);
            crc.update(&crate::codec::encode(&generate_with(seed, &v3)));
        }
        assert_eq!(crc.finalize(), PINNED_V3_CRC);
    }

    const PINNED_V4_CRC: u32 = 3_644_265_610;
    const PINNED_V5_CRC: u32 = 797_243_864;

    fn first_test_scenes_crc(version: u8) -> u32 {
        let cfg = GenConfig::for_version(version).unwrap();
        let mut crc = crc32fast::Hasher::new();
        for i in 0..50 {
            let seed = crate::shard::scene_seed(crate::Split::Test, 0, i);
            crc.update(&crate::codec::encode(&generate_with(seed, &cfg)));
        }
        crc.finalize()
    }

    /// The same for world version 4, the curated benchmark's world, and version 5 as the
    /// study of docs/results.md generated it: later scenarios must not change them.
    #[test]
    fn worlds_4_and_5_are_the_generators_that_made_their_datasets() {
        assert_eq!(first_test_scenes_crc(4), PINNED_V4_CRC);
        assert_eq!(first_test_scenes_crc(5), PINNED_V5_CRC);
    }

    #[test]
    fn same_seed_same_scene() {
        assert_eq!(generate(7), generate(7));
        assert_ne!(generate(7), generate(8));
    }

    #[test]
    fn scenes_are_valid_and_complete() {
        for seed in 0..40 {
            let s = generate(seed);
            s.validate().unwrap();
            assert_eq!(s.ego.history.len(), HISTORY_STEPS);
            assert_eq!(s.ego.future.len(), FUTURE_STEPS);
            for a in &s.agents {
                assert_eq!(a.history.len(), HISTORY_STEPS);
                assert_eq!(a.future.len(), FUTURE_STEPS);
            }
        }
    }

    /// The first time (in steps after t) the ego's box overlaps an agent's, if any.
    fn first_collision(s: &Scene) -> Option<(usize, u32)> {
        let p = s.ego.vehicle;
        for k in 1..=40 {
            let e = &s.ego.future[k - 1].pose;
            let ego_box = box_corners(&p.center(e), p.length(), p.width);
            for a in &s.agents {
                let st = a.state_at(k as i64);
                if quads_overlap(&ego_box, &box_corners(&st.pose, a.length, a.width)) {
                    return Some((k, a.id));
                }
            }
        }
        None
    }

    /// The scenes of seeds `0..seeds` that carry `tag`, each checked to be free of collisions.
    fn tagged(cfg: &GenConfig, seeds: u64, tag: SceneTag) -> Vec<Scene> {
        (0..seeds)
            .map(|seed| (seed, generate_with(seed, cfg)))
            .filter(|(_, s)| s.has_tag(tag))
            .inspect(|(seed, s)| assert!(first_collision(s).is_none(), "seed {seed}: {:?}", first_collision(s)))
            .map(|(_, s)| s)
            .collect()
    }

    /// The lowest speed of the expert's future.
    fn min_future_speed(s: &Scene) -> f64 {
        s.ego.future.iter().map(|f| f.speed()).fold(f64::INFINITY, f64::min)
    }

    fn only(layout: Layout, f: impl Fn(&mut Scenarios)) -> GenConfig {
        let mut sc = Scenarios {
            cut_in: 0.0,
            road_crossing: 0.0,
            intruding_parked_car: 0.0,
            cyclists: 0.0,
            strollers: 0.0,
            stopped_lead: 0.0,
            braking_lead: 0.0,
            stopped_lead_early: 0.0,
            sudden_pedestrian: 0.0,
        };
        f(&mut sc);
        GenConfig {
            world: WORLD_VERSION,
            layout_weights: vec![(layout, 1.0)],
            scenarios: sc,
        }
    }

    /// The ego's states at every recorded time (history, t, future), with their step index
    /// relative to t.
    fn ego_states(s: &Scene) -> Vec<(i64, TrackState)> {
        let now = TrackState {
            pose: s.ego.pose,
            velocity: [
                s.ego.velocity[0] * s.ego.pose.heading.cos(),
                s.ego.velocity[0] * s.ego.pose.heading.sin(),
            ],
        };
        let h = s.ego.history.len() as i64;
        let mut out: Vec<(i64, TrackState)> = s
            .ego
            .history
            .iter()
            .enumerate()
            .map(|(k, st)| (k as i64 - h, *st))
            .collect();
        out.push((0, now));
        out.extend(s.ego.future.iter().enumerate().map(|(k, st)| (k as i64 + 1, *st)));
        out
    }

    fn ego_box(s: &Scene, st: &TrackState) -> [P2; 4] {
        let p = s.ego.vehicle;
        box_corners(&p.center(&st.pose), p.length(), p.width)
    }

    fn agent_box(a: &Agent, k: i64) -> [P2; 4] {
        let st = a.state_at(k);
        box_corners(&st.pose, a.length, a.width)
    }

    #[test]
    fn cut_ins_happen_and_the_expert_brakes_without_colliding() {
        let cfg = only(Layout::Straight, |s| s.cut_in = 1.0);
        let (mut cut_ins, mut braked) = (0, 0);
        for seed in 0..120 {
            let (s, events) = generate_traced(seed, &cfg);
            let cut = events.iter().find_map(|e| match *e {
                Event::LaneChange {
                    step,
                    id,
                    follower: Some(0),
                    forced: true,
                    ..
                } if step >= WARMUP_STEPS && step + 20 <= T0 + FUTURE_STEPS => Some((step as i64 - T0 as i64, id)),
                _ => None,
            });
            let Some((k_cut, id)) = cut else { continue };
            assert!(s.has_tag(SceneTag::CutIn), "seed {seed}");
            let cutter = s
                .agents
                .iter()
                .find(|a| a.id == id)
                .expect("the cutter is in the scene");
            cut_ins += 1;
            let states = ego_states(&s);
            for (k, st) in &states {
                assert!(
                    !quads_overlap(&ego_box(&s, st), &agent_box(cutter, *k)),
                    "seed {seed}: the expert hits the cutter at step {k}"
                );
            }
            // The cutter ends up ahead in the ego's lane, and when it is the slower, the
            // expert brakes within two seconds of the cut-in.
            let at = |k: i64| states.iter().find(|(j, _)| *j == k).map(|(_, s)| *s).unwrap();
            let end = states.last().unwrap().0;
            let rel = at(end).pose.relative(&cutter.state_at(end).pose);
            assert!(
                rel.x > 0.0 && rel.y.abs() < 1.2,
                "seed {seed}: cutter at {rel:?} at the end"
            );
            if cutter.state_at(k_cut).speed() < at(k_cut).speed() - 0.5 {
                let v0 = at(k_cut).speed();
                let v_min = (k_cut..=(k_cut + 20).min(end))
                    .map(|k| at(k).speed())
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    v_min < v0 - 0.3,
                    "seed {seed}: no braking after the cut-in ({v0} → {v_min})"
                );
                braked += 1;
            }
        }
        assert!(cut_ins >= 15, "only {cut_ins} cut-ins in 120 scenes");
        assert!(braked >= 3, "only {braked} cut-ins by slower vehicles");
    }

    #[test]
    fn the_expert_yields_to_pedestrians_on_a_crossing() {
        let cfg = only(Layout::Straight, |s| s.road_crossing = 1.0);
        let (mut yields, mut stops) = (0, 0);
        for seed in 0..80 {
            let s = generate_with(seed, &cfg);
            assert_eq!(s.map.crosswalks.len(), 1);
            let zebra = &s.map.crosswalks[0];
            let route = Path::new(&s.route_centerline());
            let states = ego_states(&s);
            let peds: Vec<&Agent> = s.agents.iter().filter(|a| a.class == AgentClass::Pedestrian).collect();
            assert!(!peds.is_empty(), "seed {seed}: no pedestrians at the crossing");
            let mut min_speed = f64::INFINITY;
            for (k, st) in &states {
                let me = ego_box(&s, st);
                for p in &peds {
                    assert!(
                        !quads_overlap(&me, &agent_box(p, *k)),
                        "seed {seed}: the expert hits a pedestrian"
                    );
                    // A pedestrian on the zebra in front of the expert: it keeps off the zebra.
                    let q = p.state_at(*k).pose;
                    let (sq, lat) = route.project([q.x, q.y]);
                    let (se, _) = route.project([st.pose.x, st.pose.y]);
                    if point_in_polygon([q.x, q.y], zebra) && lat.abs() < 2.2 && sq > se {
                        let on_zebra = me.iter().any(|c| point_in_polygon(*c, zebra));
                        assert!(
                            !on_zebra,
                            "seed {seed}: on the zebra at step {k} with a pedestrian in front"
                        );
                    }
                }
                let (se, _) = route.project([st.pose.x, st.pose.y]);
                let (sz, _) = route.project(zebra[0]);
                if (sz - se).abs() < 25.0 {
                    min_speed = min_speed.min(st.speed());
                }
            }
            if s.has_tag(SceneTag::YieldToPedestrian) {
                yields += 1;
                if min_speed < 1.0 {
                    stops += 1;
                }
            }
        }
        assert!(
            yields >= 15,
            "the expert yielded in only {yields} of 80 scenes with a crossing"
        );
        assert!(stops >= 5, "the expert (nearly) stopped in only {stops}");
    }

    #[test]
    fn the_expert_nudges_past_intruding_parked_cars_on_the_drivable_area() {
        let cfg = only(Layout::Straight, |s| s.intruding_parked_car = 1.0);
        let mut nudges = 0;
        for seed in 0..150 {
            let s = generate_with(seed, &cfg);
            if !s.has_tag(SceneTag::Nudge) {
                continue;
            }
            nudges += 1;
            let route = Path::new(&s.route_centerline());
            let mut max_lat: f64 = 0.0;
            for (k, st) in ego_states(&s) {
                let me = ego_box(&s, &st);
                for c in &me {
                    assert!(
                        s.map.drivable.iter().any(|d| point_in_polygon(*c, d)),
                        "seed {seed}: off the drivable area at step {k}"
                    );
                }
                for a in s.agents.iter().filter(|a| a.is_static) {
                    assert!(
                        !quads_overlap(&me, &agent_box(a, k)),
                        "seed {seed}: hits a parked car at step {k}"
                    );
                }
                max_lat = max_lat.max(route.project([st.pose.x, st.pose.y]).1.abs());
            }
            assert!(max_lat > 0.2, "seed {seed}: tagged a nudge but kept to the centreline");
            assert!(max_lat < 3.0, "seed {seed}: moved {max_lat} m sideways");
        }
        assert!(nudges >= 15, "only {nudges} nudges in 150 scenes");
    }

    #[test]
    fn merge_scenes_have_a_valid_route_and_the_expert_merges_without_colliding() {
        let cfg = only(Layout::Merge, |_| {});
        let mut through_taper = 0;
        for seed in 0..60 {
            let s = generate_with(seed, &cfg);
            s.validate().unwrap();
            assert!(s.has_tag(SceneTag::Merge));
            for w in s.route.windows(2) {
                assert!(s.map.lane(w[0]).unwrap().successors.contains(&w[1]), "seed {seed}");
            }
            assert!(first_collision(&s).is_none(), "seed {seed}: {:?}", first_collision(&s));
            let taper = s.route.get(1).and_then(|id| s.map.lane(*id));
            let ends = taper.is_some_and(|l| l.left_line == crate::scene::LineType::None);
            for (k, st) in ego_states(&s) {
                for c in &ego_box(&s, &st) {
                    assert!(
                        s.map.drivable.iter().any(|d| point_in_polygon(*c, d)),
                        "seed {seed} step {k}"
                    );
                }
            }
            if ends {
                // The ending lane's route: the expert is on the neighbour's centreline at the end.
                let last = s.ego.future.last().unwrap().pose;
                let after = Path::new(&s.map.lane(s.route[2]).unwrap().centerline);
                let (sa, lat) = after.project([last.x, last.y]);
                if sa > 5.0 {
                    assert!(lat.abs() < 0.6, "seed {seed}: {lat} m off the merged lane");
                    through_taper += 1;
                }
            }
        }
        assert!(
            through_taper >= 5,
            "only {through_taper} experts merged through the taper"
        );
    }

    #[test]
    fn a_stopped_lead_is_noticed_at_t_and_the_expert_stops_behind_it() {
        let cfg = only(Layout::Straight, |s| s.stopped_lead = 1.0);
        let scenes = tagged(&cfg, 100, SceneTag::StoppedLead);
        let tagged = scenes.len();
        // The ego's state at t does not give the stop away: it has not braked hard yet.
        let unrevealed = scenes.iter().filter(|s| s.ego.acceleration[0] > -1.0).count();
        let brakes = scenes
            .iter()
            .filter(|s| min_future_speed(s) < 0.5 || min_future_speed(s) < 0.6 * s.ego.velocity[0])
            .count();
        assert!(tagged >= 50, "only {tagged} of 100 scenes have a stopped lead");
        assert!(
            unrevealed * 2 >= tagged,
            "{unrevealed} of {tagged} show no braking at t"
        );
        assert!(
            brakes * 3 >= tagged * 2,
            "the expert slowed for it in {brakes} of {tagged}"
        );
    }

    #[test]
    fn a_stopped_lead_noticed_early_leaves_the_ego_slow_behind_it_at_t() {
        let cfg = only(Layout::Straight, |s| {
            s.stopped_lead = 1.0;
            s.stopped_lead_early = 1.0;
        });
        let scenes = tagged(&cfg, 100, SceneTag::StoppedLead);
        let tagged = scenes.len();
        // Braking at t already, or standing: the scenes of a queue, not of a surprise.
        let slow = scenes
            .iter()
            .filter(|s| s.ego.velocity[0] < 3.0 || s.ego.acceleration[0] < -1.0)
            .count();
        // Standing, or closing the last metres at a crawl as the traffic model does.
        let stays = scenes
            .iter()
            .filter(|s| s.ego.future.last().is_some_and(|f| f.speed() < 1.5))
            .count();
        assert!(tagged >= 50, "only {tagged} of 100 scenes have a stopped lead");
        assert!(slow * 4 >= tagged * 3, "{slow} of {tagged} are slow or braking at t");
        assert!(
            stays * 4 >= tagged * 3,
            "the expert crawls or stands at the end in {stays} of {tagged}"
        );
    }

    #[test]
    fn a_sudden_pedestrian_steps_out_around_t_and_the_expert_stops_for_them() {
        let cfg = only(Layout::Straight, |s| {
            s.road_crossing = 1.0;
            s.sudden_pedestrian = 1.0;
        });
        let scenes = tagged(&cfg, 150, SceneTag::SuddenPedestrian);
        let tagged = scenes.len();
        let unrevealed = scenes.iter().filter(|s| s.ego.acceleration[0] > -1.0).count();
        let brakes = scenes
            .iter()
            .filter(|s| min_future_speed(s) < 0.5 || min_future_speed(s) < 0.5 * s.ego.velocity[0])
            .count();
        assert!(tagged >= 40, "only {tagged} of 150 scenes have a sudden pedestrian");
        // Some step out up to a second before t, when the expert brakes already.
        assert!(
            unrevealed * 3 >= tagged,
            "{unrevealed} of {tagged} show no braking at t"
        );
        assert!(
            brakes * 3 >= tagged * 2,
            "the expert slowed for them in {brakes} of {tagged}"
        );
    }

    #[test]
    fn a_braking_lead_is_followed_without_collision() {
        let cfg = only(Layout::Straight, |s| s.braking_lead = 1.0);
        let (mut tagged, mut slowed) = (0, 0);
        for seed in 0..100 {
            let s = generate_with(seed, &cfg);
            if !s.has_tag(SceneTag::BrakingLead) {
                continue;
            }
            tagged += 1;
            assert!(first_collision(&s).is_none(), "seed {seed}: {:?}", first_collision(&s));
            let v0 = s.ego.velocity[0];
            if s.ego.future.iter().any(|f| f.speed() < v0 - 2.0) {
                slowed += 1;
            }
        }
        assert!(tagged >= 50, "only {tagged} of 100 scenes have a braking lead");
        assert!(slowed * 3 >= tagged * 2, "the expert slowed in {slowed} of {tagged}");
    }

    #[test]
    fn the_expert_does_not_collide() {
        let n = 150;
        let hits: Vec<(u64, usize, u32)> = (0..n)
            .filter_map(|seed| first_collision(&generate(seed)).map(|(k, id)| (seed, k, id)))
            .collect();
        assert!(
            hits.len() as u64 <= n / 50,
            "{} of {n} expert futures collide: {hits:?}",
            hits.len()
        );
    }
}
