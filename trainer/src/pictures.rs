//! `scenes show`-style pictures of a plan against the GT: the scene's BEV map (lanes, agents,
//! ego history, GT future in yellow) with the model's plan drawn over it in cyan, and optionally
//! the sampled candidates beneath it, coloured from red (PDMS 0) to green (PDMS 1).

use image::{Rgb, RgbImage};
use tisa_core::{BevConfig, Trajectory};
use tisa_runtime::Candidate;
use tisa_scenes::picture::bev_picture;
use tisa_scenes::Scene;

pub const PLAN_COLOUR: [u8; 3] = [0, 230, 255];

/// The scene picture, `size` pixels square over ±`range` m, with `plan` (steps of `dt`) on it.
pub fn plan_picture(scene: &Scene, plan: &Candidate, dt: f64, size: usize, range: f64) -> RgbImage {
    candidates_picture(scene, &[], plan, dt, size, range)
}

/// Red → yellow → green for a PDMS in [0, 1].
fn score_colour(pdms: f64) -> [u8; 3] {
    let s = pdms.clamp(0.0, 1.0);
    let r = if s < 0.5 { 230.0 } else { 230.0 * (1.0 - s) * 2.0 };
    let g = if s < 0.5 { 230.0 * s * 2.0 } else { 210.0 };
    [r as u8, g as u8, 40]
}

/// The scene picture with `trajectories` (from t, in the frame of t) drawn over it, each in its
/// colour and thickness (pixels either side), in order.
pub fn trajectories_picture(
    scene: &Scene,
    trajectories: &[(&Trajectory, [u8; 3], i64)],
    size: usize,
    range: f64,
) -> RgbImage {
    let mut img = bev_picture(scene, size, range);
    let grid = BevConfig {
        size,
        resolution: 2.0 * range / size as f64,
        ..BevConfig::default()
    };
    for (t, colour, radius) in trajectories {
        draw_trajectory(&mut img, &grid, t, *colour, *radius);
    }
    img
}

/// `t` at 0.1 s as a line of `radius` pixels either side.
fn draw_trajectory(img: &mut RgbImage, grid: &BevConfig, t: &Trajectory, colour: [u8; 3], radius: i64) {
    for pose in &t.resample(0.1).poses {
        for dx in -radius..=radius {
            for dy in -radius..=radius {
                let (px, py) = (
                    pose.x + dx as f64 * grid.resolution,
                    pose.y + dy as f64 * grid.resolution,
                );
                if let Some((r, c)) = grid.cell(px, py) {
                    img.put_pixel(c as u32, r as u32, Rgb(colour));
                }
            }
        }
    }
}

/// `plan_picture` with `candidates` (plan, PDMS) drawn thin beneath the thick `plan`.
pub fn candidates_picture(
    scene: &Scene,
    candidates: &[(Candidate, f64)],
    plan: &Candidate,
    dt: f64,
    size: usize,
    range: f64,
) -> RgbImage {
    let mut img = bev_picture(scene, size, range);
    let grid = BevConfig {
        size,
        resolution: 2.0 * range / size as f64,
        ..BevConfig::default()
    };
    let mut draw = |p: &Candidate, colour: [u8; 3], radius: i64| {
        draw_trajectory(&mut img, &grid, &p.trajectory(dt), colour, radius)
    };
    // Worst first, so that the good candidates are on top.
    let mut order: Vec<&(Candidate, f64)> = candidates.iter().collect();
    order.sort_by(|a, b| a.1.total_cmp(&b.1));
    for (p, pdms) in order {
        draw(p, score_colour(*pdms), 0);
    }
    draw(plan, PLAN_COLOUR, 1);
    img
}
