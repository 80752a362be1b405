//! Request bodies for a scene of the world, in each of the three input kinds.

use serde_json::{json, Value};
use tisa_core::kinematics::EgoState;
use tisa_core::{Pose2, Trajectory};
use tisa_scenes::Scene;
use tisa_server::json_fields::encode_f32;
use tisa_server::model::ModelFiles;
use tisa_server::response::PlanReply;
use tisa_server::scene::example_config;

/// The ego part of a request, from the scene's status.
pub fn ego(scene: &Scene) -> Value {
    let s = tisa_scenes::example::status(scene);
    json!({"velocity": s.velocity, "acceleration": s.acceleration, "command": s.command.name()})
}

/// The scene as a serving-time caller has it: no futures.
pub fn scene_request(scene: &Scene) -> Value {
    let mut s = scene.clone();
    s.ego.future.clear();
    for a in &mut s.agents {
        a.future.clear();
    }
    json!({ "scene": s })
}

/// The scene's LiDAR sweep (the training sensor model) as N×4 points.
pub fn sensors_request(scene: &Scene, model: &ModelFiles) -> Value {
    let cfg = example_config(model);
    let points = tisa_scenes::lidar::render(scene, &cfg.lidar);
    let flat: Vec<f32> = points.iter().flat_map(|p| [p.x, p.y, p.z, p.intensity]).collect();
    json!({"sensors": {"lidar": {"shape": [points.len(), 4], "points": encode_f32(&flat)}}, "ego": ego(scene)})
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

/// The reply's plan as the PDM scorer and the probes read it: the ego at t (speed
/// `initial_speed`), then the T poses at Δt, in the frame of t.
pub fn trajectory(reply: &PlanReply, initial_speed: f64) -> Trajectory {
    let dt = reply.horizon.dt;
    let mut plan = Trajectory::from_states(&EgoState::initial(initial_speed), &[], dt, Vec::new());
    for (k, (p, v)) in reply.plan.poses.iter().zip(&reply.plan.speeds).enumerate() {
        plan.timestamps.push((k + 1) as f64 * dt);
        plan.poses.push(Pose2::new(p[0], p[1], p[2]));
        plan.speeds.push(*v);
    }
    plan
}
