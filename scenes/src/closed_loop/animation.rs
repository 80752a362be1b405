//! An episode as an animated GIF, so that a person can watch why a planner failed: the BEV
//! around the ego (forward up, as the model sees it) at every other tick, with the road users,
//! the ego's executed path, the plan it is executing, and the expert's path in its log.
//!
//! Frames are drawn straight into a fixed palette of a few colours and encoded with the `gif`
//! crate: no per-frame colour quantisation, so colours are exact and encoding is quick.

use super::record::{Episode, EpisodeEnd, PlanRecord};
use crate::error::SceneError;
use crate::geometry::{box_corners, point_in_polygon, P2};
use crate::raster::{ground_grid, EgoGrid, GROUND_CROSSWALK, GROUND_MARKING, GROUND_ROAD};
use crate::scene::{AgentClass, Scene};
use std::path::Path;
use tisa_core::Pose2;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnimationConfig {
    /// Pixels of the square frame.
    pub size: usize,
    /// Metres from the ego to the frame's edge.
    pub range: f64,
    /// Ticks per frame (2: 0.2 s, played in real time).
    pub every: usize,
}

impl Default for AnimationConfig {
    fn default() -> Self {
        AnimationConfig {
            size: 256,
            range: 36.0,
            every: 2,
        }
    }
}

/// Palette indices.
const OFFROAD: u8 = 0;
const ROAD: u8 = 1;
const MARKING: u8 = 2;
const CROSSWALK: u8 = 3;
const VEHICLE: u8 = 4;
const PARKED: u8 = 5;
const PEDESTRIAN: u8 = 6;
const CYCLIST: u8 = 7;
const STATIC_OBJECT: u8 = 8;
const EGO: u8 = 9;
const EGO_PATH: u8 = 10;
const PLAN: u8 = 11;
const EXPERT: u8 = 12;
const BAR: u8 = 13;
const BAR_BACK: u8 = 14;
const COMPLETED: u8 = 15;

const PALETTE: [[u8; 3]; 16] = [
    [150, 165, 140], // off road
    [70, 70, 75],    // road
    [235, 235, 235], // painted lines
    [200, 200, 190], // zebra
    [60, 110, 230],  // vehicle
    [120, 120, 200], // parked
    [240, 150, 30],  // pedestrian
    [170, 60, 200],  // cyclist
    [250, 120, 0],   // static object
    [230, 40, 40],   // ego
    [255, 170, 170], // ego's executed path
    [0, 230, 230],   // the plan being executed
    [255, 225, 0],   // the expert's path
    [255, 255, 255], // time bar
    [0, 0, 0],       // time bar background
    [40, 200, 60],   // completed
];

/// The colour of the frame's border once the episode has ended.
fn end_colour(end: &EpisodeEnd) -> u8 {
    match end {
        EpisodeEnd::Completed | EpisodeEnd::RouteEnd { .. } => COMPLETED,
        EpisodeEnd::Collision { .. } => EGO,
        EpisodeEnd::OffRoad { .. } => STATIC_OBJECT,
        EpisodeEnd::Stalled { .. } => CYCLIST,
    }
}

/// One frame in palette indices, drawn in the ego's frame.
struct Canvas {
    grid: EgoGrid,
    ego: Pose2,
}

impl Canvas {
    fn new(scene: &Scene, ego: Pose2, cfg: &AnimationConfig) -> Canvas {
        let res = 2.0 * cfg.range / cfg.size as f64;
        let mut grid = ground_grid(&scene.map, &ego, cfg.size, res);
        for v in &mut grid.data {
            *v = match *v {
                GROUND_ROAD => ROAD,
                GROUND_MARKING => MARKING,
                GROUND_CROSSWALK => CROSSWALK,
                _ => OFFROAD,
            };
        }
        Canvas { grid, ego }
    }

    fn set(&mut self, x: f64, y: f64, c: u8) {
        if let Some((r, col)) = self.grid.cell(x, y) {
            self.grid.data[r * self.grid.size + col] = c;
        }
    }

    /// A dot of three pixels at a world position.
    fn dot(&mut self, world: &Pose2, c: u8) {
        let p = self.ego.relative(world);
        let res = self.grid.resolution;
        for (dx, dy) in [(0.0, 0.0), (res, 0.0), (0.0, res)] {
            self.set(p.x + dx, p.y + dy, c);
        }
    }

    /// A line through world positions.
    fn line(&mut self, pts: &[Pose2], c: u8) {
        let step = 0.5 * self.grid.resolution;
        for w in pts.windows(2) {
            let (a, b) = (self.ego.relative(&w[0]), self.ego.relative(&w[1]));
            let n = ((b.x - a.x).hypot(b.y - a.y) / step).ceil().max(1.0) as usize;
            for i in 0..=n {
                let u = i as f64 / n as f64;
                self.set(a.x + u * (b.x - a.x), a.y + u * (b.y - a.y), c);
            }
        }
    }

