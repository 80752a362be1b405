//! `tisa-trainer`: the TISA planner (paper §III) in burn — model, imitation training,
//! autoregressive inference, evaluation and checkpoints.

pub mod batch;
pub mod checkpoint;
pub mod config;
pub mod curves;
pub mod data;
pub mod eval;
pub mod infer;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod pictures;
pub mod scenes_source;
pub mod schedule;
pub mod synthetic;
pub mod train;

pub use checkpoint::{load_model, CheckpointError};
pub use config::{Preset, TrainConfig};
pub use model::{EncoderOut, KvCache, ModelError, TisaPlanner};
