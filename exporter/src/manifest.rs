//! The manifest written beside the graphs (the `tisa-core` schema), and the model's identity.

use crate::error::ExportError;
use crate::graphs::{BuiltGraph, GraphSet};
use tisa_core::manifest::{
    config_hash, sha256_hex, GraphFile, Graphs, KinematicsSpec, Manifest, Parity, KINEMATIC_MODEL,
    MANIFEST_FORMAT_VERSION,
};
use tisa_core::{ActionBins, ModelConfig, VehicleParams};

pub use tisa_core::graph::MANIFEST_FILE;
pub const PRODUCER: &str = "tisa-exporter";

/// `tisa-{preset}-{first 12 hex of the weights' SHA-256}`: the same weights give the same id.
pub fn model_id(cfg: &ModelConfig, weights_sha: &str) -> String {
    format!("tisa-{}-{}", cfg.preset, &weights_sha[..12.min(weights_sha.len())])
}

fn graph_file(g: &BuiltGraph) -> GraphFile {
    GraphFile {
        file: g.file.to_string(),
        sha256: sha256_hex(&g.bytes),
        inputs: g.inputs.iter().map(|t| t.spec()).collect(),
        outputs: g.outputs.iter().map(|t| t.spec()).collect(),
    }
}

/// The manifest of an export.
pub fn build_manifest(cfg: &ModelConfig, model_id: &str, opset: i64, graphs: &GraphSet, parity: Parity) -> Manifest {
    Manifest {
        format_version: MANIFEST_FORMAT_VERSION,
        model_id: model_id.to_string(),
        producer: format!("{PRODUCER} {}", env!("CARGO_PKG_VERSION")),
        config: cfg.clone(),
        config_hash: config_hash(cfg),
        actions: ActionBins::default(),
        kinematics: KinematicsSpec {
            model: KINEMATIC_MODEL.to_string(),
            vehicle: VehicleParams::default(),
        },
        horizon: cfg.horizon,
        opset,
        graphs: Graphs {
            encoder: graph_file(&graphs.encoder),
            step: graph_file(&graphs.step),
            decoder_full: graph_file(&graphs.decoder_full),
        },
        parity,
    }
}

/// The manifest's text as written: the `tisa-core` schema, pretty-printed, with a final newline.
pub fn manifest_json(manifest: &Manifest) -> Result<String, ExportError> {
    serde_json::to_string_pretty(manifest)
        .map(|t| t + "\n")
        .map_err(|e| ExportError::Config(format!("writing the manifest: {e}")))
}
