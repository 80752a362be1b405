//! Three front pinhole cameras (front-left, front, front-right), ray-cast per pixel against the
//! same ground and boxes as the LiDAR, concatenated left | front | right into one image, as the
//! paper's §IV-B crops and joins NAVSIM's l0, f0 and r0 cameras.

use crate::lidar::{boxes, hit_box, hit_ground};
use crate::raster::{ground_grid, GROUND_CROSSWALK, GROUND_MARKING, GROUND_OFFROAD};
use crate::scene::{AgentClass, Scene};
use serde::{Deserialize, Serialize};
use tisa_core::example::CameraImage;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraRenderConfig {
    /// Width and height of the concatenated image (the paper preset: 1024 × 256).
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view of each of the three views, degrees; the side views are yawed
    /// by this much, so the three tile the front half-plane without overlap.
    pub fov_deg: f64,
    /// Camera position in the ego frame, metres.
    pub mount: [f64; 3],
    /// Downward pitch, degrees.
    pub pitch_deg: f64,
    /// Ground visible up to this range (m); beyond it the ground is drawn as off-road.
    pub ground_range: f64,
}

impl Default for CameraRenderConfig {
    fn default() -> Self {
        CameraRenderConfig {
            width: 1024,
            height: 256,
            fov_deg: 60.0,
            mount: [1.5, 0.0, 1.6],
            pitch_deg: 3.0,
            ground_range: 48.0,
        }
    }
}

impl CameraRenderConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.width < 3 || self.height == 0 || self.width * self.height > 16_000_000 {
            return Err(format!("camera size {}×{} out of range", self.width, self.height));
        }
        if !(self.fov_deg > 1.0 && self.fov_deg < 170.0 && self.mount[2] > 0.2 && self.ground_range > 0.0) {
            return Err("camera fov_deg, mount height or ground_range out of range".into());
        }
        Ok(())
    }
}

const SKY_TOP: [f32; 3] = [0.35, 0.55, 0.85];
const SKY_HORIZON: [f32; 3] = [0.75, 0.85, 0.95];

fn agent_colour(id: u32, class: AgentClass) -> [f32; 3] {
    match class {
        AgentClass::Pedestrian => [0.95, 0.55, 0.1],
        AgentClass::Cyclist => [0.6, 0.2, 0.8],
        AgentClass::StaticObject => [1.0, 0.45, 0.0],
        AgentClass::Vehicle => {
            const PALETTE: [[f32; 3]; 6] = [
                [0.7, 0.1, 0.1],
                [0.1, 0.2, 0.6],
                [0.8, 0.8, 0.8],
                [0.15, 0.15, 0.15],
                [0.2, 0.5, 0.3],
                [0.8, 0.7, 0.2],
            ];
            PALETTE[(id as usize * 7 + 3) % PALETTE.len()]
        }
    }
}

/// Renders the concatenated image; values in [0, 1], [3, height, width].
pub fn render(scene: &Scene, cfg: &CameraRenderConfig) -> CameraImage {
    let (w, h) = (cfg.width, cfg.height);
    let size = (2.0 * cfg.ground_range / 0.1).round() as usize;
    let grid = ground_grid(&scene.map, &scene.ego.pose, size, 0.1);
    let bxs = boxes(scene, cfg.mount, 200.0);
    let mut data = vec![0f32; 3 * w * h];
    let fov = cfg.fov_deg.to_radians();
    let pitch = -cfg.pitch_deg.to_radians();
    let (sp, cp) = pitch.sin_cos();
    let o = cfg.mount;
    // View v covers columns [v·w/3, (v+1)·w/3): left, front, right.
    for view in 0..3 {
        let (c0, c1) = (view * w / 3, (view + 1) * w / 3);
        let vw = (c1 - c0) as f64;
        let focal = 0.5 * vw / (0.5 * fov).tan();
        let yaw = (1.0 - view as f64) * fov;
        let (sy, cy) = yaw.sin_cos();
        for col in c0..c1 {
            let u = (col - c0) as f64 + 0.5 - 0.5 * vw;
            let az = yaw + (-u / focal).atan();
            let candidates: Vec<_> = bxs.iter().filter(|b| b.may_hit(az)).collect();
            for row in 0..h {
                let v = row as f64 + 0.5 - 0.5 * h as f64;
                // Camera frame: x forward, y left, z up; pitch about y, then yaw about z.
                let (dx, dy, dz) = (1.0, -u / focal, -v / focal);
                let (px, pz) = (cp * dx - sp * dz, sp * dx + cp * dz);
                let d0 = [cy * px - sy * dy, sy * px + cy * dy, pz];
                let n = (d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2]).sqrt();
                let d = [d0[0] / n, d0[1] / n, d0[2] / n];
                let mut best: Option<(f64, [f32; 3])> = None;
                for b in &candidates {
                    if let Some((t, axis)) = hit_box(b, o, d) {
                        if best.is_none_or(|(bt, _)| t < bt) {
                            let shade = [0.8, 0.65, 1.0][axis];
                            let c = agent_colour(b.id, b.class);
                            best = Some((t, [c[0] * shade, c[1] * shade, c[2] * shade]));
                        }
                    }
                }
                if d[2] < -1e-6 {
                    let (t, far) = match hit_ground(&grid, o, d, 0.15) {
                        Some((t, _)) => (t, false),
                        None => (-o[2] / d[2], true),
                    };
                    if best.is_none_or(|(bt, _)| t < bt) {
                        let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
                        let colour = match grid.at(p[0], p[1]) {
                            _ if far => [0.5, 0.52, 0.5],
                            GROUND_OFFROAD if p[2] > 0.14 => [0.55, 0.55, 0.5],
                            GROUND_OFFROAD => [0.65, 0.65, 0.6],
                            GROUND_MARKING | GROUND_CROSSWALK => [0.92, 0.92, 0.88],
                            _ => [0.3, 0.3, 0.32],
                        };
                        best = Some((t, colour));
                    }
                }
                let (t, colour) = best.unwrap_or((f64::INFINITY, sky(d[2])));
                // Haze towards the horizon colour with distance.
                let fog = if t.is_finite() {
                    (1.0 - (-t / 120.0).exp()) as f32
                } else {
                    0.0
                };
                for (ch, (&c, &hz)) in colour.iter().zip(&SKY_HORIZON).enumerate() {
                    data[(ch * h + row) * w + col] = c * (1.0 - fog) + hz * fog;
                }
            }
        }
    }
    CameraImage {
        width: w,
        height: h,
        data,
    }
}

