//! Real encoder inputs: scenes of the synthetic world (`tisa-scenes`), rendered with the
//! model's own BEV (and camera) settings, exactly as training sees them.

use crate::error::ExportError;
use tisa_core::ModelConfig;
use tisa_runtime::{EncoderInput, Tensor};
use tisa_scenes::shard::{scene_seed, Split};
use tisa_scenes::{build_example, generate, ExampleConfig};

/// `count` test-split scenes from `seed`, as encoder inputs in batches of `batch`.
pub fn scene_batches(
    cfg: &ModelConfig,
    count: usize,
    seed: u64,
    batch: usize,
) -> Result<Vec<EncoderInput>, ExportError> {
    let ex_cfg = ExampleConfig {
        seg_target: false,
        ..ExampleConfig::for_model(cfg)
    };
    let batch = batch.max(1);
    let mut out = Vec::new();
    let mut index = 0u64;
    while (index as usize) < count {
        let n = batch.min(count - index as usize);
        let (c, s) = (cfg.bev.channels(), cfg.bev.size);
        let mut bev = Vec::with_capacity(n * c * s * s);
        let mut status = Vec::with_capacity(n * 8);
        let mut camera = Vec::new();
        for _ in 0..n {
            let scene = generate(scene_seed(Split::Test, seed, index));
            let ex = build_example(&scene, &ex_cfg)
                .map_err(|e| ExportError::Parity(format!("cannot build scene {index} of seed {seed}: {e}")))?;
            if ex.bev.shape() != [c, s, s] {
                return Err(ExportError::Parity(format!(
                    "scene BEV has shape {:?}, the model takes {:?}",
                    ex.bev.shape(),
                    [c, s, s]
                )));
            }
            bev.extend_from_slice(&ex.bev.data);
            status.extend_from_slice(&ex.status.to_array());
            if let Some(img) = ex.camera {
                camera.extend_from_slice(&img.data);
            }
            index += 1;
        }
        let camera = match &cfg.camera {
            Some(cam) => Some(Tensor::new(vec![n, 3, cam.height, cam.width], camera).map_err(ExportError::Parity)?),
            None => None,
        };
        out.push(EncoderInput {
            lidar_bev: Tensor {
                shape: vec![n, c, s, s],
                data: bev,
            },
            camera,
            status: Tensor {
                shape: vec![n, 8],
                data: status,
            },
        });
    }
    Ok(out)
}
