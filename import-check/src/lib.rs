//! The third, independent reading of the exported graphs (DESIGN.md "ONNX graphs"): burn-onnx
//! generates burn code from the golden tiny export in `golden/` at build time (`build.rs`), and
//! `tests/generated_vs_tract.rs` checks its outputs against tract's on the same inputs.
//!
//! The golden export is `tisa-export-untrained --preset tiny --seed 7 --out import-check/golden`
//! (an untrained tiny model with calibrated batch norms, parity-checked by the exporter); rerun
//! it when the exporter's graphs change.

// Generated code: burn-onnx's style, not this workspace's.
#[allow(clippy::all, unused)]
pub mod encoder {
    include!(concat!(env!("OUT_DIR"), "/model/encoder.rs"));
}
#[allow(clippy::all, unused)]
pub mod step {
    include!(concat!(env!("OUT_DIR"), "/model/step.rs"));
}
#[allow(clippy::all, unused)]
pub mod decoder_full {
    include!(concat!(env!("OUT_DIR"), "/model/decoder_full.rs"));
}
