//! `tisa-exporter`: the TISA planner as ONNX graphs.
//!
//! burn cannot export this model, so the exporter writes ONNX itself over the protobuf types of
//! `tract_onnx::pb`: a small graph builder ([`onnx`]), the three graphs of DESIGN.md
//! ([`graphs`]), weight transfer by module path ([`weights`]), and parity validation in tract
//! and ONNX Runtime ([`runtime`]).

pub mod calibrate;
pub mod error;
pub mod graphs;
pub mod onnx;
pub mod runtime;
pub mod weights;

pub use error::ExportError;
pub mod export;
pub mod manifest;
pub mod parity;
pub mod plan;
pub mod scenes;

pub use export::{export, export_model, ExportOptions, ExportReport, FileReport, Timings};
pub mod plan_dump;
