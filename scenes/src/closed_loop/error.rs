//! What can go wrong in a closed-loop run; each message names the scene, the planner and the
//! tick where it did.

use crate::error::SceneError;
use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum ClosedLoopError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("scene {index} of {dir} (id {id}) cannot be re-simulated: {reason}")]
    NotResimulable {
        dir: PathBuf,
        index: usize,
        id: u64,
        reason: String,
    },
    #[error("planner {planner} on scene {id} at tick {tick}: {reason}")]
    Planner {
        planner: String,
        id: u64,
        tick: usize,
        reason: String,
    },
    #[error("invalid episode set-up: {0}")]
    Setup(String),
}
