//! A validated request → the encoder's inputs for one scene (batch 1) and the ego status.

use crate::error::ApiError;
use crate::model::ModelFiles;
use crate::request::{Input, InputShapes, PlanRequest};
use crate::runtime::EncoderInput;
use crate::sensors::{camera_tensor, lidar_tensor};
use crate::tensor::Tensor;
use tisa_core::status::StatusVector;

/// The input shapes of the model, without the batch axis: from the manifest's encoder specs,
/// else from the config.
pub fn input_shapes(model: &ModelFiles) -> InputShapes {
    let cfg = &model.manifest.config;
    let lidar_bev = model
        .encoder_input_shape(crate::model::LIDAR_BEV)
        .unwrap_or_else(|| vec![cfg.bev.channels(), cfg.bev.size, cfg.bev.size]);
    let camera = cfg.camera.as_ref().map(|c| {
        model
            .encoder_input_shape(crate::model::CAMERA)
            .unwrap_or_else(|| vec![3, c.height, c.width])
    });
    InputShapes {
        lidar_bev,
        camera,
        past_sweep: cfg.bev.past_sweep,
    }
}

/// Status [1, 8] as the encoder takes it (the graph applies `status_scale` itself).
pub fn status_tensor(status: &StatusVector) -> Tensor {
    Tensor {
        shape: vec![1, tisa_core::STATUS_DIM],
        data: status.to_array().to_vec(),
    }
}

/// Renders a structured scene into the encoder's inputs and the ego status.
pub type SceneRenderer = dyn Fn(&serde_json::Value, &ModelFiles) -> Result<(EncoderInput, StatusVector), ApiError>;

/// Builds the encoder's inputs. `render_scene` turns a structured scene into inputs and status.
pub fn encoder_input(
    req: &PlanRequest,
    model: &ModelFiles,
    shapes: &InputShapes,
    render_scene: &SceneRenderer,
) -> Result<(EncoderInput, StatusVector), ApiError> {
    let ego = || req.ego.ok_or_else(|| ApiError::invalid("ego", "required"));
    match &req.input {
        Input::Features { lidar_bev, camera } => {
            let status = ego()?;
            Ok((
                EncoderInput {
                    lidar_bev: lidar_bev.clone(),
                    camera: camera.clone(),
                    status: status_tensor(&status),
                },
                status,
            ))
        }
        Input::Sensors { points, past, camera } => {
            let status = ego()?;
            let lidar_bev = lidar_tensor(points, past, &model.manifest.config.bev);
            if lidar_bev.shape[1..] != shapes.lidar_bev[..] {
                return Err(ApiError::internal(format!(
                    "the BEV builder gives {:?} but the encoder takes {:?}",
                    &lidar_bev.shape[1..],
                    shapes.lidar_bev
                )));
            }
            let camera = match (camera, &shapes.camera) {
                (Some(bytes), Some(s)) if s.len() == 3 => Some(camera_tensor(bytes, s[2], s[1], "sensors.camera")?),
                _ => None,
            };
            Ok((
                EncoderInput {
                    lidar_bev,
                    camera,
                    status: status_tensor(&status),
                },
                status,
            ))
        }
        Input::Scene(v) => render_scene(v, model),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::status::Command;

    #[test]
    fn status_layout() {
        let s = StatusVector {
            command: Command::Right,
            velocity: [3.0, 0.0],
            acceleration: [0.5, 0.0],
        };
        let t = status_tensor(&s);
        assert_eq!(t.shape, vec![1, 8]);
        assert_eq!(t.data, vec![0.0, 0.0, 1.0, 0.0, 3.0, 0.0, 0.5, 0.0]);
    }
}
