//! A recorded LiDAR sweep (`sensors/lidar/<timestamp>.feather`: x, y, z as half floats in the
//! ego frame at the sweep's timestamp, intensity 0–255) → the points the server's `sensors`
//! input takes: z above the ground under the ego, intensity in [0, 1] as the sensor model has it.
//!
//! The AV2 ego frame sits at the rear axle, about a wheel radius above the road; the ground
//! height is estimated from the sweep itself (the median height of the returns 2.5–6 m from
//! the sensor, where nearly everything is road), so that slopes and loads need no constant.

use crate::error::{ImportError, Result};
use crate::table::Table;
use std::path::Path;
use tisa_core::{LidarPoint, StatusVector};
use tisa_server::http::json_fields::encode_points;

/// The ring whose returns estimate the ground height (m from the ego origin).
const GROUND_RING: (f32, f32) = (2.5, 6.0);
/// Returns the ring needs for a trustworthy median.
const GROUND_MIN_POINTS: usize = 50;

/// One raw return: x, y, z in the ego frame (m), intensity 0–255.
pub type RawPoint = [f32; 4];

/// The sweep's returns as stored.
pub fn read_raw(path: &Path) -> Result<Vec<RawPoint>> {
    let t = Table::read_feather(path)?;
    let (x, y, z, i) = (t.f64s("x")?, t.f64s("y")?, t.f64s("z")?, t.f64s("intensity")?);
    Ok((0..t.len())
        .map(|k| [x[k] as f32, y[k] as f32, z[k] as f32, i[k] as f32])
        .collect())
}

/// The height of the ground below the ego origin, in the sweep's frame.
pub fn ground_height(points: &[RawPoint]) -> Option<f32> {
    let mut z: Vec<f32> = points
        .iter()
        .filter(|p| {
            let r = p[0].hypot(p[1]);
            r > GROUND_RING.0 && r < GROUND_RING.1 && p[2].is_finite()
        })
        .map(|p| p[2])
        .collect();
    if z.len() < GROUND_MIN_POINTS {
        return None;
    }
    z.sort_by(f32::total_cmp);
    Some(z[z.len() / 2])
}

/// A sweep ready for the BEV builder.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// In the ego frame at the sweep's timestamp, z above the ground.
    pub points: Vec<LidarPoint>,
    /// The ground's height in the stored ego frame (m), subtracted from every z.
    pub ground_height: f32,
}

/// Reads a sweep file into [`Sweep`].
pub fn read_sweep(path: &Path) -> Result<Sweep> {
    let raw = read_raw(path)?;
    let ground = ground_height(&raw).ok_or_else(|| {
        ImportError::format(
            path,
            format!(
                "fewer than {GROUND_MIN_POINTS} returns {}–{} m from the sensor: cannot find the ground",
                GROUND_RING.0, GROUND_RING.1
            ),
        )
    })?;
    let points = raw
        .iter()
        .map(|p| LidarPoint {
            x: p[0],
            y: p[1],
            z: p[2] - ground,
            intensity: p[3] / 255.0,
        })
        .collect();
    Ok(Sweep {
        points,
        ground_height: ground,
    })
}

/// A ready `POST /v1/plan` body with the `sensors` input (points N × 4 f32, base64) and the
/// ego status.
pub fn sensors_request(points: &[LidarPoint], status: &StatusVector) -> serde_json::Value {
    serde_json::json!({
        "sensors": {"lidar": encode_points(points)},
        "ego": {"velocity": status.velocity, "acceleration": status.acceleration, "command": status.command.name()},
    })
}

/// `body` (a `sensors` request of the sweep at t) with the `past_lidar` a model with the
/// past-sweep channel requires. The samples carry one sweep per log, so the earlier sweep's
/// obstacle returns are rendered by the sensor model from the recorded boxes `age` seconds
/// before t (`tisa_scenes::lidar::render_past_obstacles`): the real sweep at t, a synthetic
/// past. A model without the channel gets `body` unchanged.
pub fn with_past_sweep(
    mut body: serde_json::Value,
    scene: &tisa_scenes::Scene,
    cfg: &tisa_scenes::example::ExampleConfig,
) -> serde_json::Value {
    if let Some(age) = cfg.bev.past_sweep {
        let past = tisa_scenes::lidar::render_past_obstacles(scene, &cfg.lidar, age);
        body["sensors"]["past_lidar"] = encode_points(&past);
    }
    body
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ground_is_the_median_of_the_near_ring() {
        let mut pts: Vec<RawPoint> = (0..100).map(|k| [3.0 + 0.02 * k as f32, 0.0, -0.33, 10.0]).collect();
        pts.extend((0..30).map(|k| [4.0, 0.1 * k as f32, 1.2, 10.0]));
        pts.push([20.0, 0.0, 5.0, 10.0]);
        assert_eq!(ground_height(&pts), Some(-0.33));
        assert_eq!(ground_height(&pts[..40]), None);
    }
}
