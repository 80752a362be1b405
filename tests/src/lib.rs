//! The end-to-end fixture: a `tiny` model trained for a few steps with tisa-trainer and exported
//! with tisa-exporter, once per test binary, and servers on ephemeral loopback ports.

pub mod fixture;
pub mod harness;
pub mod repo;
pub mod requests;
