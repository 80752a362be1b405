//! The runtime a kind names, loaded with the model's graphs (what a server's `--runtime` picks).

use crate::error::RuntimeError;
use crate::ort::OrtRuntime;
use crate::runtime::{GraphBytes, Runtime, RuntimeKind, RuntimeOptions};
use crate::tract::TractRuntime;

/// A loaded runtime, or why it could not be loaded.
pub type Loaded = Result<Box<dyn Runtime>, RuntimeError>;

/// Loads the graphs into the runtime of `options.kind`.
pub fn load(graphs: &GraphBytes<'_>, options: &RuntimeOptions) -> Loaded {
    match options.kind {
        RuntimeKind::Tract => Ok(Box::new(TractRuntime::load(graphs, options)?)),
        RuntimeKind::Ort => Ok(Box::new(OrtRuntime::load(graphs, options)?)),
    }
}

/// Every runtime, each loaded with `prepared` states or sessions per graph, or why it could not
/// be (ONNX Runtime, where its library is not found).
pub fn load_each(graphs: &GraphBytes<'_>, prepared: usize) -> Vec<(RuntimeKind, Loaded)> {
    [RuntimeKind::Tract, RuntimeKind::Ort]
        .into_iter()
        .map(|kind| {
            let options = RuntimeOptions {
                kind,
                prepared,
                ..RuntimeOptions::default()
            };
            (kind, load(graphs, &options))
        })
        .collect()
}
