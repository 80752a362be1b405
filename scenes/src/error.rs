//! The one error type of the crate: every message names what is wrong and where.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("invalid scene: {field}: {reason}")]
    Invalid { field: String, reason: String },
    #[error("{path}: {reason}")]
    Shard { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("invalid config: {0}")]
    Config(String),
    #[error("scene {id}: {reason}")]
    Unusable { id: u64, reason: String },
}

impl SceneError {
    pub fn shard(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        SceneError::Shard {
            path: path.into(),
            reason: reason.into(),
        }
    }

    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        SceneError::Io {
            path: path.into(),
            source,
        }
    }
}
