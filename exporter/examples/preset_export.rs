//! Export timing and file sizes of a preset with freshly initialised weights (no training run
//! needed): `cargo run --release -p tisa-exporter --example preset_export -- PRESET OUT [PLANS RANDOM SCENES [OPSET [calibrated|init]]]`.
//! `calibrated` (the default) gives the batch norms the statistics of rendered scenes first
//! (`tisa_exporter::calibrate`); `init` keeps burn's initial ones (mean 0, variance 1).

use burn::tensor::Device;
use std::process::ExitCode;
use std::time::Instant;
use tisa_core::manifest::ParityRecord;
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::{export_model, ExportOptions};
use tisa_trainer::{Preset, TisaPlanner};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: preset_export PRESET OUT [PLANS RANDOM SCENES [OPSET [calibrated|init]]]");
        return ExitCode::FAILURE;
    }
    match run(&args) {
        Ok(report) => {
            println!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Builds, calibrates and exports the preset; the figures as one JSON object.
fn run(args: &[String]) -> Result<serde_json::Value, String> {
    let num = |i: usize, d: usize| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let preset = Preset::builtin(&args[0]).map_err(|e| e.to_string())?;
    let t = Instant::now();
    let mut model = TisaPlanner::new(&preset.model, &Device::flex(), 0).map_err(|e| e.to_string())?;
    let calibrated = args.get(6).map(String::as_str) != Some("init");
    let calibration = if calibrated {
        calibrate(&preset, &mut model).map_err(|e| format!("calibration: {e}"))?
    } else {
        serde_json::Value::Null
    };
    let init_s = t.elapsed().as_secs_f64();
    let opts = ExportOptions {
        opset: num(5, 17) as i64,
        parity: ParityOptions {
            plan_cases: num(2, 100),
            random_cases: num(3, 16),
            batch: 25,
            seed: 0x7153a,
        },
        scene_cases: num(4, 16),
        progress: true,
        ort_lib: None,
    };
    let r = export_model(&model, std::path::Path::new(&args[1]), &opts).map_err(|e| e.to_string())?;
    let records = &r.manifest.parity.records;
    let worst = |logits: bool, diff: fn(&ParityRecord) -> f64| {
        records
            .iter()
            .filter(|p| p.is_logits() == logits)
            .map(diff)
            .fold(0.0, f64::max)
    };
    let files: Vec<_> = r
        .files
        .iter()
        .map(|f| serde_json::json!({"file": f.file, "bytes": f.bytes}))
        .collect();
    Ok(serde_json::json!({
        "preset": args[0], "parameters": r.parameters, "files": files, "init_s": init_s,
        "build_s": r.timings.build_s, "write_s": r.timings.write_s, "parity_s": r.timings.parity_s, "total_s": r.timings.total_s,
        "calibrated": calibrated, "calibration": calibration,
        "max_abs_diff_logits": worst(true, |p| p.max_abs_diff),
        "max_abs_diff_encoder": worst(false, |p| p.max_abs_diff),
        "max_rel_diff_encoder": worst(false, |p| p.max_rel_diff),
        "plans_agreeing": r.manifest.parity.plans_agreeing, "plans_compared": r.manifest.parity.plans_compared,
    }))
}

/// Gives the batch norms the statistics of 8 rendered scenes; what changed, per backbone.
fn calibrate(preset: &Preset, model: &mut TisaPlanner) -> Result<serde_json::Value, String> {
    let inputs = tisa_exporter::calibrate::calibration_inputs(&preset.model, 8).map_err(|e| e.to_string())?;
    let changes = tisa_exporter::calibrate::calibrate_batch_norm(model, &inputs).map_err(|e| e.to_string())?;
    Ok(serde_json::json!(changes
        .iter()
        .map(|c| serde_json::json!({"backbone": c.backbone, "layers": c.layers, "max_abs_before": c.max_abs_before, "max_abs_after": c.max_abs_after}))
        .collect::<Vec<_>>()))
}
