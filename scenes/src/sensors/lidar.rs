//! A rotating multi-beam roof LiDAR, ray-cast against the ground (road at z = 0, sidewalk at
//! the kerb height, the kerb face between them) and the agents' boxes; the first hit along a
//! ray wins, so occlusion is real. Intensity is high on painted lines. Points come out in the
//! ego frame (z above the ground at the ego), ready for `tisa_core::bev::build_bev`.

use crate::raster::{ground_grid, EgoGrid, GROUND_CROSSWALK, GROUND_MARKING, GROUND_OFFROAD};
use crate::scene::{Agent, AgentClass, Scene, TrackState, SCENE_DT};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use tisa_core::{LidarPoint, Pose2};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LidarConfig {
    pub beams: usize,
    /// Lowest and highest beam elevation, degrees.
    pub elevation_min_deg: f64,
    pub elevation_max_deg: f64,
    /// Firings per revolution.
    pub azimuth_steps: usize,
    /// Sensor position in the ego frame (x, y, z above ground), metres.
    pub mount: [f64; 3],
    pub max_range: f64,
    /// Uniform range noise half-width (m) and the fraction of dropped returns.
    pub range_noise: f64,
    pub dropout: f64,
    pub kerb_height: f64,
    /// Ground lookup raster: metres per cell and half-size (m).
    pub ground_resolution: f64,
    pub ground_range: f64,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            beams: 32,
            elevation_min_deg: -25.0,
            elevation_max_deg: 3.0,
            azimuth_steps: 720,
            mount: [1.3, 0.0, 1.9],
            max_range: 80.0,
            range_noise: 0.02,
            dropout: 0.03,
            kerb_height: 0.15,
            ground_resolution: 0.1,
            ground_range: 40.0,
        }
    }
}

impl LidarConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.beams == 0 || self.azimuth_steps == 0 {
            return Err("lidar beams and azimuth_steps must be positive".into());
        }
        if !(self.elevation_min_deg <= self.elevation_max_deg
            && self.max_range > 0.0
            && self.mount[2] > self.kerb_height)
        {
            return Err("lidar elevations, max_range or mount height are inconsistent".into());
        }
        if !(self.ground_resolution > 0.0 && self.ground_range > 0.0 && (0.0..1.0).contains(&self.dropout)) {
            return Err("lidar ground raster or dropout out of range".into());
        }
        Ok(())
    }
}

/// An agent box in the ego frame, prepared for ray tests.
pub(crate) struct RayBox {
    cx: f64,
    cy: f64,
    cos: f64,
    sin: f64,
    half_l: f64,
    half_w: f64,
    height: f64,
    intensity: f32,
    pub(crate) id: u32,
    pub(crate) class: AgentClass,
    az: f64,
    half_angle: f64,
}

pub(crate) fn boxes(scene: &Scene, mount: [f64; 3], max_range: f64) -> Vec<RayBox> {
    boxes_seen_from(
        &scene.ego.pose,
        scene.agents.iter().map(|a| (a, a.state.pose)),
        mount,
        max_range,
    )
}

/// The boxes of `agents` at the given box-centre poses, seen from an ego at `ego`.
fn boxes_seen_from<'a>(
    ego: &Pose2,
    agents: impl Iterator<Item = (&'a Agent, Pose2)>,
    mount: [f64; 3],
    max_range: f64,
) -> Vec<RayBox> {
    let (mx, my) = (mount[0], mount[1]);
    agents
        .filter_map(|(a, pose)| {
            let c = ego.relative(&pose);
            let (dx, dy) = (c.x - mx, c.y - my);
            let r = dx.hypot(dy);
            let radius = 0.5 * a.length.hypot(a.width);
            if r - radius > max_range {
                return None;
            }
            let half_angle = if r > radius { (radius / r).asin() } else { PI };
            let intensity = match a.class {
                AgentClass::Vehicle => 0.45,
                AgentClass::Pedestrian => 0.3,
                AgentClass::Cyclist => 0.35,
                AgentClass::StaticObject => 0.6,
            };
            Some(RayBox {
                cx: c.x,
                cy: c.y,
                cos: c.heading.cos(),
                sin: c.heading.sin(),
                half_l: a.length / 2.0,
                half_w: a.width / 2.0,
                height: a.height,
                intensity,
                id: a.id,
                class: a.class,
                az: dy.atan2(dx),
                half_angle,
            })
        })
        .collect()
}

impl RayBox {
    /// Whether a ray at azimuth `az` (from the sensor) can meet this box.
    pub(crate) fn may_hit(&self, az: f64) -> bool {
        tisa_core::se2::wrap_angle(az - self.az).abs() <= self.half_angle
    }

