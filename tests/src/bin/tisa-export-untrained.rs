//! `tisa-export-untrained --preset small|paper|tiny --out DIR [--seed S]`: exports a preset at
//! its initial (untrained) weights, for latency measurements where the weights do not matter
//! (the paper preset cannot be trained on this machine). Plans from it mean nothing.

use std::path::PathBuf;
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::ExportOptions;

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().collect();
    let value = |flag: &str| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let preset = value("--preset").unwrap_or_else(|| "small".into());
    let out = PathBuf::from(value("--out").ok_or("--out DIR is required")?);
    let seed: u64 = value("--seed")
        .map(|s| s.parse().map_err(|e| format!("--seed: {e}")))
        .transpose()?
        .unwrap_or(0);
    let p = tisa_trainer::Preset::builtin(&preset).map_err(|e| e.to_string())?;
    let model =
        tisa_trainer::TisaPlanner::new(&p.model, &burn::tensor::Device::flex(), seed).map_err(|e| e.to_string())?;
    let opts = ExportOptions {
        parity: ParityOptions {
            random_cases: 1,
            plan_cases: 1,
            batch: 1,
            ..ParityOptions::default()
        },
        scene_cases: 0,
        progress: true,
        ..ExportOptions::default()
    };
    let report = tisa_exporter::export_model(&model, &out, &opts).map_err(|e| e.to_string())?;
    eprintln!(
        "exported the untrained {preset} preset to {} in {:.1} s",
        out.display(),
        report.timings.total_s
    );
    Ok(())
}
