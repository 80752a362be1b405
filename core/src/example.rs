//! One training / evaluation example: the model's inputs and targets for the ego at time t.
//!
//! The world (`tisa-scenes`) produces these from its scenes; the trainer consumes them. Keeping
//! the type here lets either side be tested without the other.

use crate::bev::BevRaster;
use crate::labels::LabelResult;
use crate::se2::Pose2;
use crate::status::StatusVector;
use serde::{Deserialize, Serialize};

/// Classes of the map-segmentation target, one byte per BEV pixel.
pub const SEG_BACKGROUND: u8 = 0;
pub const SEG_DRIVABLE: u8 = 1;
pub const SEG_LANE_MARKING: u8 = 2;
pub const SEG_AGENT: u8 = 3;
pub const SEG_CLASSES: usize = 4;

/// An RGB image, [3, height, width] row-major, values in [0, 1].
#[derive(Debug, Clone, PartialEq)]
pub struct CameraImage {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// An object box for the detection head, in the ego frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ObjectBox {
    pub center: Pose2,
    pub length: f64,
    pub width: f64,
    /// 0 vehicle, 1 pedestrian, 2 cyclist.
    pub class: u8,
}

#[derive(Debug, Clone)]
pub struct Example {
    pub bev: BevRaster,
    pub camera: Option<CameraImage>,
    pub status: StatusVector,
    /// The GT future poses at k·Δt, k = 1..T, in the frame of t.
    pub gt_future: Vec<Pose2>,
    /// Labels inferred from `gt_future`; their reconstruction is the training target.
    pub labels: LabelResult,
    /// Map segmentation target at the BEV raster's resolution ([size × size], `SEG_*` classes).
    pub seg_target: Option<Vec<u8>>,
    pub objects: Vec<ObjectBox>,
}
