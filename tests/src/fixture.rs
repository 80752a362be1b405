//! The tiny model every end-to-end test serves: trained for a few steps on the world's scenes
//! (tisa-scenes examples) with tisa-trainer, exported with tisa-exporter, once per test binary.
//!
//! Training and export run in a child process of the test binary (the test [`CHILD_TEST`],
//! which does nothing unless [`OUT_ENV`] is set): ONNX Runtime allows one environment per
//! process and the exporter's parity check makes its own, so the process that serves with ORT
//! must not also be the one that exported.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, OnceLock};
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::ExportOptions;
use tisa_scenes::example::{build_example, ExampleConfig};
use tisa_trainer::data::InMemory;
use tisa_trainer::train::{train, TrainOptions};
use tisa_trainer::Preset;

/// The test every e2e binary defines that runs [`child_main`].
pub const CHILD_TEST: &str = "fixture_child";
/// The model directory the child writes.
pub const OUT_ENV: &str = "TISA_E2E_FIXTURE_OUT";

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
        let exe = std::env::current_exe().expect("the test binary");
        let status = Command::new(exe)
            .args(["--exact", CHILD_TEST, "--nocapture", "--test-threads", "1"])
            .env(OUT_ENV, &out)
            .status()
            .expect("run the fixture child");
        assert!(status.success(), "the fixture child failed: {status}");
        assert!(
            out.join("manifest.json").is_file(),
            "the fixture child wrote no model to {}",
            out.display()
        );
        out
    })
}

/// In the child: train and export into `$TISA_E2E_FIXTURE_OUT`; elsewhere: nothing.
pub fn child_main() {
    let Some(out) = std::env::var_os(OUT_ENV).map(PathBuf::from) else {
        return;
    };
    let root = out.parent().expect("the model dir has a parent").to_path_buf();
    let preset = Preset::builtin("tiny").expect("tiny preset");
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
    let run = root.join("run");
    let opts = TrainOptions {
        steps: Some(TRAIN_STEPS),
        stop_after: None,
        progress: false,
        threads: Some(2),
    };
    train(&run, &preset, "e2e-scenes", Arc::new(InMemory(examples)), &opts).expect("train the tiny model");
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
    tisa_exporter::export(&run, &out, &export).expect("export the tiny model");
}
