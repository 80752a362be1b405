//! The HTTP layer: routes and handlers with their limits (`app`), the request and its parsing
//! (`request`, `json_fields`), the limits of a request's head (`head_limits`), the reply
//! (`response`), what the model sees of a request as a PNG (`render`), errors, the OpenAPI document, serving with graceful shutdown (`serve`, and
//! `local` from a runtime of its own), and a small loopback client for tests and the load
//! generator.

pub mod app;
pub mod client;
pub mod error;
pub mod head_limits;
pub mod health;
pub mod json_fields;
pub mod local;
pub mod openapi;
pub mod render;
pub mod request;
pub mod response;
pub mod serve;

pub use app::App;
