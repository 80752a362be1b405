//! Three front pinhole cameras (front-left, front, front-right), ray-cast per pixel against the
//! same ground and boxes as the LiDAR, concatenated left | front | right into one image, as the
//! paper's §IV-B crops and joins NAVSIM's l0, f0 and r0 cameras.

use crate::lidar::{boxes, hit_box, RayBox};
use crate::raster::{ground_grid, CellFinder, EgoGrid, GROUND_CROSSWALK, GROUND_MARKING, GROUND_OFFROAD};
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

/// Kerb height the camera sees, as the LiDAR's default.
const KERB: f64 = 0.15;
/// Slack (m) of the vertical box cull, far above the rounding of the slab test.
const CULL_SLACK: f64 = 1e-3;

/// One of the three views: its columns, orientation and, per column, the boxes whose
/// azimuth window the column's rays fall in.
struct View {
    c0: usize,
    focal: f64,
    sin_yaw: f64,
    cos_yaw: f64,
    /// Per column: the horizontal image-plane coordinate `-u / focal`.
    dy: Vec<f64>,
    /// Per column: `candidates[starts[i]..starts[i + 1]]` are the box indices to test.
    starts: Vec<usize>,
    candidates: Vec<u32>,
}

impl View {
    fn new(view: usize, cfg: &CameraRenderConfig, bxs: &[RayBox]) -> View {
        let w = cfg.width;
        let fov = cfg.fov_deg.to_radians();
        // View v covers columns [v·w/3, (v+1)·w/3): left, front, right.
        let (c0, c1) = (view * w / 3, (view + 1) * w / 3);
        let vw = (c1 - c0) as f64;
        let focal = 0.5 * vw / (0.5 * fov).tan();
        let yaw = (1.0 - view as f64) * fov;
        let (sin_yaw, cos_yaw) = yaw.sin_cos();
        let mut dy = Vec::with_capacity(c1 - c0);
        let mut starts = Vec::with_capacity(c1 - c0 + 1);
        let mut candidates = vec![];
        starts.push(0);
        for col in c0..c1 {
            let u = (col - c0) as f64 + 0.5 - 0.5 * vw;
            let az = yaw + (-u / focal).atan();
            dy.push(-u / focal);
            candidates.extend((0..bxs.len()).filter(|&i| bxs[i].may_hit(az)).map(|i| i as u32));
            starts.push(candidates.len());
        }
        View {
            c0,
            focal,
            sin_yaw,
            cos_yaw,
            dy,
            starts,
            candidates,
        }
    }
}

/// What a box allows of a ray's slope: a ray whose height is outside [0, height] (with slack)
/// over the whole band of horizontal distances the box occupies cannot hit it. Conservative,
/// so skipping such boxes leaves every pixel as the full test would draw it.
struct HeightBand {
    near: f64,
    far: f64,
    top: f64,
}

impl HeightBand {
    fn new(b: &RayBox, o: [f64; 3]) -> HeightBand {
        let (near, far, height) = b.reach_from(o[0], o[1]);
        HeightBand {
            near: (near - CULL_SLACK).max(0.0),
            far: far + CULL_SLACK,
            top: height + CULL_SLACK,
        }
    }

    /// `slope` is the ray's rise per horizontal metre; `z0` the camera height. A NaN slope
    /// (a vertical ray) is never culled.
    #[inline]
    fn misses(&self, z0: f64, slope: f64) -> bool {
        let (zn, zf) = (z0 + slope * self.near, z0 + slope * self.far);
        (zn < -CULL_SLACK && zf < -CULL_SLACK) || (zn > self.top && zf > self.top)
    }
}

/// Rows per parallel task: enough to amortise the task, few enough to balance sky and road.
const BAND_ROWS: usize = 16;

