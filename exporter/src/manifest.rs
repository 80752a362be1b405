//! The manifest written beside the graphs (the `tisa-core` schema), and the model's identity.

use crate::error::ExportError;
use crate::graphs::{BuiltGraph, GraphSet, IoSpec};
use crate::onnx::Dim;
use crate::parity::{Figure, ENCODER_REL_TOLERANCE, LOGIT_TOLERANCE, MEASURES};
use tisa_core::manifest::{
    config_hash, sha256_hex, Dim as MDim, GraphFile, Graphs, KinematicsSpec, Manifest, Parity, TensorSpec,
    KINEMATIC_MODEL, MANIFEST_FORMAT_VERSION,
};
use tisa_core::{ActionBins, ModelConfig, VehicleParams};

pub const PRODUCER: &str = "tisa-exporter";
pub const MANIFEST_FILE: &str = "manifest.json";

/// `tisa-{preset}-{first 12 hex of the weights' SHA-256}`: the same weights give the same id.
pub fn model_id(cfg: &ModelConfig, weights_sha: &str) -> String {
    format!("tisa-{}-{}", cfg.preset, &weights_sha[..12.min(weights_sha.len())])
}

fn spec(io: &IoSpec) -> TensorSpec {
    TensorSpec {
        name: io.name.clone(),
        shape: io
            .dims
            .iter()
            .map(|d| match d {
                Dim::Fixed(n) => MDim::Fixed(*n),
                Dim::Sym(s) => MDim::Symbol(s.clone()),
            })
            .collect(),
        dtype: "float32".into(),
        normalization: io.normalization.clone(),
    }
}

fn graph_file(g: &BuiltGraph) -> GraphFile {
    GraphFile {
        file: g.file.to_string(),
        sha256: sha256_hex(&g.bytes),
        inputs: g.inputs.iter().map(spec).collect(),
        outputs: g.outputs.iter().map(spec).collect(),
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

#[derive(serde::Serialize)]
struct RecordOut<'a> {
    #[serde(flatten)]
    record: &'a tisa_core::manifest::ParityRecord,
    max_abs_reference: f64,
    max_rel_diff: f64,
}

#[derive(serde::Serialize)]
struct ParityOut<'a> {
    records: Vec<RecordOut<'a>>,
    plans_agreeing: usize,
    plans_compared: usize,
    criteria: serde_json::Value,
    measures: &'static str,
}

/// The manifest's text as written: the `tisa-core` schema, with each parity record's relative
/// figures (`max_abs_reference`, `max_rel_diff`, from `figures`, in the records' order) and the
/// parity check's `measures` and `criteria` added beside the schema's fields. Readers of the
/// core schema ignore the additions. Keys keep the schema's order.
pub fn manifest_json(manifest: &Manifest, figures: &[Figure]) -> Result<String, ExportError> {
    let bad = |m: String| ExportError::Config(format!("writing the manifest: {m}"));
    let records = &manifest.parity.records;
    if records.len() != figures.len() {
        return Err(bad(format!("{} records for {} figures", records.len(), figures.len())));
    }
    let mut out_records = Vec::with_capacity(records.len());
    for (r, f) in records.iter().zip(figures) {
        if *r != f.record() {
            return Err(bad(format!("record {r:?} does not match figure {f:?}")));
        }
        out_records.push(RecordOut {
            record: r,
            max_abs_reference: f.max_abs_reference,
            max_rel_diff: f.max_rel_diff,
        });
    }
    let parity = ParityOut {
        records: out_records,
        plans_agreeing: manifest.parity.plans_agreeing,
        plans_compared: manifest.parity.plans_compared,
        criteria: serde_json::json!({
            "logits_max_abs_diff": LOGIT_TOLERANCE,
            "encoder_max_rel_diff": ENCODER_REL_TOLERANCE,
            "greedy_plans": "identical action indices in every runtime",
        }),
        measures: MEASURES,
    };
    // The file's text in the schema's key order: `parity` is the manifest's last field, so its
    // text is replaced in place. It is checked against the manifest's own text with the new
    // parity object put in (both compared as parsed text: f32 fields print shorter than their
    // f64 values); a schema that moved `parity` falls back to sorted keys.
    let base = serde_json::to_string_pretty(manifest).map_err(|e| bad(e.to_string()))?;
    let parity_text = serde_json::to_string_pretty(&parity).map_err(|e| bad(e.to_string()))?;
    let parse = |t: &str| serde_json::from_str::<serde_json::Value>(t).map_err(|e| bad(e.to_string()));
    let mut expected = parse(&base)?;
    expected["parity"] = parse(&parity_text)?;
    let key = "\n  \"parity\": ";
    let spliced = base
        .rfind(key)
        .map(|at| format!("{}{key}{}\n}}", &base[..at], parity_text.replace('\n', "\n  ")));
    let text = match spliced {
        Some(t) if parse(&t).ok().as_ref() == Some(&expected) => t,
        _ => serde_json::to_string_pretty(&expected).map_err(|e| bad(e.to_string()))?,
    };
    Ok(text + "\n")
}