fn sky(dz: f64) -> [f32; 3] {
    let u = (dz.max(0.0) * 3.0).min(1.0) as f32;
    [0, 1, 2].map(|k| SKY_HORIZON[k] * (1.0 - u) + SKY_TOP[k] * u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_road_below_and_sky_above() {
        let scene = crate::generate(3);
        let cfg = CameraRenderConfig {
            width: 96,
            height: 32,
            ..Default::default()
        };
        let img = render(&scene, &cfg);
        assert_eq!(img.data.len(), 3 * 96 * 32);
        assert!(img.data.iter().all(|v| (0.0..=1.0).contains(v)));
        // Top-centre pixel is sky (blue dominates), bottom-centre is ground (grey-ish).
        let px = |row: usize, col: usize| [0, 1, 2].map(|c| img.data[(c * 32 + row) * 96 + col]);
        let top = px(0, 48);
        assert!(top[2] > top[0], "{top:?}");
        let bottom = px(31, 48);
        assert!((bottom[2] - bottom[0]).abs() < 0.1, "{bottom:?}");
    }

    #[test]
    fn a_pedestrian_in_front_shows_in_its_colour_and_size() {
        use crate::scene::{Agent, Map, TrackState};
        use tisa_core::Pose2;
        let mut scene = Scene {
            map: Map {
                drivable: vec![vec![[-100.0, -5.0], [100.0, -5.0], [100.0, 5.0], [-100.0, 5.0]]],
                ..Default::default()
            },
            ..Default::default()
        };
        let cfg = CameraRenderConfig {
            width: 300,
            height: 100,
            ..Default::default()
        };
        let empty = render(&scene, &cfg);
        scene.agents.push(Agent {
            id: 1,
            class: AgentClass::Pedestrian,
            length: 0.6,
            width: 0.6,
            height: 1.8,
            state: TrackState {
                pose: Pose2::new(10.0, 0.0, 0.0),
                velocity: [0.0, 0.0],
            },
            is_static: false,
            history: vec![],
            future: vec![],
        });
        let img = render(&scene, &cfg);
        let px = |im: &CameraImage, row: usize, col: usize| [0, 1, 2].map(|c| im.data[(c * 100 + row) * 300 + col]);
        // Pixels that changed: the pedestrian's, orange (red > green > blue), and only a
        // narrow column in the middle of the front view (0.6 m wide at ~8.7 m from the lens).
        let mut cols = std::collections::BTreeSet::new();
        for row in 0..100 {
            for col in 0..300 {
                if px(&img, row, col) != px(&empty, row, col) {
                    let p = px(&img, row, col);
                    assert!(p[0] > p[1] && p[1] > p[2], "not the pedestrian's colour: {p:?}");
                    cols.insert(col);
                }
            }
        }
        assert!(!cols.is_empty(), "the pedestrian is not in the image");
        let (lo, hi) = (*cols.first().unwrap(), *cols.last().unwrap());
        assert!(lo > 140 && hi < 160 && hi - lo <= 8, "columns {lo}..{hi}");
    }
}