/// Renders the concatenated image; values in [0, 1], [3, height, width].
///
/// Bands of rows run in parallel on rayon's pool (each pixel depends only on the scene, so
/// the image is the same on any number of threads).
pub fn render(scene: &Scene, cfg: &CameraRenderConfig) -> CameraImage {
    use rayon::prelude::*;
    let (w, h) = (cfg.width, cfg.height);
    let frame = Frame::new(scene, cfg);
    let mut data = vec![0f32; 3 * w * h];
    let (red, rest) = data.split_at_mut(w * h);
    let (green, blue) = rest.split_at_mut(w * h);
    let chunk = w * BAND_ROWS;
    red.par_chunks_mut(chunk)
        .zip(green.par_chunks_mut(chunk))
        .zip(blue.par_chunks_mut(chunk))
        .enumerate()
        .for_each(|(band, ((r, g), b))| {
            let mut scratch = Scratch::new(w);
            for (k, ((r, g), b)) in r.chunks_mut(w).zip(g.chunks_mut(w)).zip(b.chunks_mut(w)).enumerate() {
                frame.render_row(band * BAND_ROWS + k, &mut scratch, [r, g, b]);
            }
        });
    CameraImage {
        width: w,
        height: h,
        data,
    }
}

/// What every pixel of one render shares: the ground, the boxes, the views.
struct Frame {
    grid: EgoGrid,
    find: CellFinder,
    o: [f64; 3],
    bxs: Vec<RayBox>,
    bands: Vec<HeightBand>,
    colours: Vec<[f32; 3]>,
    views: Vec<View>,
    height: usize,
    sin_pitch: f64,
    cos_pitch: f64,
}

/// Per-row buffers of one thread.
struct Scratch {
    dirs: Vec<[f64; 3]>,
    probes: Vec<GroundProbe>,
    shaded: Vec<(f64, [f32; 3])>,
}

impl Scratch {
    fn new(w: usize) -> Scratch {
        Scratch {
            dirs: vec![[0.0; 3]; w],
            probes: vec![GroundProbe::default(); w],
            shaded: vec![(0.0, [0.0; 3]); w],
        }
    }
}

impl Frame {
    fn new(scene: &Scene, cfg: &CameraRenderConfig) -> Frame {
        let size = (2.0 * cfg.ground_range / 0.1).round() as usize;
        let grid = ground_grid(&scene.map, &scene.ego.pose, size, 0.1);
        let o = cfg.mount;
        let bxs = boxes(scene, o, 200.0);
        let pitch = -cfg.pitch_deg.to_radians();
        let (sin_pitch, cos_pitch) = pitch.sin_cos();
        Frame {
            find: grid.finder(),
            grid,
            o,
            bands: bxs.iter().map(|b| HeightBand::new(b, o)).collect(),
            colours: bxs.iter().map(|b| agent_colour(b.id, b.class)).collect(),
            views: (0..3).map(|v| View::new(v, cfg, &bxs)).collect(),
            bxs,
            height: cfg.height,
            sin_pitch,
            cos_pitch,
        }
    }

    /// One image row, in passes over the row: the ray directions, then the ground lookups,
    /// then boxes and colours, then haze. Each pass is a loop of independent pixels, so the
    /// divisions and lookups of neighbouring pixels overlap instead of waiting on one another.
    fn render_row(&self, row: usize, s: &mut Scratch, out: [&mut [f32]; 3]) {
        let (sp, cp, o) = (self.sin_pitch, self.cos_pitch, self.o);
        let v = row as f64 + 0.5 - 0.5 * self.height as f64;
        for view in &self.views {
            // Camera frame: x forward, y left, z up; pitch about y, then yaw about z. The
            // forward component is 1, so pitch leaves (px, pz) the same along a row.
            let dz = -v / view.focal;
            let (px, pz) = (cp - sp * dz, sp + cp * dz);
            let (sy, cy) = (view.sin_yaw, view.cos_yaw);
            for (d, &dy) in s.dirs[view.c0..].iter_mut().zip(&view.dy) {
                let d0 = [cy * px - sy * dy, sy * px + cy * dy, pz];
                let n = (d0[0] * d0[0] + d0[1] * d0[1] + d0[2] * d0[2]).sqrt();
                *d = [d0[0] / n, d0[1] / n, d0[2] / n];
            }
        }
        for (probe, d) in s.probes.iter_mut().zip(&s.dirs) {
            *probe = GroundProbe::new(&self.grid, &self.find, o, *d);
        }
        for view in &self.views {
            let cols = view.c0..view.c0 + view.dy.len();
            for (i, ((px, d), probe)) in s.shaded[cols.clone()]
                .iter_mut()
                .zip(&s.dirs[cols.clone()])
                .zip(&s.probes[cols])
                .enumerate()
            {
                let cands = &view.candidates[view.starts[i]..view.starts[i + 1]];
                *px = self.shade(*d, cands, probe);
            }
        }
        let [red, green, blue] = out;
        for (col, &(t, colour)) in s.shaded.iter().enumerate() {
            // Haze towards the horizon colour with distance.
            let fog = if t.is_finite() {
                (1.0 - (-t / 120.0).exp()) as f32
            } else {
                0.0
            };
            let mix = |ch: usize| colour[ch] * (1.0 - fog) + SKY_HORIZON[ch] * fog;
            (red[col], green[col], blue[col]) = (mix(0), mix(1), mix(2));
        }
    }

