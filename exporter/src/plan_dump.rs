//! Greedy plans of an exported model on real scenes, in tract and ONNX Runtime, written with the
//! inputs that produced them, so that an independent reader (`exporter/python/check_model.py`,
//! Python onnxruntime) can replay the same plan loop and compare.
//!
//! Files in the output directory: `plans.json` (shapes, action indices per runtime) and one raw
//! little-endian f32 file per encoder input (`lidar_bev.f32`, `status.f32`, maybe `camera.f32`).

use crate::error::ExportError;
use crate::parity::{greedy_plans, ServedRuntimes};
use crate::scenes::scene_batches;
use serde::Serialize;
use std::path::Path;
use tisa_runtime::ModelFiles;

#[derive(Debug, Clone, Serialize)]
pub struct DumpedInput {
    pub name: String,
    pub file: String,
    pub shape: Vec<usize>,
}

/// What `plans.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct PlanDump {
    pub model_id: String,
    pub scenes: usize,
    pub seed: u64,
    pub inputs: Vec<DumpedInput>,
    /// Action indices [scene][step] per runtime.
    pub tract: Vec<Vec<usize>>,
    pub onnxruntime: Vec<Vec<usize>>,
}

/// Plans `scenes` test scenes with the model in `model_dir` and writes them into `out_dir`.
pub fn dump_plans(model_dir: &Path, scenes: usize, seed: u64, out_dir: &Path) -> Result<PlanDump, ExportError> {
    let model = ModelFiles::load(model_dir)?;
    let m = &model.manifest;
    let batches = scene_batches(&m.config, scenes, seed, scenes.max(1))?;
    let inputs = batches
        .into_iter()
        .next()
        .ok_or_else(|| ExportError::Parity("no scenes asked for".into()))?;
    let served = ServedRuntimes::load(&model.graphs(), None)?;
    let pt = greedy_plans(&served.tract, &m.config, &inputs)?;
    let po = greedy_plans(&served.ort, &m.config, &inputs)?;
    std::fs::create_dir_all(out_dir).map_err(|e| ExportError::io(out_dir, e))?;
    let mut dumped = Vec::new();
    let named = [
        (tisa_core::graph::LIDAR_BEV, Some(&inputs.lidar_bev)),
        (tisa_core::graph::CAMERA, inputs.camera.as_ref()),
        (tisa_core::graph::STATUS, Some(&inputs.status)),
    ];
    for (name, t) in named.iter().filter_map(|(n, t)| t.map(|t| (*n, t))) {
        let file = format!("{name}.f32");
        let bytes: Vec<u8> = t.data.iter().flat_map(|v| v.to_le_bytes()).collect();
        let path = out_dir.join(&file);
        std::fs::write(&path, bytes).map_err(|e| ExportError::io(&path, e))?;
        dumped.push(DumpedInput {
            name: name.to_string(),
            file,
            shape: t.shape.clone(),
        });
    }
    let dump = PlanDump {
        model_id: m.model_id.clone(),
        scenes,
        seed,
        inputs: dumped,
        tract: pt.actions,
        onnxruntime: po.actions,
    };
    let path = out_dir.join("plans.json");
    let text = serde_json::to_string_pretty(&dump).map_err(|e| ExportError::Config(e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|e| ExportError::io(&path, e))?;
    Ok(dump)
}
