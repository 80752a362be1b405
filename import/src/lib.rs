//! `tisa-import`: real driving data for the TISA toolkit.
//!
//! Argoverse 2 sensor-dataset logs ([`sensor_log`]) and motion-forecasting scenarios
//! ([`scenario`]) become [`recording::Recording`]s on the scenes' 0.1 s grid, cut into
//! `tisa_scenes::Scene`s every 0.5 s and written as shards ([`import`]), with the vector map
//! ([`vector_map`]), the route and command from the recorded future ([`route`]) and the recorded
//! LiDAR sweeps as the server's `sensors` input ([`lidar_sweep`]). The imported scenes are then
//! planned by a served model and scored ([`evaluate`]), and the real sweep set beside the
//! sensor model's ([`lidar_compare`]).
//!
//! The Arrow and Parquet readers live here alone, so the server never compiles them.

pub mod categories;
pub mod error;
pub mod evaluate;
pub mod folder;
pub mod import;
pub mod lidar_compare;
pub mod lidar_sweep;
pub mod picture;
pub mod recording;
pub mod rigid;
pub mod route;
pub mod scenario;
pub mod sensor_log;
pub mod series;
pub mod served_model;
pub mod table;
pub mod vector_map;

pub use error::{ImportError, Result};
pub use import::{import_log, import_scenario, ImportReport};
pub use recording::{Recording, SceneOptions};
