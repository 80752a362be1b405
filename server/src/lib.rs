//! `tisa-server`: serves a TISA planner over HTTP.
//!
//! The runtimes (tract, ONNX Runtime) run the exported graphs; the planning loop runs the encoder
//! once and then T single steps with the KV cache, choosing actions with `tisa_core::sampling` and
//! advancing the state with `tisa_core` kinematics. The HTTP layer (axum) validates every field,
//! bounds the body, the concurrency and the time of each request, and reports metrics. With
//! dynamic batching on, requests arriving within a short window share one encoder call and one
//! step loop (`batcher`).
//! The server links `tisa-core` and the runtimes, never burn.

pub mod app;
pub mod batcher;
pub mod client;
pub mod config;
pub mod error;
pub mod inputs;
pub mod invariance;
pub mod json_fields;
pub mod metrics;
pub mod model;
pub mod openapi;
pub mod planner;
pub mod request;
pub mod response;
pub mod runtime;
pub mod scene;
pub mod sensors;
pub mod serve;
pub mod tensor;
