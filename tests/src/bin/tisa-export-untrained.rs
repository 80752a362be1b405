//! `tisa-export-untrained --preset small|paper|tiny|PATH.json --out DIR [--seed S] [--raw-init]
//! [--random N] [--plans N] [--scenes N] [--batch N] [--opset N] [--json]`: exports a preset at its
//! initial (untrained) weights, for latency measurements where the weights do not matter (the
//! paper preset cannot be trained on this machine). Plans from it mean nothing.
//!
//! The batch norms first get the statistics of 8 rendered scenes (`tisa_exporter::calibrate`),
//! as a trained model's would be: with burn's initial statistics (mean 0, variance 1;
//! `--raw-init`) nothing normalises the backbones, the feature maps of ResNet-34 reach thousands,
//! and the decoder's cross-attention becomes so ill-conditioned that burn's own cached and
//! uncached evaluations differ by more than the 1e-4 logits tolerance (docs/parity.md), so the
//! export is refused. The export is then parity-checked like any other.

use std::path::PathBuf;
use tisa_exporter::calibrate::{calibrate_batch_norm, calibration_inputs};
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::ExportOptions;

/// Scenes the batch norms are calibrated on.
const CALIBRATION_SCENES: usize = 8;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let num = |flag: &str, default: u64| -> Result<u64, String> {
        value(flag)
            .map(|s| s.parse().map_err(|e| format!("{flag}: {e}")))
            .transpose()
            .map(|v| v.unwrap_or(default))
    };
    let flag = |f: &str| args.iter().any(|a| a == f);
    let preset = value("--preset").unwrap_or_else(|| "small".into());
    let out = PathBuf::from(value("--out").ok_or("--out DIR is required")?);
    let seed = num("--seed", 0)?;
    let p = tisa_trainer::Preset::load(&preset).map_err(|e| e.to_string())?;
    let started = std::time::Instant::now();
    let mut model =
        tisa_trainer::TisaPlanner::new(&p.model, &burn::tensor::Device::flex(), seed).map_err(|e| e.to_string())?;
    let calibration = if flag("--raw-init") {
        eprintln!("keeping the initial batch-norm statistics (mean 0, variance 1)");
        Vec::new()
    } else {
        let inputs = calibration_inputs(&p.model, CALIBRATION_SCENES).map_err(|e| e.to_string())?;
        let c = calibrate_batch_norm(&mut model, &inputs).map_err(|e| e.to_string())?;
        for b in &c {
            eprintln!(
                "calibrated {} batch norms of {} on {CALIBRATION_SCENES} scenes: max |features| {:.3e} → {:.3e}",
                b.layers, b.backbone, b.max_abs_before, b.max_abs_after
            );
        }
        c
    };
    let prepare_s = started.elapsed().as_secs_f64();
    let opts = ExportOptions {
        opset: num("--opset", 17)? as i64,
        parity: ParityOptions {
            random_cases: num("--random", 8)? as usize,
            plan_cases: num("--plans", 8)? as usize,
            batch: num("--batch", 8)? as usize,
            ..ParityOptions::default()
        },
        scene_cases: num("--scenes", 8)? as usize,
        progress: true,
        ort_lib: None,
    };
    let report = tisa_exporter::export_model(&model, &out, &opts).map_err(|e| e.to_string())?;
    let total_s = started.elapsed().as_secs_f64();
    for f in &report.files {
        eprintln!("  {:<18} {:>12} bytes", f.file, f.bytes);
    }
    let logits = report.manifest.parity.records.iter().filter(|f| f.is_logits());
    let encoder = report.manifest.parity.records.iter().filter(|f| !f.is_logits());
    let worst = |it: &mut dyn Iterator<Item = &tisa_core::manifest::ParityRecord>| {
        it.fold((0.0f64, 0.0f64), |(a, r), f| {
            (a.max(f.max_abs_diff), r.max(f.max_rel_diff))
        })
    };
    let (logits_abs, logits_rel) = worst(&mut logits.clone());
    let (encoder_abs, encoder_rel) = worst(&mut encoder.clone());
    eprintln!(
        "exported the untrained {preset} preset ({}) to {} in {total_s:.1} s (model and calibration {prepare_s:.1} s, export {:.1} s): logits max |Δ| {logits_abs:.2e} (rel {logits_rel:.2e}), encoder max |Δ| {encoder_abs:.2e} (rel {encoder_rel:.2e}), plans {}/{}",
        report.model_id,
        out.display(),
        report.timings.total_s,
        report.manifest.parity.plans_agreeing,
        report.manifest.parity.plans_compared
    );
    if flag("--json") {
        let files: Vec<_> = report
            .files
            .iter()
            .map(|f| serde_json::json!({"file": f.file, "bytes": f.bytes}))
            .collect();
        let cal: Vec<_> = calibration
            .iter()
            .map(|c| serde_json::json!({"backbone": c.backbone, "layers": c.layers, "max_abs_before": c.max_abs_before, "max_abs_after": c.max_abs_after}))
            .collect();
        println!(
            "{}",
            serde_json::json!({
                "preset": preset, "model_id": report.model_id, "parameters": report.parameters,
                "calibrated": !calibration.is_empty(), "calibration": cal, "files": files,
                "logits_max_abs_diff": logits_abs, "logits_max_rel_diff": logits_rel,
                "encoder_max_abs_diff": encoder_abs, "encoder_max_rel_diff": encoder_rel,
                "plans_agreeing": report.manifest.parity.plans_agreeing, "plans_compared": report.manifest.parity.plans_compared,
                "timings_s": {"prepare": prepare_s, "build": report.timings.build_s, "write": report.timings.write_s, "parity": report.timings.parity_s, "total": total_s},
            })
        );
    }
    Ok(())
}
