//! Test fixtures: a few generated scenes on disk and a `tiny` run trained briefly on them, for
//! the tests that need real scenes (preference sampling, DPO), and a run's weights as bytes.

use crate::checkpoint::load_model;
use crate::config::Preset;
use crate::data::ExampleSource;
use crate::model::TisaPlanner;
use crate::scenes_source::ScenesSource;
use crate::train::{train, TrainOptions};
use burn::store::ModuleSnapshot;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tisa_scenes::{GenConfig, Split};

pub struct TinyScenes {
    pub root: PathBuf,
    pub data: PathBuf,
    /// A `tiny` imitation run with one checkpoint.
    pub run: PathBuf,
    pub source: Arc<dyn ExampleSource>,
    pub preset: Preset,
}

/// 12 train scenes and a `tiny` run of 4 steps on them, under a fresh temp directory per `tag`.
pub fn tiny_run_on_scenes(tag: &str) -> TinyScenes {
    let root = std::env::temp_dir().join(format!("tisa-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let data = root.join("data");
    tisa_scenes::shard::generate_shards(&data, Split::Train, 12, 3, &GenConfig::default(), &|_| {})
        .expect("generating test scenes");
    let mut preset = Preset::builtin("tiny").expect("tiny preset");
    preset.train.steps = 4;
    preset.train.checkpoint_every = 4;
    preset.train.batch_size = 6;
    preset.train.lr = 3e-3;
    let source: Arc<dyn ExampleSource> =
        Arc::new(ScenesSource::open(&data, &preset.model).expect("opening test scenes"));
    let run = root.join("run");
    train(&run, &preset, "test scenes", source.clone(), &TrainOptions::default()).expect("training tiny");
    TinyScenes {
        root,
        data,
        run,
        source,
        preset,
    }
}

/// Every parameter and buffer of `run`'s latest checkpoint as (path, bytes), sorted by path:
/// two runs are bit-identical when these are equal.
pub fn weights(run: &Path) -> Vec<(String, Vec<u8>)> {
    let (_, model) = load_model(run).expect("loading the run's latest checkpoint");
    model_values(&model)
}

/// Every parameter and buffer of `model` as (path, bytes), sorted by path.
pub fn model_values(model: &TisaPlanner) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = model
        .collect(None, None, false)
        .into_iter()
        .map(|t| (t.name.clone(), t.to_bytes().expect("reading a tensor").to_vec()))
        .collect();
    out.sort();
    out
}
