//! Scene generation from a seed: layout, traffic placement, simulation, and the scene record.

use crate::geometry::{box_corners, dist, quads_overlap, Path, P2};
use crate::layouts::{self, BuiltMap, RouteSpec};
use crate::scene::{Agent, AgentClass, Ego, Layout, Scene, TrackState, FUTURE_STEPS, HISTORY_STEPS};
use crate::traffic::{Idm, Simulation, Vehicle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tisa_core::{Command, Pose2, VehicleParams};

/// Simulated steps before the history starts, so that the recorded motion is settled.
const WARMUP_STEPS: usize = 20;
/// Agents further than this from the ego at every recorded time are left out of the scene.
const KEEP_RADIUS: f64 = 80.0;

#[derive(Debug, Clone, PartialEq)]
pub struct GenConfig {
    /// Relative frequency of each layout.
    pub layout_weights: Vec<(Layout, f64)>,
}

impl Default for GenConfig {
    fn default() -> Self {
        GenConfig {
            layout_weights: vec![
                (Layout::Straight, 0.25),
                (Layout::Curved, 0.25),
                (Layout::Intersection, 0.35),
                (Layout::TJunction, 0.15),
            ],
        }
    }
}

/// The path of a lane sequence (extended straight past its end), the speed limit at each path
/// point, and the junction lanes' spans.
pub(crate) fn route_path(map: &crate::scene::Map, lanes: &[u32]) -> (Path, Vec<f64>, Vec<(f64, f64, u32)>) {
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
        if l.in_junction {
            spans.push((start, acc, l.id));
        }
    }
    let path = Path::new(&pts).extended(150.0);
    limits.resize(path.pts.len(), limits.last().copied().unwrap_or(10.0));
    (path, limits, spans)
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

fn ego_vehicle(built: &BuiltMap, spec: &RouteSpec, rng: &mut ChaCha8Rng) -> Vehicle {
    let (path, limits, spans) = route_path(&built.map, &spec.lanes);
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
    let limit = limits.first().copied().unwrap_or(10.0);
    let v = limit * idm.speed_factor * rng.random_range(0.6..1.0);
    let lead_in = (WARMUP_STEPS + HISTORY_STEPS) as f64 * 0.1 * v;
    let s_t0 = match built.layout {
        Layout::Straight | Layout::Curved => rng.random_range(100.0..(path.length() - 250.0).max(110.0)),
        Layout::Intersection | Layout::TJunction => {
            if rng.random_bool(0.15) {
                first_len + rng.random_range(0.0..8.0)
            } else {
                first_len - rng.random_range(3.0..60.0)
            }
        }
    };
    let s0 = (s_t0 - lead_in).max(0.0);
    let mut ego = Vehicle::on_path(
        0,
        AgentClass::Vehicle,
        (params.length(), params.width, 1.8),
        path,
        &limits,
        spans,
        s0,
        v,
        idm,
    );
    ego.is_ego = true;
    ego.front = params.front_length;
    ego.rear = params.rear_length;
    ego.center_offset = (params.front_length - params.rear_length) / 2.0;
    ego
}

fn place_traffic(built: &BuiltMap, rng: &mut ChaCha8Rng, vehicles: &mut Vec<Vehicle>) {
    let ego_pose = vehicles[0].pose;
    let junction = matches!(built.layout, Layout::Intersection | Layout::TJunction);
    let density = rng.random_range(0.4..2.2); // vehicles per 100 m of lane (roads)
                                              // Group routes by their first lane; a vehicle on that lane picks one of them.
    let mut firsts: Vec<u32> = built.routes.iter().map(|r| r.lanes[0]).collect();
    firsts.sort_unstable();
    firsts.dedup();
    let mut next_id = 1;
    for first in firsts {
        let options: Vec<&RouteSpec> = built.routes.iter().filter(|r| r.lanes[0] == first).collect();
        let Some(lane) = built.map.lane(first) else { continue };
        let lane_len = Path::new(&lane.centerline).length();
        let (count, range) = if junction {
            let incoming = options.iter().any(|r| r.lanes.len() > 1);
            let n = if incoming {
                rng.random_range(0..=3)
            } else {
                rng.random_range(0..=1)
            };
            (n, (0.0, (lane_len - 2.0).max(1.0)))
        } else {
            let (s_ego, _) = Path::new(&lane.centerline).project([ego_pose.x, ego_pose.y]);
            let lo = (s_ego - 100.0).max(0.0);
            let hi = (s_ego + 140.0).min(lane_len - 150.0).max(lo + 1.0);
            (((hi - lo) / 100.0 * density).round() as usize, (lo, hi))
        };
        for _ in 0..count {
            let spec = options[rng.random_range(0..options.len())];
            let (path, limits, spans) = route_path(&built.map, &spec.lanes);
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
                    limits[0] * idm.speed_factor * rng.random_range(0.6..1.0)
                };
                if fits(vehicles, &path, s, v, dims) {
                    vehicles.push(Vehicle::on_path(
                        next_id,
                        AgentClass::Vehicle,
                        dims,
                        path.clone(),
                        &limits,
                        spans.clone(),
                        s,
                        v,
                        idm,
                    ));
                    next_id += 1;
                    break;
                }
            }
        }
    }
    for strip in &built.parking {
        let path = Path::new(strip);
        let (s_ego, _) = path.project([ego_pose.x, ego_pose.y]);
        let mut s = (s_ego - 80.0).max(5.0);
        let fill = rng.random_range(0.3..0.9);
        while s < (s_ego + 140.0).min(path.length() - 5.0) {
            let dims = (
                rng.random_range(4.0..5.0),
                rng.random_range(1.7..1.95),
                rng.random_range(1.4..1.8),
            );
            let s_c = s + dims.0 / 2.0;
            if rng.random_bool(fill) {
                let mut p = path.pose_at(s_c);
                let lateral = rng.random_range(-0.2..0.2);
                p = p.compose(&Pose2::new(0.0, lateral, rng.random_range(-0.05..0.05)));
                let mut v = Vehicle::on_path(
                    next_id,
                    AgentClass::Vehicle,
                    dims,
                    path.clone(),
                    &[1.0; 2],
                    vec![],
                    s_c,
                    0.0,
                    Idm::default(),
                );
                v.pose = p;
                v.is_static = true;
                vehicles.push(v);
                next_id += 1;
            }
            s += dims.0 + rng.random_range(1.0..8.0);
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

/// Generates one scene, deterministically from `seed`.
pub fn generate_with(seed: u64, cfg: &GenConfig) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let layout = layout_of(cfg, &mut rng);
    let built = layouts::build(layout, &mut rng);
    let spec_index = built.ego_routes[rng
        .random_range(0..built.ego_routes.len().max(1))
        .min(built.ego_routes.len().saturating_sub(1))];
    let spec = built.routes[spec_index].clone();
    let ego = ego_vehicle(&built, &spec, &mut rng);
    let mut vehicles = vec![ego];
    place_traffic(&built, &mut rng, &mut vehicles);

    let total = WARMUP_STEPS + HISTORY_STEPS + FUTURE_STEPS;
    let mut sim = Simulation::new(vehicles);
    let mut records: Vec<Vec<TrackState>> = vec![Vec::with_capacity(total + 1); sim.vehicles.len()];
    let mut ego_controls = Vec::with_capacity(total + 1);
    let record = |sim: &Simulation, records: &mut Vec<Vec<TrackState>>, ctl: &mut Vec<(f64, f64, f64)>| {
        for (r, v) in records.iter_mut().zip(&sim.vehicles) {
            r.push(if v.is_ego { v.track_state() } else { v.center_state() });
        }
        let e = &sim.vehicles[0];
        ctl.push((e.a, e.yaw_rate, e.s));
    };
    record(&sim, &mut records, &mut ego_controls);
    for _ in 0..total {
        sim.step();
        record(&sim, &mut records, &mut ego_controls);
    }
    let t0 = WARMUP_STEPS + HISTORY_STEPS;
    let ego_track = &records[0];
    let (a, w, s_t0) = ego_controls[t0];
    let now = ego_track[t0];
    let speed = now.speed();
    let e = &sim.vehicles[0];
    let command = match spec.command {
        Command::Straight | Command::Unknown => Command::Straight,
        turn => match e.junction_spans.first() {
            Some(&(start, end, _)) if s_t0 < end && start - s_t0 < 60.0 => turn,
            _ => Command::Straight,
        },
    };
    let ego_scene = Ego {
        pose: now.pose,
        velocity: [speed, 0.0],
        acceleration: [a, speed * w],
        command,
        vehicle: VehicleParams::default(),
        history: ego_track[WARMUP_STEPS..t0].to_vec(),
        future: ego_track[t0 + 1..].to_vec(),
    };
    let ego_pos = |k: usize| [ego_track[k].pose.x, ego_track[k].pose.y];
    let mut agents = vec![];
    for (v, track) in sim.vehicles.iter().zip(&records).skip(1) {
        let near = (WARMUP_STEPS..=total).any(|k| dist(ego_pos(k), [track[k].pose.x, track[k].pose.y]) < KEEP_RADIUS);
        if !near {
            continue;
        }
        agents.push(Agent {
            id: v.id,
            class: v.class,
            length: v.length,
            width: v.width,
            height: v.height,
            state: track[t0],
            is_static: v.is_static,
            history: track[WARMUP_STEPS..t0].to_vec(),
            future: track[t0 + 1..].to_vec(),
        });
    }
    let mut scene = Scene {
        id: seed,
        layout,
        ego: ego_scene,
        agents,
        map: built.map,
        route: spec.lanes,
    };
    scene.quantize();
    scene
}

#[cfg(test)]
mod tests {
    use super::*;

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
                assert_eq!(a.future.len(), FUTURE_STEPS);
            }
        }
    }

    #[test]
    fn the_expert_does_not_collide() {
        let mut hits = 0;
        let n = 100;
        for seed in 0..n {
            let s = generate(seed);
            let p = s.ego.vehicle;
            'scene: for k in 1..=40 {
                let e = &s.ego.future[k - 1].pose;
                let ego_box = box_corners(&p.center(e), p.length(), p.width);
                for a in &s.agents {
                    let st = a.state_at(k as i64);
                    if quads_overlap(&ego_box, &box_corners(&st.pose, a.length, a.width)) {
                        hits += 1;
                        break 'scene;
                    }
                }
            }
        }
        assert!(hits <= n / 50, "{hits} of {n} expert futures collide");
    }
}
