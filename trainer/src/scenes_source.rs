//! Examples from a `tisa-scenes` dataset directory (`scenes generate --out DIR ...`): scenes are
//! read from the checksummed shards and their sensors rendered on demand, with the BEV,
//! horizon, segmentation and camera settings of the model config.

use crate::data::{DataError, ExampleSource};
use std::path::Path;
use tisa_core::example::Example;
use tisa_core::{LabelConfig, ModelConfig};
use tisa_scenes::camera::CameraRenderConfig;
use tisa_scenes::{build_example, Dataset, ExampleConfig, Scene};

pub struct ScenesSource {
    dataset: Dataset,
    config: ExampleConfig,
}

/// The example settings that give the inputs `model` takes.
pub fn example_config(model: &ModelConfig) -> ExampleConfig {
    let camera = model.camera.as_ref().map(|c| CameraRenderConfig {
        width: c.width,
        height: c.height,
        ..Default::default()
    });
    ExampleConfig {
        bev: model.bev.clone(),
        horizon: model.horizon,
        labels: LabelConfig {
            dt: model.horizon.dt,
            ..LabelConfig::default()
        },
        seg_target: model.map_segmentation,
        camera,
        sensors: !model.status_only,
        ..ExampleConfig::default()
    }
}

impl ScenesSource {
    pub fn open(dir: &Path, model: &ModelConfig) -> Result<ScenesSource, DataError> {
        let dataset = Dataset::open(dir).map_err(|e| DataError::Source(e.to_string()))?;
        let config = example_config(model);
        config.validate().map_err(|e| DataError::Source(e.to_string()))?;
        Ok(ScenesSource { dataset, config })
    }

    pub fn dataset(&self) -> &Dataset {
        &self.dataset
    }

    pub fn example_config(&self) -> &ExampleConfig {
        &self.config
    }

    pub fn read_scene(&self, index: usize) -> Result<Scene, DataError> {
        self.dataset.get(index).map_err(|e| DataError::Example {
            index,
            message: e.to_string(),
        })
    }
}

impl ExampleSource for ScenesSource {
    fn len(&self) -> usize {
        self.dataset.len()
    }

    fn example(&self, index: usize) -> Result<Example, DataError> {
        let scene = self.read_scene(index)?;
        build_example(&scene, &self.config).map_err(|e| DataError::Example {
            index,
            message: e.to_string(),
        })
    }

    fn scene(&self, index: usize) -> Result<Option<Scene>, DataError> {
        self.read_scene(index).map(Some)
    }
}
