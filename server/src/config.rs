//! The server's settings: address, workers, limits, batching.

use crate::limits::RequestLimits;
use std::net::SocketAddr;
use std::time::Duration;
use tisa_runtime::RuntimeKind;

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub addr: SocketAddr,
    /// Plans computed at once (each on its own blocking thread, with its own runtime state).
    pub workers: usize,
    /// Plan requests admitted at once (computing or waiting for a worker); more get 503.
    pub max_in_flight: usize,
    /// A plan request that takes longer is answered 504 and its computation stopped.
    pub request_timeout: Duration,
    /// Larger bodies are answered 413 before they are read (by their Content-Length) or as soon
    /// as they pass it; by default what the largest legitimate request needs
    /// ([`RequestLimits::body_bytes`]).
    pub max_body_bytes: usize,
    /// The `Retry-After` of a 503, seconds.
    pub retry_after_s: u64,
    pub limits: RequestLimits,
    pub batching: BatchConfig,
}

/// Dynamic batching: plan requests that arrive within `window` of the first of them share one
/// encoder call and one step loop, up to `max_rows` decoder rows (the samples of all of them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchConfig {
    /// How long the first request of a batch waits for others (0: only those already waiting).
    pub window: Duration,
    /// Decoder rows of a batch at most; 1 turns batching off. A request with more samples than
    /// this is planned alone.
    pub max_rows: usize,
}

impl BatchConfig {
    pub const OFF: BatchConfig = BatchConfig {
        window: Duration::ZERO,
        max_rows: 1,
    };

    pub fn enabled(&self) -> bool {
        self.max_rows > 1
    }

    /// What pays with each runtime, measured with 16 loopback clients on 2 cores (bench/RESULTS.md):
    /// ONNX Runtime serves about 1.6× the plans per second when requests already waiting for a
    /// worker share one batch, so it batches up to 16 rows without waiting (window 0: a lone
    /// request is not delayed). tract gains nothing (its steps scale badly with the batch, its
    /// encoder dominates) and is not batch-invariant, so it does not batch.
    pub fn default_for(kind: RuntimeKind) -> BatchConfig {
        match kind {
            RuntimeKind::Ort => BatchConfig {
                window: Duration::ZERO,
                max_rows: 16,
            },
            RuntimeKind::Tract => BatchConfig::OFF,
        }
    }
}

/// Off: a config built without naming its runtime does not batch.
impl Default for BatchConfig {
    fn default() -> Self {
        BatchConfig::OFF
    }
}

impl Default for ServerConfig {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        let limits = RequestLimits::default();
        ServerConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            workers: cores.clamp(1, 16),
            max_in_flight: 64,
            request_timeout: Duration::from_secs(30),
            max_body_bytes: limits.body_bytes(),
            retry_after_s: 1,
            limits,
            batching: BatchConfig::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batching_defaults_follow_the_runtime() {
        assert!(!ServerConfig::default().batching.enabled());
        assert!(!BatchConfig::default_for(RuntimeKind::Tract).enabled());
        let ort = BatchConfig::default_for(RuntimeKind::Ort);
        assert!(ort.enabled());
        assert_eq!(ort.window, Duration::ZERO);
    }
}
