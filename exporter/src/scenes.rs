//! Real encoder inputs: scenes of the synthetic world (`tisa-scenes`), rendered with the
//! model's own BEV (and camera) settings, exactly as training sees them.

use crate::error::ExportError;
use crate::runtime::{Named, TensorF32};
use tisa_core::{LabelConfig, ModelConfig};
use tisa_scenes::camera::CameraRenderConfig;
use tisa_scenes::shard::{scene_seed, Split};
use tisa_scenes::{build_example, generate, ExampleConfig};

/// The example settings that match `cfg`.
pub fn example_config(cfg: &ModelConfig) -> ExampleConfig {
    ExampleConfig {
        bev: cfg.bev.clone(),
        horizon: cfg.horizon,
        labels: LabelConfig {
            dt: cfg.horizon.dt,
            ..LabelConfig::default()
        },
        seg_target: false,
        camera: cfg.camera.as_ref().map(|c| CameraRenderConfig {
            width: c.width,
            height: c.height,
            ..CameraRenderConfig::default()
        }),
        ..ExampleConfig::default()
    }
}

/// `count` test-split scenes from `seed`, as encoder inputs in batches of `batch`.
pub fn scene_batches(cfg: &ModelConfig, count: usize, seed: u64, batch: usize) -> Result<Vec<Named>, ExportError> {
    let ex_cfg = example_config(cfg);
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
        let mut named: Named = vec![(
            "lidar_bev".into(),
            TensorF32 {
                shape: vec![n, c, s, s],
                data: bev,
            },
        )];
        if let Some(cam) = &cfg.camera {
            let t = TensorF32::new(vec![n, 3, cam.height, cam.width], camera).map_err(ExportError::Parity)?;
            named.push(("camera".into(), t));
        }
        named.push((
            "status".into(),
            TensorF32 {
                shape: vec![n, 8],
                data: status,
            },
        ));
        out.push(named);
    }
    Ok(out)
}