    /// The nearest and farthest horizontal distance from `(x, y)` that a point of the box can
    /// have (by its circumscribed circle), and its height.
    pub(crate) fn reach_from(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let r = (self.cx - x).hypot(self.cy - y);
        let radius = self.half_l.hypot(self.half_w);
        ((r - radius).max(0.0), r + radius, self.height)
    }
}

/// Slab test: the entry distance of the ray into the box, if it hits in front of the origin,
/// and the axis of the face it enters through (0 front/back, 1 sides, 2 top).
pub(crate) fn hit_box(b: &RayBox, o: [f64; 3], d: [f64; 3]) -> Option<(f64, usize)> {
    // Into the box frame.
    let (px, py) = (o[0] - b.cx, o[1] - b.cy);
    let lo = [b.cos * px + b.sin * py, -b.sin * px + b.cos * py, o[2]];
    let ld = [b.cos * d[0] + b.sin * d[1], -b.sin * d[0] + b.cos * d[1], d[2]];
    let bounds = [(-b.half_l, b.half_l), (-b.half_w, b.half_w), (0.0, b.height)];
    let (mut t0, mut t1, mut axis) = (0.0f64, f64::INFINITY, 0);
    for k in 0..3 {
        if ld[k].abs() < 1e-12 {
            if lo[k] < bounds[k].0 || lo[k] > bounds[k].1 {
                return None;
            }
            continue;
        }
        let (a, c) = ((bounds[k].0 - lo[k]) / ld[k], (bounds[k].1 - lo[k]) / ld[k]);
        let (near, far) = if a < c { (a, c) } else { (c, a) };
        if near > t0 {
            t0 = near;
            axis = k;
        }
        t1 = t1.min(far);
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 1e-6).then_some((t0, axis))
}

fn is_offroad(g: &EgoGrid, p: [f64; 3]) -> bool {
    g.at(p[0], p[1]) == GROUND_OFFROAD
}

fn along(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
}

/// The ground hit of a downward ray: distance and intensity; `None` beyond the ground raster,
/// where the ground is unknown (the raster covers the BEV with room to spare).
pub(crate) fn hit_ground(g: &EgoGrid, o: [f64; 3], d: [f64; 3], kerb: f64) -> Option<(f64, f32)> {
    let t_side = (kerb - o[2]) / d[2];
    let side = along(o, d, t_side);
    g.cell(side[0], side[1])?;
    if is_offroad(g, side) {
        return Some((t_side, 0.25)); // the sidewalk surface
    }
    let t_road = -o[2] / d[2];
    let road = along(o, d, t_road);
    g.cell(road[0], road[1])?;
    if !is_offroad(g, road) {
        let intensity = match g.at(road[0], road[1]) {
            GROUND_MARKING | GROUND_CROSSWALK => 0.85,
            _ => 0.08,
        };
        return Some((t_road, intensity));
    }
    // Over the road at kerb height, off it at the ground: the ray meets the kerb face.
    let (mut lo, mut hi) = (t_side, t_road);
    for _ in 0..8 {
        let mid = 0.5 * (lo + hi);
        if is_offroad(g, along(o, d, mid)) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some((0.5 * (lo + hi), 0.3))
}

/// Renders one sweep for the ego of `scene`; deterministic in the scene (its id seeds the noise).
pub fn render(scene: &Scene, cfg: &LidarConfig) -> Vec<LidarPoint> {
    let size = (2.0 * cfg.ground_range / cfg.ground_resolution).round().max(1.0) as usize;
    let grid = ground_grid(&scene.map, &scene.ego.pose, size, cfg.ground_resolution);
    let boxes = boxes(scene, cfg.mount, cfg.max_range);
    let mut rng = ChaCha8Rng::seed_from_u64(scene.id ^ 0x11DA_2000_5EED);
    let o = cfg.mount;
    let elevations: Vec<f64> = (0..cfg.beams)
        .map(|b| {
            let u = if cfg.beams > 1 {
                b as f64 / (cfg.beams - 1) as f64
            } else {
                0.5
            };
            (cfg.elevation_min_deg + u * (cfg.elevation_max_deg - cfg.elevation_min_deg)).to_radians()
        })
        .collect();
    let mut points = Vec::with_capacity(cfg.beams * cfg.azimuth_steps);
    let mut candidates: Vec<&RayBox> = Vec::with_capacity(boxes.len());
    for i in 0..cfg.azimuth_steps {
        let az = -PI + (i as f64 + 0.5) * 2.0 * PI / cfg.azimuth_steps as f64;
        candidates.clear();
        candidates.extend(boxes.iter().filter(|b| b.may_hit(az)));
        let (sa, ca) = az.sin_cos();
        for &el in &elevations {
            let (se, ce) = el.sin_cos();
            let d = [ce * ca, ce * sa, se];
            let mut best: Option<(f64, f32)> = None;
            for b in &candidates {
                if let Some((t, _)) = hit_box(b, o, d) {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, b.intensity));
                    }
                }
            }
            if d[2] < -1e-6 {
                if let Some((t, inten)) = hit_ground(&grid, o, d, cfg.kerb_height) {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        best = Some((t, inten));
                    }
                }
            }
            // Draw the noise for every ray, hit or not, so that one ray's outcome does not
            // shift every later ray's noise.
            let noise: f64 = rng.random_range(-1.0..1.0) * cfg.range_noise;
            let drop = rng.random::<f64>() < cfg.dropout;
            let jitter: f32 = rng.random_range(-0.03..0.03);
            let Some((t, intensity)) = best else { continue };
            if drop || t > cfg.max_range {
                continue;
            }
            let p = along(o, d, t + noise);
            points.push(LidarPoint {
                x: p[0] as f32,
                y: p[1] as f32,
                z: p[2] as f32,
                intensity: (intensity + jitter).clamp(0.0, 1.0),
            });
        }
    }
    points
}

