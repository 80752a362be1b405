//! The LiDAR BEV feature builder: points in the ego frame → a [channels, H, W] raster.
//!
//! Layout: row 0 is the far front (x = center_ahead + range), rows go backwards; column 0 is the
//! far left (y = +range), columns go right. So the raster looks like a map with the ego's forward
//! up.
//! Channel 0 counts points above `height_split` (obstacles), channel 1 points at or below it
//! (ground returns); with `intensity_channel`, channel 2 holds the mean intensity of the ground
//! returns (lane markings are bright); with `past_sweep`, the last channel counts the obstacle
//! points of a sweep that many seconds before t, moved into the ego frame at t (so a standing
//! car is where it is now, and a moving one is behind its present returns: the raster shows
//! motion). Counts are capped at `max_points_per_pixel` and divided by it.

use serde::{Deserialize, Serialize};
use std::ops::RangeInclusive;

/// Every value of the raster: capped counts divided by the cap, and the mean of intensities
/// that the sensor model and the importers give in [0, 1].
pub const VALUE_RANGE: RangeInclusive<f32> = 0.0..=1.0;

/// One LiDAR return in the ego frame; `z` is height above the ground plane at the ego.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct LidarPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub intensity: f32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BevConfig {
    /// Pixels per side (the raster is square, its centre `center_ahead` in front of the ego
    /// rear axle).
    pub size: usize,
    /// Metres per pixel.
    pub resolution: f64,
    /// Points at or below this height are ground returns.
    pub height_split: f32,
    /// Points above this height (or below `min_height`) are dropped.
    pub max_height: f32,
    pub min_height: f32,
    /// Per-pixel cap of the point counts.
    pub max_points_per_pixel: u32,
    pub intensity_channel: bool,
    /// The age (s) of the earlier sweep whose obstacle returns make the last channel; `None`:
    /// one sweep only. Absent from manifests written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub past_sweep: Option<f64>,
    /// How far (m) the raster's centre lies ahead of the ego rear axle: 0 centres it on the
    /// ego; 16 on a 64 m raster sees 48 m ahead and 16 m behind, what a stop from 15 m/s needs
    /// (an ego-centred 64 m raster ends 32 m ahead). Absent from manifests written before it
    /// existed, and left out of those where it is 0, so that their bytes stay the same.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub center_ahead: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for BevConfig {
    fn default() -> Self {
        Self {
            size: 256,
            resolution: 0.25,
            height_split: 0.2,
            max_height: 3.5,
            min_height: -1.0,
            max_points_per_pixel: 5,
            intensity_channel: false,
            past_sweep: None,
            center_ahead: 0.0,
        }
    }
}

impl BevConfig {
    pub fn channels(&self) -> usize {
        2 + usize::from(self.intensity_channel) + usize::from(self.past_sweep.is_some())
    }

    /// Half the side length, in metres.
    pub fn range(&self) -> f64 {
        self.size as f64 * self.resolution / 2.0
    }

    /// The (row, column) of an ego-frame position, or `None` outside the raster.
    pub fn cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        grid_cell(self.size, self.resolution, x - self.center_ahead, y)
    }

    /// The ego-frame position of a cell's centre.
    pub fn cell_center(&self, row: usize, col: usize) -> (f64, f64) {
        let r = self.range();
        (
            self.center_ahead + r - (row as f64 + 0.5) * self.resolution,
            r - (col as f64 + 0.5) * self.resolution,
        )
    }

    /// Whether an ego-frame position is within the raster's square (edges included).
    pub fn covers(&self, x: f64, y: f64) -> bool {
        let r = self.range();
        (x - self.center_ahead).abs() <= r && y.abs() <= r
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.size == 0 || self.resolution.is_nan() || self.resolution <= 0.0 || self.max_points_per_pixel == 0 {
            return Err("BEV size, resolution and max_points_per_pixel must be positive".into());
        }
        if !(self.min_height < self.height_split && self.height_split < self.max_height) {
            return Err("BEV heights must satisfy min_height < height_split < max_height".into());
        }
        if self.past_sweep.is_some_and(|dt| !(dt > 0.0 && dt <= 2.0)) {
            return Err("BEV past_sweep must be in (0, 2] seconds".into());
        }
        if !(self.center_ahead.is_finite() && self.center_ahead.abs() < self.range()) {
            return Err(format!(
                "BEV center_ahead must be finite and within the raster's half side ({} m), so that the ego is on it; got {}",
                self.range(),
                self.center_ahead
            ));
        }
        Ok(())
    }
}

