//! `exporter --checkpoint RUN --out DIR [--opset 17] [--ort-lib PATH]`: the newest checkpoint of
//! a training run as ONNX graphs and a manifest, parity-checked in tract and ONNX Runtime against
//! the burn model.

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::{export, ExportOptions};

#[derive(Parser, Debug)]
#[command(
    name = "exporter",
    version,
    about = "Export a TISA planner checkpoint to ONNX (encoder, step with KV cache, decoder_full) + manifest"
)]
struct Args {
    /// Training run directory (trainer's --out).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Output directory for encoder.onnx, step.onnx, decoder_full.onnx, manifest.json.
    #[arg(long)]
    out: PathBuf,
    /// ONNX opset (11..=21; LayerNormalization is decomposed below 17).
    #[arg(long, default_value_t = 17)]
    opset: i64,
    /// Random cases for the graph-by-graph parity check.
    #[arg(long, default_value_t = 16)]
    random_cases: usize,
    /// Random scenes whose greedy plans must agree in burn, tract and onnxruntime.
    #[arg(long, default_value_t = 100)]
    plans: usize,
    /// Real test scenes (tisa-scenes) for parity and plans.
    #[arg(long, default_value_t = 16)]
    scenes: usize,
    /// Cases per runtime call.
    #[arg(long, default_value_t = 25)]
    batch: usize,
    /// Seed of the parity inputs.
    #[arg(long, default_value_t = 0x7153a)]
    seed: u64,
    /// The ONNX Runtime shared library for the parity check (else `ORT_DYLIB_PATH`, else a
    /// `.venv` at or above the working directory), as the server's `--ort-lib`.
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let opts = ExportOptions {
        opset: args.opset,
        parity: ParityOptions {
            random_cases: args.random_cases,
            plan_cases: args.plans,
            batch: args.batch,
            seed: args.seed,
        },
        scene_cases: args.scenes,
        progress: !args.quiet,
        ort_lib: args.ort_lib.clone(),
    };
    match export(&args.checkpoint, &args.out, &opts) {
        Ok(r) => {
            for f in &r.files {
                println!("{:<18} {:>12} bytes  sha256 {}", f.file, f.bytes, f.sha256);
            }
            let worst = r
                .manifest
                .parity
                .records
                .iter()
                .filter(|p| p.graph != "encoder")
                .map(|p| p.max_abs_diff)
                .fold(0.0, f64::max);
            println!(
                "model {} opset {}: {} parameters; max |Δ logits| {:.2e}; plans agreeing {}/{}; {:.1}s (load {:.1}s, build {:.2}s, write {:.2}s, parity {:.1}s)",
                r.model_id,
                r.opset,
                r.parameters,
                worst,
                r.manifest.parity.plans_agreeing,
                r.manifest.parity.plans_compared,
                r.timings.total_s,
                r.timings.load_s,
                r.timings.build_s,
                r.timings.write_s,
                r.timings.parity_s
            );
            if args.json {
                let files: Vec<_> = r
                    .files
                    .iter()
                    .map(|f| serde_json::json!({"file": f.file, "bytes": f.bytes, "sha256": f.sha256}))
                    .collect();
                let j = serde_json::json!({
                    "ok": true,
                    "out": r.out_dir.display().to_string(),
                    "model_id": r.model_id,
                    "opset": r.opset,
                    "parameters": r.parameters,
                    "files": files,
                    "max_abs_diff_logits": worst,
                    "plans_agreeing": r.manifest.parity.plans_agreeing,
                    "plans_compared": r.manifest.parity.plans_compared,
                    "parity": r.manifest.parity.records,
                    "timings_s": {"load": r.timings.load_s, "build": r.timings.build_s, "write": r.timings.write_s, "parity": r.timings.parity_s, "total": r.timings.total_s},
                });
                println!("{j}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("exporter: error: {e}");
            if args.json {
                println!("{}", serde_json::json!({"ok": false, "error": e.to_string()}));
            }
            ExitCode::FAILURE
        }
    }
}