/// The state `age` s before t of a track whose present is `now` and whose history (oldest
/// first, at 0.1 s) is `history`; where the history is shorter, `now` moved back at its
/// velocity (a caller's scene may carry no history).
fn state_before(now: &TrackState, history: &[TrackState], age: f64) -> TrackState {
    let k = (age / SCENE_DT).round() as usize;
    if k == 0 {
        return *now;
    }
    if k <= history.len() {
        return history[history.len() - k];
    }
    let mut s = *now;
    s.pose.x -= now.velocity[0] * age;
    s.pose.y -= now.velocity[1] * age;
    s
}

/// The ego's rear-axle pose `age` s before t.
pub fn ego_pose_before(scene: &Scene, age: f64) -> Pose2 {
    let e = &scene.ego;
    let (sn, cs) = e.pose.heading.sin_cos();
    let (vx, vy) = (e.velocity[0], e.velocity[1]);
    let now = TrackState {
        pose: e.pose,
        velocity: [vx * cs - vy * sn, vx * sn + vy * cs],
    };
    state_before(&now, &e.history, age).pose
}

/// An agent's box-centre pose `age` s before t.
pub fn agent_pose_before(agent: &Agent, age: f64) -> Pose2 {
    state_before(&agent.state, &agent.history, age).pose
}

