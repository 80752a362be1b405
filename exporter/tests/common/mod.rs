//! Test support: a tiny training run (2 optimiser steps on the trainer's synthetic examples),
//! made once per test binary, and scratch directories.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};
use tisa_exporter::parity::ParityOptions;
use tisa_exporter::ExportOptions;
use tisa_trainer::data::InMemory;
use tisa_trainer::train::{train, TrainOptions};
use tisa_trainer::Preset;

/// A fresh, empty scratch directory under the system temp dir.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tisa-exporter-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Trains `preset` for `steps` optimiser steps on the trainer's synthetic examples.
pub fn train_run(dir: &Path, preset: &str, steps: usize) {
    let mut preset = Preset::builtin(preset).expect("preset");
    preset.train.batch_size = 4;
    preset.train.threads = 1;
    let examples = tisa_trainer::synthetic::examples(&preset.model, 11, 32);
    let opts = TrainOptions {
        steps: Some(steps),
        stop_after: None,
        watch: Default::default(),
        threads: Some(1),
    };
    train(dir, &preset, "synthetic", Arc::new(InMemory(examples)), &opts).expect("training the tiny run");
}

/// The tiny run (trained once, shared by the tests of one binary).
pub fn tiny_run() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let dir = scratch("tiny-run");
        train_run(&dir, "tiny", 2);
        dir
    })
}

/// A copy of the tiny run that a test may damage.
pub fn tiny_run_copy(name: &str) -> PathBuf {
    let dst = scratch(name);
    copy_dir(tiny_run(), &dst);
    dst
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).expect("mkdir");
    for e in std::fs::read_dir(src).expect("read_dir") {
        let e = e.expect("entry");
        let to = dst.join(e.file_name());
        if e.file_type().expect("type").is_dir() {
            copy_dir(&e.path(), &to);
        } else {
            std::fs::copy(e.path(), &to).expect("copy");
        }
    }
}

/// Parity settings small enough for tests, still covering plans and real scenes.
pub fn quick_options(opset: i64) -> ExportOptions {
    ExportOptions {
        opset,
        parity: ParityOptions {
            random_cases: 4,
            plan_cases: 8,
            batch: 8,
            seed: 5,
        },
        scene_cases: 4,
        progress: false,
        ort_lib: None,
    }
}
