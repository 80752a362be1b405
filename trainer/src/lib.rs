//! `tisa-trainer`: the TISA planner (paper §III) in burn — model, imitation training,
//! autoregressive inference (burn behind `tisa-runtime`'s traits, planned by its one loop), evaluation, checkpoints, preference data and multi-objective DPO.
//! Long jobs report to a [`watch::Watch`]; the progress bars and PNG curves are the `trainer`
//! binary's (`src/cli/`, not part of the library).

pub mod ablation;
pub mod assignment;
pub mod batch;
pub mod candidates;
pub mod checkpoint;
pub mod config;
pub mod cross_entropy;
pub mod data;
pub mod detection_ap;
pub mod dpo;
pub mod eval;
pub mod host_tensor;
pub mod infer;
pub mod likelihood;
pub mod loss;
pub mod metrics;
pub mod model;
pub mod pictures;
pub mod prefs;
pub mod probe;
pub mod reaction_paths;
pub mod reaction_probes;
pub mod scenes_source;
pub mod schedule;
pub mod set_loss;
pub mod signal_chain;
mod step_loop;
pub mod synthetic;
#[cfg(test)]
mod test_scenes;
pub mod train;
pub mod watch;

pub use checkpoint::{load_model, CheckpointError};
pub use config::{Preset, TrainConfig};
pub use model::{EncoderOut, KvCache, ModelError, TisaPlanner};
