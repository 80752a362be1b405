//! `tisa-server`: serves a TISA planner over HTTP.
//!
//! Three layers, each reaching only down: [`http`] (routes, request parsing and validation,
//! replies, limits) → [`planning`] (the runtime's plan loop behind a pool of workers, dynamic
//! batching where it is exact) and [`inputs`] (a request's features, sensors or scene → encoder
//! inputs) → `tisa-runtime` (tract or ONNX Runtime, and the plan loop itself). [`config`],
//! [`metrics`] and [`limits`] (everything the server accepts) are shared by the layers. The
//! server links `tisa-core`, `tisa-runtime` and `tisa-scenes` (to render the `scene` input,
//! and to score candidates), never burn.
//! [`evaluate`] runs the same planning offline over a scene store (`tisa-eval`).

pub mod config;
pub mod evaluate;
pub mod http;
pub mod inputs;
pub mod limits;
pub mod metrics;
pub mod planning;
