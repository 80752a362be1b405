//! The tiny model every end-to-end test serves: trained for a few steps on the world's scenes
//! (tisa-scenes examples) with tisa-trainer, exported with tisa-exporter, once per test binary,
//! in the test process itself: the exporter's parity check and the server share the process's
//! one ONNX Runtime environment (`tisa-runtime`).

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::ExportOptions;
use tisa_scenes::example::{build_example, ExampleConfig};
use tisa_trainer::data::InMemory;
use tisa_trainer::train::{train, TrainOptions};
use tisa_trainer::Preset;

/// Steps of the fixture's training run: enough to move the weights off their init.
pub const TRAIN_STEPS: usize = 4;

static MODEL: OnceLock<PathBuf> = OnceLock::new();

/// The exported tiny model under `base` (trained and exported on first use).
pub fn model_dir(base: &Path) -> &'static Path {
    MODEL.get_or_init(|| {
        let root = base.join(format!("tisa-e2e-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("fixture dir");
        let out = root.join("model");
        let preset = Preset::builtin("tiny").expect("tiny preset");
        train_and_export(&preset, &root.join("run"), &out);
        out
    })
}

/// Trains `preset` for [`TRAIN_STEPS`] on the world's scenes into `run` and exports it into
/// `out` (with the export's parity check in tract and ONNX Runtime).
pub fn train_and_export(preset: &Preset, run: &Path, out: &Path) {
    let cfg = ExampleConfig {
        bev: preset.model.bev.clone(),
        horizon: preset.model.horizon,
        seg_target: true,
        ..Default::default()
    };
    let examples: Vec<_> = (0..24u64)
        .filter_map(|seed| build_example(&tisa_scenes::generate(seed), &cfg).ok())
        .collect();
    assert!(examples.len() >= 16, "only {} usable examples", examples.len());
    let opts = TrainOptions {
        steps: Some(TRAIN_STEPS),
        stop_after: None,
        watch: Default::default(),
        threads: Some(2),
    };
    train(run, preset, "e2e-scenes", Arc::new(InMemory(examples)), &opts).expect("train the fixture's model");
    let export = ExportOptions {
        parity: ParityOptions {
            random_cases: 2,
            plan_cases: 4,
            batch: 2,
            ..ParityOptions::default()
        },
        scene_cases: 2,
        ..ExportOptions::default()
    };
    tisa_exporter::export(run, out, &export).expect("export the tiny model");
    assert!(
        out.join("manifest.json").is_file(),
        "the export wrote no manifest to {}",
        out.display()
    );
}