    /// Distance and colour of what the ray `d` meets first: a candidate box, the ground, or
    /// the sky (at infinity).
    #[inline]
    fn shade(&self, d: [f64; 3], cands: &[u32], probe: &GroundProbe) -> (f64, [f32; 3]) {
        let o = self.o;
        let mut best: Option<(f64, [f32; 3])> = None;
        if !cands.is_empty() {
            let slope = d[2] / (d[0] * d[0] + d[1] * d[1]).sqrt();
            for &k in cands {
                let k = k as usize;
                if self.bands[k].misses(o[2], slope) {
                    continue;
                }
                if let Some((t, axis)) = hit_box(&self.bxs[k], o, d) {
                    if best.is_none_or(|(bt, _)| t < bt) {
                        let shade = [0.8, 0.65, 1.0][axis];
                        let c = self.colours[k];
                        best = Some((t, [c[0] * shade, c[1] * shade, c[2] * shade]));
                    }
                }
            }
        }
        if let Some((t, colour)) = probe.resolve(&self.grid, o, d) {
            if best.is_none_or(|(bt, _)| t < bt) {
                best = Some((t, colour));
            }
        }
        best.unwrap_or((f64::INFINITY, sky(d[2])))
    }
}

const FAR_GROUND: [f32; 3] = [0.5, 0.52, 0.5];
/// A probe value: the point is outside the ground grid.
const OUTSIDE: u8 = u8::MAX;

fn ground_colour(class: u8, z: f64) -> [f32; 3] {
    match class {
        GROUND_OFFROAD if z > 0.14 => [0.55, 0.55, 0.5],
        GROUND_OFFROAD => [0.65, 0.65, 0.6],
        GROUND_MARKING | GROUND_CROSSWALK => [0.92, 0.92, 0.88],
        _ => [0.3, 0.3, 0.32],
    }
}

fn along(o: [f64; 3], d: [f64; 3], t: f64) -> [f64; 3] {
    [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]
}

/// A downward ray's two ground lookups, where it crosses the kerb-height plane and the road
/// plane, taken without branching on what they find.
#[derive(Debug, Clone, Copy, Default)]
struct GroundProbe {
    downward: bool,
    t_side: f64,
    t_road: f64,
    side: u8,
    road: u8,
}

impl GroundProbe {
    #[inline]
    fn new(g: &EgoGrid, find: &CellFinder, o: [f64; 3], d: [f64; 3]) -> GroundProbe {
        let downward = d[2] < -1e-6;
        if !downward {
            return GroundProbe::default();
        }
        let value = |p: [f64; 3]| find.cell(p[0], p[1]).map_or(OUTSIDE, |(r, c)| g.data[r * g.size + c]);
        let t_side = (KERB - o[2]) / d[2];
        let t_road = -o[2] / d[2];
        GroundProbe {
            downward: true,
            t_side,
            t_road,
            side: value(along(o, d, t_side)),
            road: value(along(o, d, t_road)),
        }
    }

