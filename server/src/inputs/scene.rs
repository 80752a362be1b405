//! The structured `scene` input: a tisa-scenes `Scene` (ego, agents as oriented boxes with
//! velocity, lanes as centreline polylines with widths and successors, drivable polygons),
//! rendered with the same sensor model as training: the LiDAR sweep of `tisa_scenes::lidar`
//! through `tisa_core`'s BEV builder, the camera of `tisa_scenes::camera`, the status of
//! `tisa_scenes::example::status`. These are the sensor parts of `build_example`, which
//! itself also needs the expert future for labels, a scene at serving time has none.

use super::error::InputError;
use super::status::status_tensor;
use tisa_core::status::StatusVector;
use tisa_runtime::{EncoderInput, ModelFiles, Tensor};
use tisa_scenes::example::ExampleConfig;
use tisa_scenes::{Scene, SceneError};

/// Parses and checks the scene; errors name the field under `scene`.
pub fn parse_scene(v: &serde_json::Value) -> Result<Scene, InputError> {
    let scene: Scene = serde_json::from_value(v.clone())
        .map_err(|e| InputError::invalid("scene", format!("is not a valid scene: {e}")))?;
    scene.validate().map_err(|e| match e {
        SceneError::Invalid { field, reason } => InputError::invalid(format!("scene.{field}"), reason),
        other => InputError::invalid("scene", other.to_string()),
    })?;
    Ok(scene)
}

/// The sensor configuration the model was trained with (no labels: a scene at serving time has
/// no future).
pub fn example_config(model: &ModelFiles) -> ExampleConfig {
    ExampleConfig {
        seg_target: false,
        ..ExampleConfig::for_model(&model.manifest.config)
    }
}

/// Renders the scene's sensors for the ego at t.
pub fn render(v: &serde_json::Value, model: &ModelFiles) -> Result<(EncoderInput, StatusVector), InputError> {
    let scene = parse_scene(v)?;
    let cfg = example_config(model);
    let bev = tisa_scenes::example::lidar_bev(&scene, &cfg);
    let lidar_bev = Tensor {
        shape: vec![1, bev.channels, bev.size, bev.size],
        data: bev.data,
    };
    let camera = cfg.camera.as_ref().map(|c| {
        let img = tisa_scenes::camera::render(&scene, c);
        Tensor {
            shape: vec![1, 3, img.height, img.width],
            data: img.data,
        }
    });
    let status = tisa_scenes::example::status(&scene);
    Ok((
        EncoderInput {
            lidar_bev,
            camera,
            status: status_tensor(&status),
        },
        status,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_scenes_name_the_field() {
        assert_eq!(
            parse_scene(&serde_json::json!({"agents": []})).unwrap_err().field(),
            Some("scene")
        );
        let e = parse_scene(
            &serde_json::json!({"ego": {}, "map": {"lanes": [{"id": 1, "centerline": [[0.0, 0.0]], "width": 3.5}]}}),
        )
        .unwrap_err();
        assert_eq!(e.field(), Some("scene.map.lanes[0].centerline"));
        assert!(parse_scene(&serde_json::json!({"ego": {"velocity": [5.0, 0.0]}})).is_ok());
    }
}