/// The (row, column) of an ego-frame position on a square ego-centred grid of `size` cells of
/// `resolution` metres, in this module's layout (row 0 = far front, column 0 = far left), or
/// `None` outside. Every raster aligned with the BEV (e.g. the map-segmentation target) uses it.
pub fn grid_cell(size: usize, resolution: f64, x: f64, y: f64) -> Option<(usize, usize)> {
    let r = size as f64 * resolution / 2.0;
    let row = ((r - x) / resolution).floor();
    let col = ((r - y) / resolution).floor();
    let n = size as f64;
    (row >= 0.0 && row < n && col >= 0.0 && col < n).then_some((row as usize, col as usize))
}

/// A BEV raster, [channels, size, size] row-major f32.
#[derive(Debug, Clone, PartialEq)]
pub struct BevRaster {
    pub channels: usize,
    pub size: usize,
    pub data: Vec<f32>,
}

impl BevRaster {
    pub fn get(&self, channel: usize, row: usize, col: usize) -> f32 {
        self.data[(channel * self.size + row) * self.size + col]
    }

    pub fn shape(&self) -> [usize; 3] {
        [self.channels, self.size, self.size]
    }
}

/// The (row, column) of a point the raster counts, and whether it is a ground return.
fn bin(p: &LidarPoint, cfg: &BevConfig) -> Option<(usize, usize, bool)> {
    if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) || p.z > cfg.max_height || p.z < cfg.min_height {
        return None;
    }
    let (row, col) = cfg.cell(p.x as f64, p.y as f64)?;
    Some((row, col, p.z <= cfg.height_split))
}

/// Builds the raster from the points of the sweep at t and, for a config with `past_sweep`,
/// of the earlier one (`past`, already in the ego frame at t). Non-finite points are dropped.
pub fn build_bev_with_past(points: &[LidarPoint], past: &[LidarPoint], cfg: &BevConfig) -> BevRaster {
    let mut bev = build_bev(points, cfg);
    if cfg.past_sweep.is_some() {
        let n = cfg.size;
        let mut counts = vec![0u32; n * n];
        for (row, col, ground) in past.iter().filter_map(|p| bin(p, cfg)) {
            if !ground {
                counts[row * n + col] += 1;
            }
        }
        let cap = cfg.max_points_per_pixel;
        let start = (cfg.channels() - 1) * n * n;
        for (v, c) in bev.data[start..].iter_mut().zip(counts) {
            *v = c.min(cap) as f32 / cap as f32;
        }
    }
    bev
}