/// The obstacle returns of the sweep `age` s before t, in the ego frame at t: rays from where
/// the ego was then against the agents' boxes where they were then. Only the obstacle channel
/// reads them, so the ground is a flat road that ends rays, without kerbs or markings.
pub fn render_past_obstacles(scene: &Scene, cfg: &LidarConfig, age: f64) -> Vec<LidarPoint> {
    let then = ego_pose_before(scene, age);
    let boxes = boxes_seen_from(
        &then,
        scene.agents.iter().map(|a| (a, agent_pose_before(a, age))),
        cfg.mount,
        cfg.max_range,
    );
    let to_now = scene.ego.pose.relative(&then);
    let (sn, cs) = to_now.heading.sin_cos();
    let mut rng = ChaCha8Rng::seed_from_u64(scene.id ^ 0x9A57_5EED_0000_0001);
    let o = cfg.mount;
    let mut points = vec![];
    for i in 0..cfg.azimuth_steps {
        let az = -PI + (i as f64 + 0.5) * 2.0 * PI / cfg.azimuth_steps as f64;
        let candidates: Vec<&RayBox> = boxes.iter().filter(|b| b.may_hit(az)).collect();
        if candidates.is_empty() {
            continue;
        }
        let (sa, ca) = az.sin_cos();
        for b in 0..cfg.beams {
            let u = if cfg.beams > 1 {
                b as f64 / (cfg.beams - 1) as f64
            } else {
                0.5
            };
            let el = (cfg.elevation_min_deg + u * (cfg.elevation_max_deg - cfg.elevation_min_deg)).to_radians();
            let (se, ce) = el.sin_cos();
            let d = [ce * ca, ce * sa, se];
            let ground = if d[2] < -1e-6 { -o[2] / d[2] } else { f64::INFINITY };
            let hit = candidates
                .iter()
                .filter_map(|bx| hit_box(bx, o, d).map(|(t, _)| (t, bx.intensity)))
                .filter(|&(t, _)| t < ground)
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let noise: f64 = rng.random_range(-1.0..1.0) * cfg.range_noise;
            let drop = rng.random::<f64>() < cfg.dropout;
            let Some((t, intensity)) = hit.filter(|&(t, _)| !drop && t <= cfg.max_range) else {
                continue;
            };
            let p = along(o, d, t + noise);
            points.push(LidarPoint {
                x: (to_now.x + cs * p[0] - sn * p[1]) as f32,
                y: (to_now.y + sn * p[0] + cs * p[1]) as f32,
                z: p[2] as f32,
                intensity,
            });
        }
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Agent, Map, TrackState};
    use tisa_core::Pose2;

    fn flat_road_scene() -> Scene {
        let map = Map {
            lanes: vec![],
            drivable: vec![vec![[-100.0, -5.0], [100.0, -5.0], [100.0, 5.0], [-100.0, 5.0]]],
            ..Default::default()
        };
        Scene {
            map,
            ..Default::default()
        }
    }

    #[test]
    fn ground_and_kerbs() {
        let s = flat_road_scene();
        let cfg = LidarConfig {
            dropout: 0.0,
            range_noise: 0.0,
            ..Default::default()
        };
        let pts = render(&s, &cfg);
        assert!(pts.len() > 10_000, "{}", pts.len());
        for p in &pts {
            if p.y.abs() < 4.9 {
                assert!(p.z.abs() < 1e-3, "road point at height {} {:?}", p.z, p);
            }
            if p.y.abs() > 5.1 {
                assert!((p.z - 0.15).abs() < 1e-3, "sidewalk point at height {}", p.z);
            }
        }
        // Some rays meet the kerb face.
        assert!(pts.iter().any(|p| p.z > 0.01 && p.z < 0.14));
    }

    #[test]
    fn a_box_occludes_what_is_behind_it() {
        let mut s = flat_road_scene();
        s.agents.push(Agent {
            id: 1,
            class: AgentClass::Vehicle,
            length: 4.5,
            width: 2.0,
            height: 1.6,
            state: TrackState {
                pose: Pose2::new(10.0, 0.0, 0.0),
                velocity: [0.0, 0.0],
            },
            is_static: false,
            history: vec![],
            future: vec![],
        });
        let cfg = LidarConfig {
            dropout: 0.0,
            range_noise: 0.0,
            ..Default::default()
        };
        let pts = render(&s, &cfg);
        let on_box = pts
            .iter()
            .filter(|p| p.z > 0.2 && (p.x - 7.75).abs() < 0.05 && p.y.abs() < 1.0)
            .count();
        assert!(on_box > 20, "{on_box} returns on the box's rear face");
        // The shadow: no ground returns right behind the box.
        let shadow = pts
            .iter()
            .filter(|p| p.x > 13.0 && p.x < 20.0 && p.y.abs() < 0.5)
            .count();
        assert_eq!(shadow, 0);
    }

    fn person(id: u32, class: AgentClass, x: f64, y: f64, length: f64, width: f64, height: f64) -> Agent {
        Agent {
            id,
            class,
            length,
            width,
            height,
            state: TrackState {
                pose: Pose2::new(x, y, 0.0),
                velocity: [0.0, 0.0],
            },
            is_static: false,
            history: vec![],
            future: vec![],
        }
    }

    #[test]
    fn pedestrians_and_cyclists_return_points_within_their_own_boxes() {
        let mut s = flat_road_scene();
        s.agents
            .push(person(1, AgentClass::Pedestrian, 8.0, 2.0, 0.6, 0.6, 1.8));
        s.agents.push(person(2, AgentClass::Cyclist, 12.0, -3.0, 1.8, 0.7, 1.7));
        let cfg = LidarConfig {
            dropout: 0.0,
            range_noise: 0.0,
            ..Default::default()
        };
        let pts = render(&s, &cfg);
        let inside = |p: &LidarPoint, x: f64, y: f64, hl: f64, hw: f64, h: f64| {
            (p.x as f64 - x).abs() <= hl + 0.01
                && (p.y as f64 - y).abs() <= hw + 0.01
                && p.z > 0.2
                && (p.z as f64) <= h + 0.01
        };
        let ped = pts.iter().filter(|p| inside(p, 8.0, 2.0, 0.3, 0.3, 1.8)).count();
        let cyc = pts.iter().filter(|p| inside(p, 12.0, -3.0, 0.9, 0.35, 1.7)).count();
        assert!(ped >= 10, "{ped} returns on the pedestrian");
        assert!(cyc >= 10, "{cyc} returns on the cyclist");
        // Nothing above their heights there, and a narrow shadow behind the pedestrian.
        assert!(!pts
            .iter()
            .any(|p| (p.x - 8.0).abs() < 0.3 && (p.y - 2.0).abs() < 0.3 && p.z > 1.85));
        let shadow = pts
            .iter()
            .filter(|p| p.x > 9.0 && p.x < 12.0 && (p.y as f64 - 2.0 * p.x as f64 / 8.0).abs() < 0.05)
            .count();
        assert_eq!(shadow, 0, "ground seen through the pedestrian");
    }
}
