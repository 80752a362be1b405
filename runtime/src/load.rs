//! The runtime a kind names, loaded with the model's graphs (what a server's `--runtime` picks).

use crate::error::RuntimeError;
use crate::ort::OrtRuntime;
use crate::runtime::{GraphBytes, Runtime, RuntimeKind, RuntimeOptions};
use crate::tract::TractRuntime;

/// Loads the graphs into the runtime of `options.kind`.
pub fn load(graphs: &GraphBytes<'_>, options: &RuntimeOptions) -> Result<Box<dyn Runtime>, RuntimeError> {
    match options.kind {
        RuntimeKind::Tract => Ok(Box::new(TractRuntime::load(graphs, options)?)),
        RuntimeKind::Ort => Ok(Box::new(OrtRuntime::load(graphs, options)?)),
    }
}
