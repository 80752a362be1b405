//! Deterministic inputs of the model's shapes for measurements.

use serde_json::{json, Value};
use tisa_core::status::{Command, StatusVector};
use tisa_runtime::{EncoderInput, InputShapes, ModelFiles, Tensor};
use tisa_server::http::json_fields::encode_f32;
use tisa_server::inputs::status::status_tensor;
use tisa_server::limits::RequestLimits;

/// A small linear congruential stream in [0, 1): the same numbers on every machine.
pub fn uniform(seed: u64, n: usize) -> Vec<f32> {
    let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        })
        .collect()
}

/// A sparse occupancy-like BEV (about 5 % of pixels set), a camera image where the model takes
/// one, and a status driving straight at 8 m/s.
pub fn encoder_input(model: &ModelFiles, seed: u64) -> (EncoderInput, StatusVector) {
    let shapes = InputShapes::of(&model.manifest.config);
    let n: usize = shapes.lidar_bev.iter().product();
    let bev: Vec<f32> = uniform(seed, n)
        .into_iter()
        .map(|u| if u < 0.05 { 1.0 } else { 0.0 })
        .collect();
    let mut shape = vec![1];
    shape.extend(&shapes.lidar_bev);
    let lidar_bev = Tensor { shape, data: bev };
    let camera = shapes.camera.as_ref().map(|c| {
        let mut shape = vec![1];
        shape.extend(c);
        Tensor {
            data: uniform(seed + 1, c.iter().product()),
            shape,
        }
    });
    let status = StatusVector {
        command: Command::Straight,
        velocity: [8.0, 0.0],
        acceleration: [0.0, 0.0],
    };
    (
        EncoderInput {
            lidar_bev,
            camera,
            status: status_tensor(&status),
        },
        status,
    )
}

/// The states of a straight constant-speed rollout, [batch, len, 4], as `decoder_full` takes them.
pub fn rollout_states(batch: usize, len: usize, speed: f32, dt: f32) -> Tensor {
    let mut data = Vec::with_capacity(batch * len * 4);
    for _ in 0..batch {
        for k in 0..len {
            data.extend([speed * dt * k as f32, 0.0, speed, 0.0]);
        }
    }
    Tensor {
        shape: vec![batch, len, 4],
        data,
    }
}

/// A `features` request body for a model with this manifest: the BEV of [`encoder_input`]'s kind
/// (and a camera tensor where the model takes one), driving straight at 8 m/s.
pub fn features_request(manifest: &tisa_core::Manifest, samples: usize, seed: u64) -> serde_json::Value {
    let cfg = &manifest.config;
    let lidar = vec![cfg.bev.channels(), cfg.bev.size, cfg.bev.size];
    let n: usize = lidar.iter().product();
    let bev: Vec<f32> = uniform(seed, n)
        .into_iter()
        .map(|u| if u < 0.05 { 1.0 } else { 0.0 })
        .collect();
    let mut features = serde_json::json!({"lidar_bev": {"shape": lidar, "data": encode_f32(&bev)}});
    if let Some(c) = &cfg.camera {
        let shape = vec![3, c.height, c.width];
        let data = uniform(seed + 1, shape.iter().product());
        features["camera"] = serde_json::json!({"shape": shape, "data": encode_f32(&data)});
    }
    let mut body = serde_json::json!({
        "features": features,
        "ego": {"velocity": [8.0, 0.0], "acceleration": [0.0, 0.0], "command": "straight"},
        "seed": seed,
    });
    if samples > 1 {
        body["samples"] = samples.into();
    }
    body
}

/// A `scene` request of the world's scene grown to the size limits: `max_agents` agents spread
/// around the ego, each with a full history, and lanes holding `max_vertices` centreline points.
pub fn largest_scene_request(limits: &RequestLimits) -> Value {
    let sc = tisa_scenes::forecast::present_only(&tisa_scenes::generate(3));
    let mut v = serde_json::to_value(&sc).expect("scene JSON");
    let agents: Vec<Value> = (0..limits.max_agents)
        .map(|i| {
            let (x, y) = ((i % 16) as f64 * 6.0 - 45.0, (i / 16) as f64 * 4.0 - 30.0);
            let history: Vec<Value> = (0..limits.max_track_states)
                .map(|k| json!({"pose": {"x": x - 0.1 * (limits.max_track_states - k) as f64, "y": y, "heading": 0.0}, "velocity": [1.0, 0.0]}))
                .collect();
            json!({"id": i, "length": 4.5, "width": 1.9, "state": {"pose": {"x": x, "y": y, "heading": 0.3}, "velocity": [1.0, 0.0]}, "history": history})
        })
        .collect();
    v["agents"] = json!(agents);
    let used: usize = v["map"]["drivable"]
        .as_array()
        .into_iter()
        .flatten()
        .chain(v["map"]["crosswalks"].as_array().into_iter().flatten())
        .chain(v["map"]["intersections"].as_array().into_iter().flatten())
        .map(|p| p.as_array().map_or(0, Vec::len))
        .sum();
    let lanes = v["map"]["lanes"].as_array().map_or(0, Vec::len);
    let per_lane = (limits.max_vertices - used) / lanes.max(1);
    if let Some(ls) = v["map"]["lanes"].as_array_mut() {
        for l in ls {
            let pts: Vec<[f64; 2]> = l["centerline"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|p| Some([p[0].as_f64()?, p[1].as_f64()?]))
                .collect();
            // The same polyline, resampled to `per_lane` points.
            let dense: Vec<[f64; 2]> = (0..per_lane)
                .map(|k| {
                    let t = k as f64 / (per_lane - 1) as f64 * (pts.len() - 1) as f64;
                    let (i, f) = ((t.floor() as usize).min(pts.len() - 2), t - t.floor());
                    [
                        pts[i][0] + f * (pts[i + 1][0] - pts[i][0]),
                        pts[i][1] + f * (pts[i + 1][1] - pts[i][1]),
                    ]
                })
                .collect();
            l["centerline"] = json!(dense);
        }
    }
    json!({ "scene": v })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_is_deterministic_and_in_range() {
        let a = uniform(3, 1000);
        assert_eq!(a, uniform(3, 1000));
        assert!(a.iter().all(|&u| (0.0..1.0).contains(&u)));
        assert_ne!(a, uniform(4, 1000));
        let s = rollout_states(2, 3, 10.0, 0.5);
        assert_eq!(s.shape, vec![2, 3, 4]);
        assert_eq!(&s.data[4..8], &[5.0, 0.0, 10.0, 0.0]);
    }
}
