//! Pictures of imported scenes with a plan: the scene's BEV as `scenes show` draws it (road,
//! lane lines, crossings, agents with their futures, the ego in red, the human's recorded
//! future in yellow), the model's plan over it in cyan, several scenes in one mosaic.

use image::{Rgb, RgbImage};
use tisa_scenes::raster::EgoGrid;
use tisa_scenes::Scene;

pub const PLAN_COLOUR: [u8; 3] = [0, 230, 255];

/// The scene, `size` pixels square over ±`range` m (forward up), with `plan` ([x, y, heading]
/// in the ego frame) drawn from the ego's rear axle.
pub fn plan_picture(scene: &Scene, plan: &[[f64; 3]], size: usize, range: f64) -> RgbImage {
    let mut img = tisa_scenes::picture::bev_picture(scene, size, range);
    let res = 2.0 * range / size as f64;
    let grid = EgoGrid::new(size, res);
    let mut last = [0.0, 0.0];
    for p in plan {
        let steps = ((p[0] - last[0]).hypot(p[1] - last[1]) / (0.5 * res)).ceil().max(1.0) as usize;
        for s in 0..=steps {
            let u = s as f64 / steps as f64;
            let (x, y) = (last[0] + u * (p[0] - last[0]), last[1] + u * (p[1] - last[1]));
            for (dx, dy) in [(0.0, 0.0), (res, 0.0), (0.0, res), (res, res)] {
                if let Some((r, c)) = grid.cell(x + dx, y + dy) {
                    img.put_pixel(c as u32, r as u32, Rgb(PLAN_COLOUR));
                }
            }
        }
        last = [p[0], p[1]];
    }
    img
}

/// The images in rows of `columns`, 4 white pixels apart (all as large as the first).
pub fn mosaic(images: &[RgbImage], columns: usize) -> RgbImage {
    let Some(first) = images.first() else {
        return RgbImage::new(0, 0);
    };
    let (w, h, gap) = (first.width(), first.height(), 4);
    let cols = columns.clamp(1, images.len()) as u32;
    let rows = images.len().div_ceil(cols as usize) as u32;
    let mut out = RgbImage::from_pixel(
        cols * w + (cols - 1) * gap,
        rows * h + (rows - 1) * gap,
        Rgb([255, 255, 255]),
    );
    for (i, im) in images.iter().enumerate() {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        image::imageops::overlay(&mut out, im, (c * (w + gap)) as i64, (r * (h + gap)) as i64);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_is_drawn_ahead_of_the_ego() {
        let scene = Scene::default();
        let img = plan_picture(&scene, &[[10.0, 0.0, 0.0], [20.0, 5.0, 0.5]], 100, 25.0);
        // 20 m ahead and 5 m left: row (25 − 20) / 0.5 = 10, column (25 − 5) / 0.5 = 40.
        assert_eq!(img.get_pixel(40, 10).0, PLAN_COLOUR);
        assert_ne!(img.get_pixel(90, 10).0, PLAN_COLOUR);
        let m = mosaic(&[img.clone(), img.clone(), img], 2);
        assert_eq!(m.dimensions(), (204, 204));
    }
}
