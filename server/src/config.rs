//! The server's settings: address, workers, limits.

use crate::request::RequestLimits;
use std::net::SocketAddr;
use std::time::Duration;

#[derive(Debug, Clone)]
pub struct ServerConfig {
    pub addr: SocketAddr,
    /// Plans computed at once (each on its own blocking thread, with its own runtime state).
    pub workers: usize,
    /// Plan requests admitted at once (computing or waiting for a worker); more get 503.
    pub max_in_flight: usize,
    /// A plan request that takes longer is answered 504 and its computation stopped.
    pub request_timeout: Duration,
    pub max_body_bytes: usize,
    /// The `Retry-After` of a 503, seconds.
    pub retry_after_s: u64,
    pub limits: RequestLimits,
}

impl Default for ServerConfig {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        ServerConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 8080)),
            workers: cores.clamp(1, 16),
            max_in_flight: 64,
            request_timeout: Duration::from_secs(30),
            max_body_bytes: 64 << 20,
            retry_after_s: 1,
            limits: RequestLimits::default(),
        }
    }
}
