//! Export timing and file sizes of a preset with freshly initialised weights (no training run
//! needed): `cargo run --release -p tisa-exporter --example preset_export -- PRESET OUT [PLANS RANDOM SCENES [OPSET [calibrated|init]]]`.
//! `calibrated` (the default) gives the batch norms the statistics of rendered scenes first
//! (`tisa_exporter::calibrate`); `init` keeps burn's initial ones (mean 0, variance 1).

use burn::tensor::Device;
use std::process::ExitCode;
use std::time::Instant;
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::{export_model, ExportOptions};
use tisa_trainer::{Preset, TisaPlanner};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 2 {
        eprintln!("usage: preset_export PRESET OUT [PLANS RANDOM SCENES [OPSET [calibrated|init]]]");
        return ExitCode::FAILURE;
    }
    let num = |i: usize, d: usize| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let preset = match Preset::builtin(&args[0]) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let t = Instant::now();
    let mut model = match TisaPlanner::new(&preset.model, &Device::flex(), 0) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let calibrated = args.get(6).map(String::as_str) != Some("init");
    let mut calibration = serde_json::Value::Null;
    if calibrated {
        let r = tisa_exporter::calibrate::calibration_inputs(&preset.model, 8)
            .and_then(|x| tisa_exporter::calibrate::calibrate_batch_norm(&mut model, &x));
        match r {
            Ok(c) => {
                calibration = serde_json::json!(c
                    .iter()
                    .map(|c| serde_json::json!({"backbone": c.backbone, "layers": c.layers, "max_abs_before": c.max_abs_before, "max_abs_after": c.max_abs_after}))
                    .collect::<Vec<_>>())
            }
            Err(e) => {
                eprintln!("calibration: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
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
    match export_model(&model, std::path::Path::new(&args[1]), &opts) {
        Ok(r) => {
            let worst = r
                .manifest
                .parity
                .records
                .iter()
                .filter(|p| p.is_logits())
                .map(|p| p.max_abs_diff)
                .fold(0.0, f64::max);
            let enc = r
                .manifest
                .parity
                .records
                .iter()
                .filter(|p| !p.is_logits())
                .map(|p| p.max_abs_diff)
                .fold(0.0, f64::max);
            let enc_rel = r
                .manifest
                .parity
                .records
                .iter()
                .filter(|p| !p.is_logits())
                .map(|p| p.max_rel_diff)
                .fold(0.0, f64::max);
            let files: Vec<_> = r
                .files
                .iter()
                .map(|f| serde_json::json!({"file": f.file, "bytes": f.bytes}))
                .collect();
            println!(
                "{}",
                serde_json::json!({
                    "preset": args[0], "parameters": r.parameters, "files": files, "init_s": init_s,
                    "build_s": r.timings.build_s, "write_s": r.timings.write_s, "parity_s": r.timings.parity_s, "total_s": r.timings.total_s,
                    "calibrated": calibrated, "calibration": calibration,
                    "max_abs_diff_logits": worst, "max_abs_diff_encoder": enc, "max_rel_diff_encoder": enc_rel,
                    "plans_agreeing": r.manifest.parity.plans_agreeing, "plans_compared": r.manifest.parity.plans_compared,
                })
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
