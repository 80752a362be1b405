//! `tisa-exporter`: the TISA planner as ONNX graphs.
//!
//! burn cannot export this model, so the exporter writes ONNX itself over the protobuf types of
//! `tract_onnx::pb`: a small graph builder ([`onnx`]), the three graphs of the graph contract
//! (`tisa_core::graph`; [`graphs`]), weight transfer by module path ([`weights`]), the manifest,
//! and the parity check ([`parity`]) in the runtimes the server runs (`tisa-runtime`'s tract and
//! ONNX Runtime) against the burn model, through the one plan loop.

pub mod calibrate;
pub mod error;
pub mod export;
pub mod graphs;
pub mod manifest;
pub mod onnx;
pub mod parity;
pub mod plan_dump;
pub mod scenes;
pub mod weights;

pub use error::ExportError;
pub use export::{export, export_model, ExportOptions, ExportReport, FileReport, Timings};
