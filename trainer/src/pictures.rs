//! `scenes show`-style pictures of a plan against the GT: the scene's BEV map (lanes, agents,
//! ego history, GT future in yellow) with the model's plan drawn over it in cyan.

use crate::infer::Plan;
use image::{Rgb, RgbImage};
use tisa_core::BevConfig;
use tisa_scenes::picture::bev_picture;
use tisa_scenes::Scene;

pub const PLAN_COLOUR: [u8; 3] = [0, 230, 255];

/// The scene picture, `size` pixels square over ±`range` m, with `plan` (steps of `dt`) on it.
pub fn plan_picture(scene: &Scene, plan: &Plan, dt: f64, size: usize, range: f64) -> RgbImage {
    let mut img = bev_picture(scene, size, range);
    let grid = BevConfig {
        size,
        resolution: 2.0 * range / size as f64,
        ..BevConfig::default()
    };
    let mut dot = |x: f64, y: f64| {
        for dx in -1i64..=1 {
            for dy in -1i64..=1 {
                let (px, py) = (x + dx as f64 * grid.resolution, y + dy as f64 * grid.resolution);
                if let Some((r, c)) = grid.cell(px, py) {
                    img.put_pixel(c as u32, r as u32, Rgb(PLAN_COLOUR));
                }
            }
        }
    };
    // The plan at 0.1 s, so that it reads as a line.
    let traj = plan.trajectory(dt).resample(0.1);
    for p in &traj.poses {
        dot(p.x, p.y);
    }
    img
}
