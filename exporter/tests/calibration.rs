//! Batch-norm calibration of untrained models: a ResNet-34-deep backbone at its initial
//! statistics grows its features layer by layer; calibrated, its batch norms normalise like a
//! trained model's, and the export passes parity with its relative figures in the manifest.

mod common;

use burn::tensor::Device;
use common::scratch;
use tisa_core::{BackboneConfig, ModelConfig};
use tisa_exporter::calibrate::{calibrate_batch_norm, calibration_inputs};
use tisa_exporter::parity::{ParityOptions, ENCODER_REL_TOLERANCE, LOGIT_TOLERANCE};
use tisa_exporter::{export_model, ExportOptions};
use tisa_trainer::{Preset, TisaPlanner};

/// The tiny preset with the paper's backbone layout (7×7 stem, max-pool, 3-4-6-3 blocks) at
/// small widths.
fn deep_tiny() -> ModelConfig {
    let mut c = Preset::builtin("tiny").expect("tiny").model;
    c.backbone = BackboneConfig::resnet34_layout([8, 16, 16, 32]);
    c
}

fn stats(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    (m, v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n)
}

#[test]
fn calibration_sets_running_statistics_from_the_activations() {
    let cfg = deep_tiny();
    let mut model = TisaPlanner::new(&cfg, &Device::flex(), 3).expect("model");
    let inputs = calibration_inputs(&cfg, 4).expect("scenes");
    let r = calibrate_batch_norm(&mut model, &inputs).expect("calibration");
    assert_eq!(r.len(), 1);
    // stem + 16 blocks × 2 + 3 downsamples
    assert_eq!(r[0].layers, 1 + 16 * 2 + 3);
    assert!(
        r[0].max_abs_before > 10.0 * r[0].max_abs_after,
        "features grow without statistics: {:?}",
        r[0]
    );
    // The stem's batch norm now normalises the stem conv's output on the calibration batch.
    let stem = &model.bev_backbone.stem;
    let x = burn::tensor::Tensor::<4>::from_data(
        burn::tensor::TensorData::new(
            inputs.lidar_bev.data.clone(),
            [
                inputs.lidar_bev.shape[0],
                inputs.lidar_bev.shape[1],
                inputs.lidar_bev.shape[2],
                inputs.lidar_bev.shape[3],
            ],
        ),
        &model.device(),
    );
    let y = stem.forward(x);
    let [b, c, h, w] = y.dims();
    let data = y.into_data().try_to_vec::<f32>().expect("f32");
    for ch in 0..c {
        let v: Vec<f32> = (0..b)
            .flat_map(|i| data[(i * c + ch) * h * w..(i * c + ch + 1) * h * w].iter().copied())
            .collect();
        let (m, var) = stats(&v);
        assert!(m.abs() < 1e-3, "channel {ch}: mean {m}");
        // var / (var + ε) of the calibration batch itself
        assert!(
            var < 1.0 + 1e-3 && !(1e-6..=0.9).contains(&var),
            "channel {ch}: variance {var}"
        );
    }
}

#[test]
fn a_calibrated_deep_backbone_exports_with_relative_figures_in_the_manifest() {
    let cfg = deep_tiny();
    let mut model = TisaPlanner::new(&cfg, &Device::flex(), 3).expect("model");
    calibrate_batch_norm(&mut model, &calibration_inputs(&cfg, 4).expect("scenes")).expect("calibration");
    let out = scratch("calibrated-deep");
    let opts = ExportOptions {
        opset: 17,
        parity: ParityOptions {
            random_cases: 3,
            plan_cases: 3,
            batch: 3,
            seed: 21,
        },
        scene_cases: 3,
        progress: false,
        ort_lib: None,
    };
    let r = export_model(&model, &out, &opts).expect("export");
    for f in &r.manifest.parity.records {
        if f.is_logits() {
            assert!(f.max_abs_diff <= LOGIT_TOLERANCE, "{f:?}");
        } else {
            assert!(f.max_rel_diff <= ENCODER_REL_TOLERANCE, "{f:?}");
        }
        assert!(f.max_abs_reference > 0.0, "{f:?}");
    }
    let text = std::fs::read_to_string(out.join("manifest.json")).expect("manifest");
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let records = v["parity"]["records"].as_array().expect("records");
    assert_eq!(records.len(), r.manifest.parity.records.len());
    for (j, f) in records.iter().zip(&r.manifest.parity.records) {
        assert_eq!(j["graph"], f.graph.as_str());
        // serde_json parses floats to within an ulp or so
        let close = |key: &str, x: f64| {
            let y = j[key].as_f64().unwrap_or_else(|| panic!("{key} missing in {j}"));
            assert!((x - y).abs() <= 1e-12 * x.abs(), "{key}: {y} vs {x}");
        };
        close("max_abs_diff", f.max_abs_diff);
        close("max_abs_reference", f.max_abs_reference);
        close("max_rel_diff", f.max_rel_diff);
    }
    assert_eq!(
        v["parity"]["criteria"]["logits_max_abs_diff"].as_f64(),
        Some(LOGIT_TOLERANCE)
    );
    assert!(v["parity"]["measures"]
        .as_str()
        .expect("measures")
        .contains("max_rel_diff"));
    // In the schema's key order.
    assert!(
        text.trim_start().starts_with("{\n  \"format_version\""),
        "{}",
        &text[..80]
    );
    let r0 = text.find("\"max_abs_diff\"").expect("a record");
    assert!(r0 < text.find("\"max_abs_reference\"").expect("reference") && text.find("\"graph\"").expect("graph") < r0);
    // The core schema reads it back as written.
    let back = tisa_core::manifest::Manifest::load(&out.join("manifest.json")).expect("loads");
    assert_eq!(back.parity.criteria, r.manifest.parity.criteria);
}
