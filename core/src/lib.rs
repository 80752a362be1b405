//! `tisa-core`: the conventions every part of the TISA planner toolkit shares.
//!
//! Frames are ego-centric (rear axle at time t, x forward, y left, heading counter-clockwise),
//! units are metres, seconds and radians. Nothing here depends on an ML framework or on async:
//! the trainer, the exporter, the scorer and the server all link this crate and get the same
//! numbers from it. The graph contract (`graph`) names every tensor the exported graphs take and
//! give, for the exporter that writes them and the runtimes that read them.

pub mod actions;
pub mod bev;
pub mod example;
pub mod graph;
pub mod kinematics;
pub mod labels;
pub mod manifest;
pub mod sampling;
pub mod se2;
pub mod status;
pub mod trajectory;
pub mod vehicle;

pub use actions::{ActionBins, ActionIndex, ACCEL_BINS, JOINT_ACTIONS, YAW_RATE_BINS};
pub use bev::{BevConfig, BevRaster, LidarPoint};
pub use kinematics::{rollout, step, Action, EgoState};
pub use labels::{infer_labels, LabelConfig, LabelResult};
pub use manifest::{BackboneConfig, CameraConfig, Manifest, ModelConfig, MANIFEST_FORMAT_VERSION};
pub use sampling::Sampling;
pub use se2::Pose2;
pub use status::{Command, StatusVector, STATUS_DIM};
pub use trajectory::{Horizon, Trajectory};
pub use vehicle::VehicleParams;
