//! How far the sensor model is from a real sensor: the recorded sweep beside the sensor
//! model's sweep of the same imported scene, as BEV rasters (which cells each fills, per
//! channel, their IoU, point counts) and as the model's plans from each.

use image::{Rgb, RgbImage};
use tisa_core::bev::{build_bev, BevConfig, BevRaster, LidarPoint};

/// One raster channel compared.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelAgreement {
    pub name: &'static str,
    /// Cells with at least one point.
    pub real_cells: usize,
    pub synthetic_cells: usize,
    /// Occupied in both over occupied in either.
    pub iou: f64,
    /// Mean |real − synthetic| of the capped, normalised counts over all cells.
    pub mean_abs_difference: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RasterComparison {
    pub real_points: usize,
    pub synthetic_points: usize,
    /// Points that land in the raster (inside its square and height band).
    pub real_in_raster: usize,
    pub synthetic_in_raster: usize,
    pub channels: Vec<ChannelAgreement>,
}

const CHANNEL_NAMES: [&str; 3] = [
    "obstacles (above height_split)",
    "ground (at or below height_split)",
    "ground intensity",
];

/// Points the BEV builder keeps.
pub fn points_in_raster(points: &[LidarPoint], cfg: &BevConfig) -> usize {
    points
        .iter()
        .filter(|p| p.z <= cfg.max_height && p.z >= cfg.min_height && cfg.cell(p.x as f64, p.y as f64).is_some())
        .count()
}

/// Both rasters and their comparison.
pub fn compare(
    real: &[LidarPoint],
    synthetic: &[LidarPoint],
    cfg: &BevConfig,
) -> (RasterComparison, BevRaster, BevRaster) {
    let (a, b) = (build_bev(real, cfg), build_bev(synthetic, cfg));
    let plane = cfg.size * cfg.size;
    // The sweep at t only: a past-sweep channel (the last) is empty in both rasters here.
    let compared = a.channels - usize::from(cfg.past_sweep.is_some());
    let channels = (0..compared)
        .map(|c| {
            let (ra, rb) = (&a.data[c * plane..(c + 1) * plane], &b.data[c * plane..(c + 1) * plane]);
            let (mut both, mut either, mut na, mut nb, mut diff) = (0usize, 0usize, 0usize, 0usize, 0f64);
            for (x, y) in ra.iter().zip(rb) {
                let (oa, ob) = (*x > 0.0, *y > 0.0);
                na += oa as usize;
                nb += ob as usize;
                both += (oa && ob) as usize;
                either += (oa || ob) as usize;
                diff += (x - y).abs() as f64;
            }
            ChannelAgreement {
                name: CHANNEL_NAMES[c.min(2)],
                real_cells: na,
                synthetic_cells: nb,
                iou: if either == 0 { 1.0 } else { both as f64 / either as f64 },
                mean_abs_difference: diff / plane as f64,
            }
        })
        .collect();
    (
        RasterComparison {
            real_points: real.len(),
            synthetic_points: synthetic.len(),
            real_in_raster: points_in_raster(real, cfg),
            synthetic_in_raster: points_in_raster(synthetic, cfg),
            channels,
        },
        a,
        b,
    )
}

/// Mean and final distance between the positions of two plans of equal length (m).
pub fn plan_distance(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64) {
    let d: Vec<f64> = a.iter().zip(b).map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1])).collect();
    let mean = d.iter().sum::<f64>() / d.len().max(1) as f64;
    (mean, d.last().copied().unwrap_or(0.0))
}

fn raster_image(r: &BevRaster) -> RgbImage {
    RgbImage::from_fn(r.size as u32, r.size as u32, |x, y| {
        let (row, col) = (y as usize, x as usize);
        Rgb([
            (r.get(0, row, col) * 255.0) as u8,
            (r.get(1, row, col) * 200.0) as u8,
            0,
        ])
    })
}

/// Real | sensor model | where they differ, each `scale`× the raster: in the first two,
/// obstacle returns red and ground returns green (as `scenes show` draws the raster); in the
/// third, cells only the real sweep fills magenta, only the model cyan, both white.
pub fn picture(real: &BevRaster, synthetic: &BevRaster, scale: u32) -> RgbImage {
    let n = real.size as u32;
    let occupied = |r: &BevRaster, row: usize, col: usize| (0..r.channels.min(2)).any(|c| r.get(c, row, col) > 0.0);
    let overlap = RgbImage::from_fn(n, n, |x, y| {
        let (row, col) = (y as usize, x as usize);
        match (occupied(real, row, col), occupied(synthetic, row, col)) {
            (true, true) => Rgb([255, 255, 255]),
            (true, false) => Rgb([230, 40, 230]),
            (false, true) => Rgb([40, 220, 230]),
            (false, false) => Rgb([0, 0, 0]),
        }
    });
    let gap = 4;
    let side = n * scale;
    let mut img = RgbImage::from_pixel(3 * side + 2 * gap, side, Rgb([255, 255, 255]));
    for (i, part) in [raster_image(real), raster_image(synthetic), overlap]
        .iter()
        .enumerate()
    {
        let big = image::imageops::resize(part, side, side, image::imageops::FilterType::Nearest);
        image::imageops::overlay(&mut img, &big, (i as u32 * (side + gap)) as i64, 0);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f32, y: f32, z: f32) -> LidarPoint {
        LidarPoint {
            x,
            y,
            z,
            intensity: 0.0,
        }
    }

    #[test]
    fn identical_sweeps_agree_and_disjoint_ones_do_not() {
        let cfg = BevConfig {
            size: 8,
            resolution: 1.0,
            ..Default::default()
        };
        let a = vec![
            p(1.5, 1.5, 1.0),
            p(-2.5, 0.5, 0.0),
            p(100.0, 0.0, 0.0),
            p(0.5, 0.5, 9.0),
        ];
        let (same, _, _) = compare(&a, &a, &cfg);
        assert_eq!((same.real_points, same.real_in_raster), (4, 2));
        assert!(same
            .channels
            .iter()
            .all(|c| c.iou == 1.0 && c.mean_abs_difference == 0.0));
        let b = vec![p(-1.5, -1.5, 1.0), p(-2.5, 0.5, 0.0)];
        let (other, ra, rb) = compare(&a, &b, &cfg);
        assert_eq!(other.channels[0].iou, 0.0);
        assert_eq!(other.channels[1].iou, 1.0);
        assert_eq!(picture(&ra, &rb, 2).dimensions(), (3 * 16 + 8, 16));
        assert_eq!(
            plan_distance(&[[0.0, 0.0, 0.0], [3.0, 4.0, 0.0]], &[[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]),
            (2.5, 5.0)
        );
    }
}
