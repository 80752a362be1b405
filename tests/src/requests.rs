//! Request bodies for a scene of the world, in each of the three input kinds.

use serde_json::{json, Value};
use tisa_runtime::ModelFiles;
use tisa_scenes::Scene;
use tisa_server::http::json_fields::{encode_f32, encode_points};
use tisa_server::inputs::scene::example_config;

/// The ego part of a request, from the scene's status.
pub fn ego(scene: &Scene) -> Value {
    let s = tisa_scenes::example::status(scene);
    json!({"velocity": s.velocity, "acceleration": s.acceleration, "command": s.command.name()})
}

/// The scene as a serving-time caller has it: no futures.
pub fn scene_request(scene: &Scene) -> Value {
    json!({ "scene": tisa_scenes::forecast::present_only(scene) })
}

/// The scene's LiDAR sweep (the training sensor model) as N×4 points, and for a model with the
/// past-sweep channel the earlier sweep's obstacle returns in the ego frame at t.
pub fn sensors_request(scene: &Scene, model: &ModelFiles) -> Value {
    let cfg = example_config(model);
    let points = tisa_scenes::lidar::render(scene, &cfg.lidar);
    let mut sensors = json!({"lidar": encode_points(&points)});
    if let Some(age) = cfg.bev.past_sweep {
        let past = tisa_scenes::lidar::render_past_obstacles(scene, &cfg.lidar, age);
        sensors["past_lidar"] = encode_points(&past);
    }
    json!({"sensors": sensors, "ego": ego(scene)})
}

/// The scene's BEV raster as a ready `features` tensor.
pub fn features_request(scene: &Scene, model: &ModelFiles) -> Value {
    let cfg = example_config(model);
    let bev = tisa_scenes::example::lidar_bev(scene, &cfg);
    json!({"features": {"lidar_bev": {"shape": [bev.channels, bev.size, bev.size], "data": encode_f32(&bev.data)}}, "ego": ego(scene)})
}

/// `body` with `key` set to `value` (top level).
pub fn with(mut body: Value, key: &str, value: Value) -> Value {
    body[key] = value;
    body
}