/// Builds the raster from points in the ego frame (with `past_sweep`, its last channel is
/// empty: see [`build_bev_with_past`]). Non-finite points are dropped.
pub fn build_bev(points: &[LidarPoint], cfg: &BevConfig) -> BevRaster {
    let n = cfg.size;
    let plane = n * n;
    let mut counts = vec![0u32; 2 * plane];
    let mut intensity_sum = vec![0f32; if cfg.intensity_channel { plane } else { 0 }];
    for p in points {
        let Some((row, col, ground)) = bin(p, cfg) else {
            continue;
        };
        let idx = if ground { plane } else { 0 } + row * n + col;
        counts[idx] += 1;
        if ground && cfg.intensity_channel && p.intensity.is_finite() {
            intensity_sum[row * n + col] += p.intensity;
        }
    }
    let cap = cfg.max_points_per_pixel;
    let mut data = Vec::with_capacity(cfg.channels() * plane);
    data.extend(counts.iter().map(|&c| c.min(cap) as f32 / cap as f32));
    if cfg.intensity_channel {
        data.extend((0..plane).map(|i| {
            let c = counts[plane + i];
            if c == 0 {
                0.0
            } else {
                intensity_sum[i] / c as f32
            }
        }));
    }
    data.resize(cfg.channels() * plane, 0.0);
    BevRaster {
        channels: cfg.channels(),
        size: n,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pt(x: f32, y: f32, z: f32) -> LidarPoint {
        LidarPoint {
            x,
            y,
            z,
            intensity: 0.5,
        }
    }

    #[test]
    fn hand_placed_points_land_in_expected_cells() {
        let cfg = BevConfig {
            size: 8,
            resolution: 1.0,
            ..Default::default()
        };
        // Range ±4 m. x = 3.5 (front) → row 0; y = 3.5 (left) → col 0.
        let bev = build_bev(&[pt(3.5, 3.5, 1.0), pt(-3.5, -3.5, 0.0), pt(0.5, -0.5, 0.1)], &cfg);
        assert_eq!(bev.shape(), [2, 8, 8]);
        assert_eq!(bev.get(0, 0, 0), 0.2);
        assert_eq!(bev.get(1, 7, 7), 0.2);
        assert_eq!(bev.get(1, 3, 4), 0.2);
        assert_eq!(bev.data.iter().filter(|&&v| v > 0.0).count(), 3);
        assert_eq!(cfg.cell(0.5, -0.5), Some((3, 4)));
        let (cx, cy) = cfg.cell_center(3, 4);
        assert_eq!((cx, cy), (0.5, -0.5));
    }

    #[test]
    fn a_raster_centred_ahead_sees_further_forward_and_less_behind() {
        let cfg = BevConfig {
            size: 8,
            resolution: 1.0,
            center_ahead: 2.0,
            ..Default::default()
        };
        // The square spans x in [-2, 6): 5.5 m ahead is the first row, 2.5 m behind is outside.
        assert_eq!(cfg.cell(5.5, 3.5), Some((0, 0)));
        assert_eq!(cfg.cell(-2.5, 0.0), None);
        assert_eq!(cfg.cell(-1.5, -3.5), Some((7, 7)));
        assert_eq!(cfg.cell_center(0, 0), (5.5, 3.5));
        for row in 0..8 {
            let (x, y) = cfg.cell_center(row, 5);
            assert_eq!(cfg.cell(x, y), Some((row, 5)));
            assert!(cfg.covers(x, y));
        }
        assert!(cfg.covers(6.0, 0.0) && !cfg.covers(6.1, 0.0) && !cfg.covers(-2.1, 0.0));
        let bev = build_bev(&[pt(5.5, 3.5, 1.0), pt(-2.5, 0.0, 1.0)], &cfg);
        assert_eq!(bev.get(0, 0, 0), 0.2);
        assert_eq!(bev.data.iter().filter(|&&v| v > 0.0).count(), 1);
        assert!(cfg.validate().is_ok());
        for bad in [4.0, -4.5, f64::NAN] {
            let err = BevConfig {
                center_ahead: bad,
                ..cfg.clone()
            }
            .validate()
            .unwrap_err();
            assert!(err.contains("center_ahead"), "{err}");
        }
    }

    #[test]
    fn an_ego_centred_config_writes_no_center_ahead_and_reads_old_manifests() {
        let json = serde_json::to_string(&BevConfig::default()).unwrap();
        assert!(!json.contains("center_ahead"), "{json}");
        let back: BevConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back.center_ahead, 0.0);
        let ahead = BevConfig {
            center_ahead: 16.0,
            ..Default::default()
        };
        let json = serde_json::to_string(&ahead).unwrap();
        assert_eq!(serde_json::from_str::<BevConfig>(&json).unwrap(), ahead);
    }

    #[test]
    fn out_of_range_and_above_the_cut_are_dropped() {
        let cfg = BevConfig {
            size: 8,
            resolution: 1.0,
            ..Default::default()
        };
        let bev = build_bev(
            &[
                pt(4.5, 0.0, 0.5),
                pt(0.0, -4.01, 0.5),
                pt(0.0, 0.0, 3.6),
                pt(0.0, 0.0, -1.5),
                pt(f32::NAN, 0.0, 0.0),
            ],
            &cfg,
        );
        assert!(bev.data.iter().all(|&v| v == 0.0));
    }

    #[test]
    fn the_past_sweep_is_the_last_channel_and_counts_obstacles_only() {
        let cfg = BevConfig {
            size: 4,
            resolution: 1.0,
            intensity_channel: true,
            past_sweep: Some(0.5),
            ..Default::default()
        };
        assert_eq!(cfg.channels(), 4);
        let now = [pt(0.5, 0.5, 1.0)];
        let past = [pt(1.5, 0.5, 1.0), pt(1.5, 0.5, 0.0)];
        let bev = build_bev_with_past(&now, &past, &cfg);
        assert_eq!(bev.shape(), [4, 4, 4]);
        assert_eq!(bev.get(0, 1, 1), 0.2);
        assert_eq!(bev.get(3, 0, 1), 0.2, "the past obstacle return");
        assert_eq!(
            bev.data[3 * 16..].iter().filter(|&&v| v > 0.0).count(),
            1,
            "no ground in it"
        );
        assert!(build_bev(&now, &cfg).data[3 * 16..].iter().all(|&v| v == 0.0));
        assert!(BevConfig {
            past_sweep: Some(0.0),
            ..cfg.clone()
        }
        .validate()
        .is_err());
        // Configs written before the field read as one sweep and write back without it.
        let old = serde_json::to_string(&BevConfig::default()).unwrap();
        assert!(!old.contains("past_sweep"));
        assert_eq!(serde_json::from_str::<BevConfig>(&old).unwrap().past_sweep, None);
    }

    #[test]
    fn the_cap_holds() {
        let cfg = BevConfig {
            size: 4,
            resolution: 1.0,
            max_points_per_pixel: 3,
            intensity_channel: true,
            ..Default::default()
        };
        let pts: Vec<_> = (0..10).map(|_| pt(0.5, 0.5, 0.0)).collect();
        let bev = build_bev(&pts, &cfg);
        assert_eq!(bev.channels, 3);
        assert_eq!(bev.get(1, 1, 1), 1.0);
        assert_eq!(bev.get(2, 1, 1), 0.5);
        assert!(bev.data.iter().all(|&v| v <= 1.0));
    }
}
