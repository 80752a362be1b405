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
/// A road user (with [`SEG_CLASSES_WITH_MOTION`]: a road user standing still).
pub const SEG_AGENT: u8 = 3;
pub const SEG_CLASSES: usize = 4;
/// With [`SEG_CLASSES_WITH_MOTION`] classes, a road user moving faster than [`MOVING_SPEED`].
pub const SEG_AGENT_MOVING: u8 = 4;
/// A segmentation head with this many classes learns to tell moving road users from standing
/// ones (which only the past sweep shows), the difference between a lead to follow and a car
/// to stop behind.
pub const SEG_CLASSES_WITH_MOTION: usize = 5;
/// m/s: above it a road user counts as moving.
pub const MOVING_SPEED: f64 = 0.5;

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