    /// A filled box (world-frame centre pose).
    fn fill_box(&mut self, center: &Pose2, length: f64, width: f64, c: u8) {
        let quad = box_corners(&self.ego.relative(center), length, width);
        let (res, size) = (self.grid.resolution, self.grid.size);
        let range = self.grid.range();
        let lo = |v: f64| ((range - v) / res).floor().clamp(0.0, size as f64) as usize;
        let hi = |v: f64| ((range - v) / res).ceil().clamp(0.0, size as f64) as usize;
        let (xs, ys): (Vec<f64>, Vec<f64>) = quad.iter().map(|p| (p[0], p[1])).unzip();
        let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        for r in lo(max(&xs))..hi(min(&xs)) {
            for col in lo(max(&ys))..hi(min(&ys)) {
                let p: P2 = [range - (r as f64 + 0.5) * res, range - (col as f64 + 0.5) * res];
                if point_in_polygon(p, &quad) {
                    self.grid.data[r * size + col] = c;
                }
            }
        }
    }

    /// The time bar along the top edge (`done` of 1), and a border once the episode ended.
    fn decorate(&mut self, done: f64, border: Option<u8>) {
        let size = self.grid.size;
        let filled = (done.clamp(0.0, 1.0) * size as f64).round() as usize;
        for r in 0..3 {
            for col in 0..size {
                self.grid.data[r * size + col] = if col < filled { BAR } else { BAR_BACK };
            }
        }
        if let Some(c) = border {
            for r in 3..size {
                for col in 0..size {
                    if r >= size - 4 || col < 4 || col >= size - 4 || r < 7 {
                        self.grid.data[r * size + col] = c;
                    }
                }
            }
        }
    }
}

/// The plan being executed at `tick`.
fn plan_at(plans: &[PlanRecord], tick: usize) -> Option<&PlanRecord> {
    plans.iter().rev().find(|p| p.tick <= tick)
}

fn colour(class: AgentClass, is_static: bool) -> u8 {
    match (class, is_static) {
        (AgentClass::StaticObject, _) => STATIC_OBJECT,
        (_, true) => PARKED,
        (AgentClass::Vehicle, _) => VEHICLE,
        (AgentClass::Pedestrian, _) => PEDESTRIAN,
        (AgentClass::Cyclist, _) => CYCLIST,
    }
}

/// The frame of `tick`.
fn frame(episode: &Episode, expert: &Episode, base: &Scene, tick: usize, cfg: &AnimationConfig) -> Vec<u8> {
    let me = episode.ego[tick];
    let mut canvas = Canvas::new(base, me.pose, cfg);
    for s in &expert.ego {
        canvas.dot(&s.pose, EXPERT);
    }
    for s in &episode.ego[..=tick] {
        canvas.dot(&s.pose, EGO_PATH);
    }
    for u in &episode.road_users {
        if let Some(s) = u.states.get(tick) {
            let b = &u.body;
            canvas.fill_box(&s.pose, b.length, b.width, colour(b.class, b.is_static));
        }
    }
    if let Some(p) = plan_at(&episode.plans, tick) {
        let mut pts = vec![episode.ego[p.tick].pose];
        pts.extend(p.poses.iter().copied());
        canvas.line(&pts, PLAN);
    }
    let v = base.ego.vehicle;
    canvas.fill_box(&v.center(&me.pose), v.length(), v.width, EGO);
    let last = episode.last_tick();
    let ended = (tick == last).then(|| end_colour(&episode.end));
    canvas.decorate(tick as f64 / last.max(1) as f64, ended);
    canvas.grid.data
}

fn gif_error(out: &Path, e: impl std::fmt::Display) -> SceneError {
    SceneError::io(out, std::io::Error::other(e.to_string()))
}

/// Writes `episode` (with the expert's log `expert`, on the map of `base`) to `out` as a GIF
/// that loops: a frame every `cfg.every` ticks, the last held for 2 s.
pub fn write_gif(
    episode: &Episode,
    expert: &Episode,
    base: &Scene,
    cfg: &AnimationConfig,
    out: &Path,
) -> Result<(), SceneError> {
    let side = u16::try_from(cfg.size)
        .ok()
        .filter(|s| *s >= 16)
        .ok_or_else(|| SceneError::Config(format!("an animation frame of {} px: 16 to 65535", cfg.size)))?;
    if cfg.every == 0 || cfg.range.is_nan() || cfg.range <= 0.0 {
        return Err(SceneError::Config("animation: every ≥ 1 tick and range > 0 m".into()));
    }
    let file = std::fs::File::create(out).map_err(|e| SceneError::io(out, e))?;
    let palette: Vec<u8> = PALETTE.iter().flatten().copied().collect();
    let mut enc =
        gif::Encoder::new(std::io::BufWriter::new(file), side, side, &palette).map_err(|e| gif_error(out, e))?;
    enc.set_repeat(gif::Repeat::Infinite).map_err(|e| gif_error(out, e))?;
    let last = episode.last_tick();
    let mut ticks: Vec<usize> = (0..=last).step_by(cfg.every).collect();
    if ticks.last() != Some(&last) {
        ticks.push(last);
    }
    for tick in ticks {
        let mut f = gif::Frame::from_indexed_pixels(side, side, frame(episode, expert, base, tick, cfg), None);
        // In hundredths of a second: real time, and a pause on the last frame.
        f.delay = if tick == last { 200 } else { (cfg.every * 10) as u16 };
        enc.write_frame(&f).map_err(|e| gif_error(out, e))?;
    }
    Ok(())
}
