//! Examples from a `tisa-scenes` dataset directory (`scenes generate --out DIR ...`): scenes are
//! read from the checksummed shards and their sensors rendered on demand, with the BEV,
//! horizon, segmentation and camera settings of the model config.

use crate::data::{DataError, ExampleSource};
use std::path::Path;
use tisa_core::example::Example;
use tisa_core::ModelConfig;
use tisa_scenes::{build_example, Dataset, ExampleConfig, Scene};

pub struct ScenesSource {
    dataset: Dataset,
    config: ExampleConfig,
}

impl ScenesSource {
    pub fn open(dir: &Path, model: &ModelConfig) -> Result<ScenesSource, DataError> {
        let dataset = Dataset::open(dir).map_err(|e| DataError::Source(e.to_string()))?;
        let config = ExampleConfig::for_model(model);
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

#[cfg(test)]
mod tests {
    use crate::config::Preset;
    use tisa_scenes::example::lidar_bev;
    use tisa_scenes::ExampleConfig;

    fn model(preset: &str) -> tisa_core::ModelConfig {
        Preset::load(preset).unwrap().model
    }

    #[test]
    fn a_model_renders_what_it_sees_the_past_sweep_included_and_nothing_for_status_only() {
        let scene = tisa_scenes::generate(1);
        let plain = ExampleConfig::for_model(&model("tiny"));
        assert!(plain.sensors && plain.bev.past_sweep.is_none());
        assert!(lidar_bev(&scene, &plain).data.iter().any(|&v| v > 0.0));

        let past = model(concat!(env!("CARGO_MANIFEST_DIR"), "/presets/study/small-past.json"));
        let with_past = ExampleConfig::for_model(&past);
        assert_eq!(with_past.bev.past_sweep, Some(0.5));
        let bev = lidar_bev(&scene, &with_past);
        assert_eq!(bev.channels, past.bev.channels());
        assert_eq!(
            bev.channels,
            plain.bev.channels() + 1,
            "the past sweep is one more channel"
        );

        let status_only = ExampleConfig::for_model(&model("ego-mlp"));
        assert!(!status_only.sensors);
        assert!(lidar_bev(&scene, &status_only).data.iter().all(|&v| v == 0.0));
    }
}