    /// Distance and colour of the ground hit: the LiDAR's `hit_ground` (sidewalk at kerb
    /// height, road at 0, the kerb face between) with the colour lookup folded in. Beyond the
    /// grid the ground plane is drawn flat and grey. `None` for a ray that does not go down.
    fn resolve(&self, g: &EgoGrid, o: [f64; 3], d: [f64; 3]) -> Option<(f64, [f32; 3])> {
        if !self.downward {
            return None;
        }
        let far = Some((self.t_road, FAR_GROUND));
        match (self.side, self.road) {
            (OUTSIDE, _) => return far,
            (GROUND_OFFROAD, _) => {
                return Some((self.t_side, ground_colour(GROUND_OFFROAD, o[2] + self.t_side * d[2])))
            }
            (_, OUTSIDE) => return far,
            (_, class) if class != GROUND_OFFROAD => {
                return Some((self.t_road, ground_colour(class, o[2] + self.t_road * d[2])))
            }
            _ => {}
        }
        // Over the road at kerb height, off it at the ground: the ray meets the kerb face.
        let (mut lo, mut hi) = (self.t_side, self.t_road);
        for _ in 0..8 {
            let mid = 0.5 * (lo + hi);
            let p = along(o, d, mid);
            if g.at(p[0], p[1]) == GROUND_OFFROAD {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        let t = 0.5 * (lo + hi);
        let p = along(o, d, t);
        Some((t, ground_colour(g.at(p[0], p[1]), p[2])))
    }
}

fn sky(dz: f64) -> [f32; 3] {
    let u = (dz.max(0.0) * 3.0).min(1.0) as f32;
    [0, 1, 2].map(|k| SKY_HORIZON[k] * (1.0 - u) + SKY_TOP[k] * u)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The renderer as first written: every pixel from scratch, every box of the column tested.
    /// The fast path must draw exactly the same image.
    fn render_reference(scene: &Scene, cfg: &CameraRenderConfig) -> CameraImage {
        let (w, h) = (cfg.width, cfg.height);
        let size = (2.0 * cfg.ground_range / 0.1).round() as usize;
        let grid = ground_grid(&scene.map, &scene.ego.pose, size, 0.1);
        let bxs = crate::lidar::boxes(scene, cfg.mount, 200.0);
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
                        let (t, far) = match crate::lidar::hit_ground(&grid, o, d, 0.15) {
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

    fn scene_with_traffic(seed: u64) -> Scene {
        // Generated scenes, with enough agents in front that boxes fill part of the image.
        for s in seed.. {
            let scene = crate::generate(s);
            if scene.agents.len() >= 6 {
                return scene;
            }
        }
        unreachable!()
    }

    #[test]
    fn fast_path_matches_the_reference_pixel_for_pixel() {
        let configs = [
            CameraRenderConfig::default(),
            // Width not a multiple of three; other pitch, field of view, mount and range.
            CameraRenderConfig {
                width: 301,
                height: 77,
                fov_deg: 75.0,
                mount: [1.0, 0.3, 2.4],
                pitch_deg: 8.0,
                ground_range: 30.0,
            },
        ];
        for (k, cfg) in configs.iter().enumerate() {
            for seed in [11, 2024 + k as u64] {
                let scene = scene_with_traffic(seed);
                let fast = render(&scene, cfg);
                let slow = render_reference(&scene, cfg);
                // The boxes are in view, so their culling is exercised.
                let bare = render(
                    &Scene {
                        agents: vec![],
                        ..scene.clone()
                    },
                    cfg,
                );
                let boxed = fast.data.iter().zip(&bare.data).filter(|(a, b)| a != b).count();
                assert!(
                    boxed > 100,
                    "scene {} config {k}: only {boxed} values show agents",
                    scene.id
                );
                assert_eq!((fast.width, fast.height), (slow.width, slow.height));
                let differing = fast
                    .data
                    .iter()
                    .zip(&slow.data)
                    .filter(|(a, b)| a.to_bits() != b.to_bits())
                    .count();
                assert_eq!(differing, 0, "scene {} config {k}: {differing} values differ", scene.id);
            }
        }
    }

    #[test]
    fn same_scene_twice_gives_the_same_image() {
        let scene = scene_with_traffic(5);
        let cfg = CameraRenderConfig {
            width: 384,
            height: 96,
            ..Default::default()
        };
        let (a, b) = (render(&scene, &cfg), render(&scene.clone(), &cfg));
        assert!(a.data.iter().zip(&b.data).all(|(x, y)| x.to_bits() == y.to_bits()));
    }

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
