//! What the planner is given of a scene: the simulated LiDAR sweep and its BEV raster, the camera
//! images, and the training example built from them with its labels and targets.

pub mod camera;
pub mod example;
pub mod lidar;
pub mod raster;
