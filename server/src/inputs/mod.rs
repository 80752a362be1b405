//! A request's input → the encoder's inputs for one scene (batch 1) and the ego status: ready
//! tensors (`features`), raw sensors (`sensors`: LiDAR points, a camera image) or a structured
//! scene rendered with the training sensor model (`scene`).

pub mod error;
pub mod scene;
pub mod sensors;
pub mod status;

pub use error::InputError;

use status::status_tensor;
use tisa_core::bev::LidarPoint;
use tisa_core::status::StatusVector;
use tisa_runtime::{EncoderInput, InputShapes, ModelFiles, Tensor};
use tisa_scenes::Scene;

/// Where the encoder's inputs come from.
#[derive(Debug, Clone)]
pub enum Input {
    /// Ready tensors, each [1, …] as the encoder takes them.
    Features { lidar_bev: Tensor, camera: Option<Tensor> },
    /// LiDAR points in the ego frame, the earlier sweep's (already moved into the ego frame at
    /// t; empty for a model without the past channel) and an encoded (PNG/JPEG) camera image.
    Sensors {
        points: Vec<LidarPoint>,
        past: Vec<LidarPoint>,
        camera: Option<Vec<u8>>,
    },
    /// A structured scene (tisa-scenes `Scene`, checked against the limits), rendered with the
    /// training sensor model.
    Scene(Box<Scene>),
}

impl Input {
    pub fn kind(&self) -> &'static str {
        match self {
            Input::Features { .. } => "features",
            Input::Sensors { .. } => "sensors",
            Input::Scene(_) => "scene",
        }
    }
}

/// Builds the encoder's inputs; `ego` is required except with `scene`, which carries its own.
/// Takes the input, so that a `features` BEV becomes the encoder's tensor without a copy.
pub fn encoder_input(
    input: Input,
    ego: Option<StatusVector>,
    model: &ModelFiles,
    shapes: &InputShapes,
) -> Result<(EncoderInput, StatusVector), InputError> {
    let ego = || ego.ok_or_else(|| InputError::invalid("ego", "required"));
    match input {
        Input::Features { lidar_bev, camera } => {
            let status = ego()?;
            Ok((
                EncoderInput {
                    lidar_bev,
                    camera,
                    status: status_tensor(&status),
                },
                status,
            ))
        }
        Input::Sensors { points, past, camera } => {
            let status = ego()?;
            let lidar_bev = sensors::lidar_tensor(&points, &past, &model.manifest.config.bev);
            if lidar_bev.shape[1..] != shapes.lidar_bev[..] {
                return Err(InputError::Model(format!(
                    "the BEV builder gives {:?} but the encoder takes {:?}",
                    &lidar_bev.shape[1..],
                    shapes.lidar_bev
                )));
            }
            let camera = match (camera, &shapes.camera) {
                (Some(bytes), Some(s)) if s.len() == 3 => {
                    Some(sensors::camera_tensor(&bytes, s[2], s[1], "sensors.camera")?)
                }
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
        Input::Scene(s) => Ok(scene::render_scene(&s, model)),
    }
}
