//! The export of a trained tiny run: files, manifest, byte-identical re-export, lower opsets,
//! refused opsets, and refused checkpoints.

mod common;

use common::{quick_options, scratch, tiny_run, tiny_run_copy};
use prost::Message;
use tisa_core::manifest::Manifest;
use tisa_exporter::{export, ExportError};

fn op_types(bytes: &[u8]) -> Vec<String> {
    let m = tract_onnx::pb::ModelProto::decode(bytes).expect("decodes");
    m.graph.expect("graph").node.into_iter().map(|n| n.op_type).collect()
}

#[test]
fn export_writes_a_valid_manifest_and_is_byte_identical_twice() {
    let a = scratch("export-a");
    let b = scratch("export-b");
    let ra = export(tiny_run(), &a, &quick_options(17)).expect("export");
    let rb = export(tiny_run(), &b, &quick_options(17)).expect("export again");
    assert_eq!(ra.files, rb.files);
    for f in ["encoder.onnx", "step.onnx", "decoder_full.onnx", "manifest.json"] {
        let x = std::fs::read(a.join(f)).expect("file a");
        let y = std::fs::read(b.join(f)).expect("file b");
        assert!(x == y, "{f} differs between two exports");
    }
    let m = Manifest::load(&a.join("manifest.json")).expect("the manifest loads and checks");
    for g in [&m.graphs.encoder, &m.graphs.step, &m.graphs.decoder_full] {
        m.verify_file(&a, g).expect("hash matches");
    }
    assert_eq!(m.opset, 17);
    assert_eq!(m.model_id, ra.model_id);
    assert!(m.parity.plans_compared >= 12 && m.parity.plans_agreeing == m.parity.plans_compared);
    for r in &m.parity.records {
        if r.graph != "encoder" {
            assert!(r.max_abs_diff <= 1e-4, "{r:?}");
        }
    }
    assert_eq!(ra.manifest.parity.records.len(), m.parity.records.len());
    for f in &ra.manifest.parity.records {
        if !f.is_logits() {
            assert!(f.max_rel_diff <= tisa_exporter::parity::ENCODER_REL_TOLERANCE, "{f:?}");
        }
    }
    assert!(m
        .parity
        .records
        .iter()
        .any(|r| r.inputs == "scenes" && r.runtime == "onnxruntime"));
    assert!(m
        .parity
        .records
        .iter()
        .any(|r| r.graph == "step-vs-decoder_full" && r.runtime == "tract"));
    let names: Vec<&str> = m.graphs.step.inputs.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(&names[..2], &["ego_token", "state"]);
    assert!(names.contains(&"past_key_values.1.value") && names.contains(&"memory.0.key"));
    let outs: Vec<&str> = m.graphs.step.outputs.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(
        outs,
        [
            "logits",
            "present.0.key",
            "present.0.value",
            "present.1.key",
            "present.1.value"
        ]
    );
    assert!(op_types(&std::fs::read(a.join("step.onnx")).expect("step"))
        .iter()
        .any(|o| o == "LayerNormalization"));
}

#[test]
fn opset_13_decomposes_layer_norm_and_passes_parity() {
    let out = scratch("export-13");
    let r = export(tiny_run(), &out, &quick_options(13)).expect("export at opset 13");
    assert_eq!(r.manifest.opset, 13);
    for f in ["encoder.onnx", "step.onnx", "decoder_full.onnx"] {
        let ops = op_types(&std::fs::read(out.join(f)).expect("graph"));
        assert!(
            !ops.iter().any(|o| o == "LayerNormalization"),
            "{f} uses LayerNormalization at opset 13"
        );
        assert!(ops.iter().any(|o| o == "ReduceMean"));
    }
}

#[test]
fn unwritable_opsets_are_refused_naming_the_operator() {
    let out = scratch("export-bad-opset");
    let e = export(tiny_run(), &out, &quick_options(10)).unwrap_err().to_string();
    assert!(e.contains("Range") && e.contains("10"), "{e}");
    let e = export(tiny_run(), &out, &quick_options(30)).unwrap_err().to_string();
    assert!(e.contains("30"), "{e}");
    assert!(!out.join("manifest.json").exists());
}

#[test]
fn a_corrupted_checkpoint_is_refused() {
    let run = tiny_run_copy("corrupt");
    let latest = std::fs::read_to_string(run.join("latest")).expect("latest");
    let model = run.join("checkpoints").join(latest.trim()).join("model.bpk");
    let mut bytes = std::fs::read(&model).expect("model.bpk");
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x5a;
    std::fs::write(&model, bytes).expect("write");
    let e = export(&run, &scratch("corrupt-out"), &quick_options(17)).unwrap_err();
    assert!(matches!(e, ExportError::Checkpoint { .. }), "{e}");
    assert!(
        e.to_string().contains("SHA-256") || e.to_string().contains("corrupt"),
        "{e}"
    );
}

#[test]
fn a_mismatched_checkpoint_is_refused() {
    let run = tiny_run_copy("mismatch");
    let path = run.join("config.json");
    let text = std::fs::read_to_string(&path).expect("config.json");
    let mut v: serde_json::Value = serde_json::from_str(&text).expect("json");
    v["model"]["d_ffn"] = serde_json::json!(48);
    std::fs::write(&path, serde_json::to_string_pretty(&v).expect("json")).expect("write");
    let e = export(&run, &scratch("mismatch-out"), &quick_options(17)).unwrap_err();
    assert!(matches!(e, ExportError::Checkpoint { .. }), "{e}");
    let e = export(&scratch("no-run"), &scratch("no-run-out"), &quick_options(17)).unwrap_err();
    assert!(matches!(e, ExportError::Checkpoint { .. }), "{e}");
}
