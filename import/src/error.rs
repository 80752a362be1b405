//! The library's one error type: every message names the file, and where it helps the column,
//! row or entry, that was wrong.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// A file that is there but does not read as what it should be.
    #[error("{path}: {reason}")]
    Format { path: PathBuf, reason: String },
    /// A folder that lacks a file the import needs.
    #[error("{path}: {what}")]
    Missing { path: PathBuf, what: String },
    /// The planner server in this process refused to start or answered with an error.
    #[error("planner server: {0}")]
    Server(String),
    #[error(transparent)]
    Scene(#[from] tisa_scenes::SceneError),
}

impl ImportError {
    pub fn io(path: &Path, source: std::io::Error) -> ImportError {
        ImportError::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub fn format(path: &Path, reason: impl Into<String>) -> ImportError {
        ImportError::Format {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }
}

pub type Result<T> = std::result::Result<T, ImportError>;
