//! `exporter-plans --model DIR --scenes N --out DUMP`: greedy plans of an exported model on real
//! test scenes, in tract and onnxruntime, written with their inputs for an independent replay
//! (`exporter/python/check_model.py`).

use clap::Parser;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "exporter-plans",
    version,
    about = "Dump greedy plans of an exported TISA model (tract and onnxruntime) with their inputs"
)]
struct Args {
    /// Directory with manifest.json and the graphs.
    #[arg(long)]
    model: PathBuf,
    /// Number of test scenes.
    #[arg(long, default_value_t = 4)]
    scenes: usize,
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Output directory (plans.json and the raw inputs).
    #[arg(long)]
    out: PathBuf,
}

fn main() -> ExitCode {
    let a = Args::parse();
    match tisa_exporter::plan_dump::dump_plans(&a.model, a.scenes, a.seed, &a.out) {
        Ok(d) => {
            let agree = d.tract == d.onnxruntime;
            println!(
                "{} scenes planned by {}; tract and onnxruntime agree: {agree}",
                d.scenes, d.model_id
            );
            if agree {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(e) => {
            eprintln!("exporter-plans: error: {e}");
            ExitCode::FAILURE
        }
    }
}
