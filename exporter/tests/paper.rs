//! The `paper` preset (ResNet-34 BEV and camera backbones, d = 256) and `paper-strict` (the same
//! with the paper's decoder, no cross-attention to Env_t) at their initial weights, calibrated
//! batch norms, exported with parity. Minutes and several GB: run it on purpose,
//! `cargo test --workspace --locked --test paper -- --ignored --nocapture` (`-p`
//! would resolve other features and rebuild tract and burn).

mod common;

use burn::tensor::Device;
use tisa_exporter::calibrate::{calibrate_batch_norm, calibration_inputs};
use tisa_exporter::parity::{ParityOptions, ENCODER_REL_TOLERANCE, LOGIT_TOLERANCE};
use tisa_exporter::{export_model, ExportOptions};
use tisa_trainer::{Preset, TisaPlanner};

#[test]
#[ignore = "the paper preset takes minutes and several GB; run with --ignored"]
fn the_untrained_paper_preset_exports_with_parity() {
    exports_with_parity("paper");
}

#[test]
#[ignore = "the paper preset takes minutes and several GB; run with --ignored"]
fn the_untrained_paper_strict_preset_exports_with_parity() {
    exports_with_parity("paper-strict");
}

fn exports_with_parity(preset: &str) {
    let cfg = Preset::builtin(preset).expect("built-in preset").model;
    let mut model = TisaPlanner::new(&cfg, &Device::flex(), 0).expect("model");
    let cal = calibrate_batch_norm(&mut model, &calibration_inputs(&cfg, 8).expect("scenes")).expect("calibration");
    eprintln!("{cal:?}");
    let out = common::scratch(preset);
    let opts = ExportOptions {
        opset: 17,
        parity: ParityOptions {
            random_cases: 4,
            plan_cases: 4,
            batch: 4,
            seed: 0x7153a,
        },
        scene_cases: 4,
        progress: true,
        ort_lib: None,
    };
    let r = export_model(&model, &out, &opts).unwrap_or_else(|e| panic!("{preset}: {e}"));
    for f in &r.manifest.parity.records {
        eprintln!("{f:?}");
        if f.is_logits() {
            assert!(f.max_abs_diff <= LOGIT_TOLERANCE, "{f:?}");
        } else {
            assert!(f.max_rel_diff <= ENCODER_REL_TOLERANCE, "{f:?}");
        }
    }
    assert_eq!(r.manifest.parity.plans_agreeing, r.manifest.parity.plans_compared);
    let _ = std::fs::remove_dir_all(&out);
}
