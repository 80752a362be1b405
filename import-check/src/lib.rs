//! The third, independent reading of the exported graphs (docs/design.md, "The graphs and the graph contract"): burn code
//! that burn-onnx generated from the golden tiny export in `golden/` (in `generated/`, written by
//! the `import-check-generate` binary), and `tests/generated_vs_tract.rs`, which checks its
//! outputs against tract's on the same inputs.
//!
//! The golden export is `tisa-export-untrained --preset tiny --seed 7 --out import-check/golden`
//! (an untrained tiny model with calibrated batch norms, parity-checked by the exporter); rerun
//! it and then `cargo run -p tisa-import-check --features generate --bin import-check-generate`
//! when the exporter's graphs change. The code is generated ahead of time, not in a build
//! script, so the test suite does not build burn-onnx and a second burn for the build script;
//! `generated/golden.sha256` ties it to the graphs it came from (checked below).

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// The golden graphs, in `golden/`, and their generated modules' names.
pub const GRAPHS: [&str; 3] = ["encoder.onnx", "step.onnx", "decoder_full.onnx"];

// Generated code: burn-onnx's style, not this workspace's. Left out while the generator (which
// links this library for `GRAPHS`) makes it.
#[cfg(not(feature = "generate"))]
#[allow(clippy::all, unused)]
pub mod encoder {
    include!("../generated/encoder.rs");
}
#[cfg(not(feature = "generate"))]
#[allow(clippy::all, unused)]
pub mod step {
    include!("../generated/step.rs");
}
#[cfg(not(feature = "generate"))]
#[allow(clippy::all, unused)]
pub mod decoder_full {
    include!("../generated/decoder_full.rs");
}

fn crate_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A golden graph's path.
pub fn golden(graph: &str) -> PathBuf {
    crate_dir().join("golden").join(graph)
}

/// The weights burn-onnx wrote for a graph (`generated/<graph stem>.bpk`).
pub fn weights(graph: &str) -> Result<Vec<u8>, String> {
    let stem = graph.trim_end_matches(".onnx");
    let path = crate_dir().join("generated").join(format!("{stem}.bpk"));
    std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))
}

/// Checks that `generated/` was made from the golden graphs as they are now.
pub fn check_generated_is_current() -> Result<(), String> {
    let path = crate_dir().join("generated/golden.sha256");
    let recorded = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    for graph in GRAPHS {
        let bytes = std::fs::read(golden(graph)).map_err(|e| format!("{}: {e}", golden(graph).display()))?;
        let now = format!("{:x}  {graph}", Sha256::digest(&bytes));
        if !recorded.lines().any(|l| l == now) {
            return Err(format!(
                "generated/ is not from the current golden/{graph} (sha256 now {}); rerun \
                 `cargo run -p tisa-import-check --features generate --bin import-check-generate`",
                &now[..64]
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_generated_code_is_from_the_current_golden_graphs() {
        super::check_generated_is_current().unwrap_or_else(|e| panic!("{e}"));
    }
}
