//! The `GET /healthz` reply.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The server is up and serves this model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Health)]
pub struct HealthReply {
    /// Always `ok`.
    pub status: String,
    /// The model's id (its manifest's `model_id`).
    pub model_id: String,
    /// `tract` or `ort` (ONNX Runtime).
    pub runtime: String,
    /// Requests being answered now, this one included.
    pub in_flight: i64,
    /// The dynamic batching, `null` when off.
    pub batching: Option<BatchingHealth>,
}

/// Dynamic batching: how long the first request of a batch waits for others, and its rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BatchingHealth {
    /// Microseconds.
    pub window_us: u64,
    /// Decoder rows of a batch at most.
    pub max_rows: usize,
}
