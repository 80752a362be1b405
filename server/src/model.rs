//! A model directory: the manifest, checked, and the graph bytes, checked against its hashes.
//!
//! The names of every graph input and output follow the graph contract of
//! `docs/architecture.md`; [`GraphNames`] spells them once for the runtimes.

use std::path::{Path, PathBuf};
use tisa_core::manifest::{Dim, GraphFile, Manifest};

/// Why a model directory cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{0}")]
    Manifest(#[from] tisa_core::manifest::ManifestError),
    #[error("{file}: {message}")]
    Contract { file: String, message: String },
    #[error("model directory {0} does not exist")]
    MissingDir(String),
}

/// The tensor names of the three graphs, as the exporter writes them.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphNames {
    pub layers: usize,
    pub cross_attention: bool,
    pub camera: bool,
}

pub const LIDAR_BEV: &str = "lidar_bev";
pub const CAMERA: &str = "camera";
pub const STATUS: &str = "status";
pub const EGO_TOKEN: &str = "ego_token";
pub const STATE: &str = "state";
pub const STATES: &str = "states";
pub const LOGITS: &str = "logits";

impl GraphNames {
    pub fn from_manifest(m: &Manifest) -> GraphNames {
        GraphNames {
            layers: m.config.decoder_layers,
            cross_attention: m.config.cross_attention,
            camera: m.config.camera.is_some(),
        }
    }

    pub fn memory_key(i: usize) -> String {
        format!("memory.{i}.key")
    }
    pub fn memory_value(i: usize) -> String {
        format!("memory.{i}.value")
    }
    pub fn past_key(i: usize) -> String {
        format!("past_key_values.{i}.key")
    }
    pub fn past_value(i: usize) -> String {
        format!("past_key_values.{i}.value")
    }
    pub fn present_key(i: usize) -> String {
        format!("present.{i}.key")
    }
    pub fn present_value(i: usize) -> String {
        format!("present.{i}.value")
    }

    /// The memory tensors, key then value per layer (empty without cross-attention).
    pub fn memory(&self) -> Vec<String> {
        if !self.cross_attention {
            return Vec::new();
        }
        (0..self.layers)
            .flat_map(|i| [Self::memory_key(i), Self::memory_value(i)])
            .collect()
    }

    pub fn encoder_inputs(&self) -> Vec<String> {
        let mut v = vec![LIDAR_BEV.to_string()];
        if self.camera {
            v.push(CAMERA.to_string());
        }
        v.push(STATUS.to_string());
        v
    }

    pub fn encoder_outputs(&self) -> Vec<String> {
        let mut v = vec![EGO_TOKEN.to_string()];
        v.extend(self.memory());
        v
    }

    pub fn step_inputs(&self) -> Vec<String> {
        let mut v = vec![EGO_TOKEN.to_string(), STATE.to_string()];
        v.extend(self.memory());
        v.extend((0..self.layers).flat_map(|i| [Self::past_key(i), Self::past_value(i)]));
        v
    }

    pub fn step_outputs(&self) -> Vec<String> {
        let mut v = vec![LOGITS.to_string()];
        v.extend((0..self.layers).flat_map(|i| [Self::present_key(i), Self::present_value(i)]));
        v
    }

    pub fn full_inputs(&self) -> Vec<String> {
        let mut v = vec![EGO_TOKEN.to_string(), STATES.to_string()];
        v.extend(self.memory());
        v
    }

    pub fn full_outputs(&self) -> Vec<String> {
        vec![LOGITS.to_string()]
    }
}

/// A verified model directory, with the graph bytes read once.
#[derive(Debug, Clone)]
pub struct ModelFiles {
    pub dir: PathBuf,
    pub manifest: Manifest,
    /// The manifest as it is on disk, for `GET /v1/model`.
    pub manifest_json: serde_json::Value,
    pub names: GraphNames,
    pub encoder: Vec<u8>,
    pub step: Vec<u8>,
    pub decoder_full: Vec<u8>,
}

impl ModelFiles {
    /// Reads `dir/manifest.json`, checks it, and checks every graph file against its SHA-256 and
    /// the graph contract's tensor names. The error names the offending file.
    pub fn load(dir: &Path) -> Result<ModelFiles, ModelError> {
        if !dir.is_dir() {
            return Err(ModelError::MissingDir(dir.display().to_string()));
        }
        let manifest_path = dir.join("manifest.json");
        let manifest = Manifest::load(&manifest_path)?;
        let text =
            std::fs::read_to_string(&manifest_path).map_err(|source| tisa_core::manifest::ManifestError::Io {
                path: manifest_path.display().to_string(),
                source,
            })?;
        let manifest_json: serde_json::Value = serde_json::from_str(&text).map_err(|e| ModelError::Contract {
            file: manifest_path.display().to_string(),
            message: e.to_string(),
        })?;
        let names = GraphNames::from_manifest(&manifest);
        let g = &manifest.graphs;
        check_names(dir, &g.encoder, &names.encoder_inputs(), &names.encoder_outputs())?;
        check_names(dir, &g.step, &names.step_inputs(), &names.step_outputs())?;
        check_names(dir, &g.decoder_full, &names.full_inputs(), &names.full_outputs())?;
        let encoder = manifest.verify_file(dir, &g.encoder)?;
        let step = manifest.verify_file(dir, &g.step)?;
        let decoder_full = manifest.verify_file(dir, &g.decoder_full)?;
        Ok(ModelFiles {
            dir: dir.to_path_buf(),
            manifest,
            manifest_json,
            names,
            encoder,
            step,
            decoder_full,
        })
    }

    /// The fixed shape of an encoder input (without its batch axis), from the manifest.
    pub fn encoder_input_shape(&self, name: &str) -> Option<Vec<usize>> {
        let spec = self.manifest.graphs.encoder.inputs.iter().find(|s| s.name == name)?;
        spec.shape
            .iter()
            .skip(1)
            .map(|d| match d {
                Dim::Fixed(n) => Some(*n),
                Dim::Symbol(_) => None,
            })
            .collect()
    }

    pub fn model_id(&self) -> &str {
        &self.manifest.model_id
    }
}

fn check_names(dir: &Path, graph: &GraphFile, inputs: &[String], outputs: &[String]) -> Result<(), ModelError> {
    let file = dir.join(&graph.file).display().to_string();
    let missing = |want: &[String], have: &[tisa_core::manifest::TensorSpec], what: &str| -> Result<(), ModelError> {
        for w in want {
            if !have.iter().any(|s| &s.name == w) {
                return Err(ModelError::Contract {
                    file: file.clone(),
                    message: format!("the manifest lists no {what} named {w:?}"),
                });
            }
        }
        Ok(())
    };
    missing(inputs, &graph.inputs, "input")?;
    missing(outputs, &graph.outputs, "output")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_contract() {
        let n = GraphNames {
            layers: 2,
            cross_attention: true,
            camera: false,
        };
        assert_eq!(n.encoder_inputs(), ["lidar_bev", "status"]);
        assert_eq!(
            n.encoder_outputs(),
            [
                "ego_token",
                "memory.0.key",
                "memory.0.value",
                "memory.1.key",
                "memory.1.value"
            ]
        );
        assert_eq!(
            n.step_inputs()[6..],
            [
                "past_key_values.0.key",
                "past_key_values.0.value",
                "past_key_values.1.key",
                "past_key_values.1.value"
            ]
        );
        assert_eq!(
            n.step_outputs(),
            [
                "logits",
                "present.0.key",
                "present.0.value",
                "present.1.key",
                "present.1.value"
            ]
        );
        let no_cross = GraphNames {
            layers: 1,
            cross_attention: false,
            camera: true,
        };
        assert_eq!(no_cross.full_inputs(), ["ego_token", "states"]);
        assert_eq!(no_cross.encoder_inputs(), ["lidar_bev", "camera", "status"]);
    }

    use tisa_core::manifest::{config_hash, sha256_hex, Graphs, KinematicsSpec, Parity, TensorSpec, KINEMATIC_MODEL};
    use tisa_core::{
        ActionBins, BackboneConfig, BevConfig, Horizon, ModelConfig, VehicleParams, MANIFEST_FORMAT_VERSION,
    };

    fn spec(names: &[String]) -> Vec<TensorSpec> {
        names
            .iter()
            .map(|n| TensorSpec {
                name: n.clone(),
                shape: vec![Dim::Symbol("batch".into())],
                dtype: "f32".into(),
                normalization: None,
            })
            .collect()
    }

    /// A model directory whose graph files are arbitrary bytes with their true hashes.
    fn write_dir(dir: &Path) -> Manifest {
        let config = ModelConfig {
            preset: "unit".into(),
            d_model: 8,
            n_heads: 2,
            d_ffn: 16,
            bev: BevConfig {
                size: 8,
                resolution: 1.0,
                ..Default::default()
            },
            backbone: BackboneConfig {
                stem_channels: 4,
                stem_kernel: 3,
                stem_max_pool: false,
                stage_channels: vec![4],
                blocks_per_stage: vec![1],
            },
            camera: None,
            tisa: true,
            tisa_slots: 4,
            tisa_residual: true,
            decoder_layers: 1,
            cross_attention: true,
            map_segmentation: false,
            seg_classes: 4,
            detection: false,
            detection_queries: 0,
            horizon: Horizon::default(),
            state_scale: [1.0; 4],
            status_scale: [1.0; 8],
            status_only: false,
        };
        let names = GraphNames {
            layers: 1,
            cross_attention: true,
            camera: false,
        };
        std::fs::create_dir_all(dir).unwrap();
        let graph = |file: &str, inputs: Vec<String>, outputs: Vec<String>| {
            let bytes = format!("not really onnx: {file}").into_bytes();
            std::fs::write(dir.join(file), &bytes).unwrap();
            GraphFile {
                file: file.into(),
                sha256: sha256_hex(&bytes),
                inputs: spec(&inputs),
                outputs: spec(&outputs),
            }
        };
        let manifest = Manifest {
            format_version: MANIFEST_FORMAT_VERSION,
            model_id: "unit-model".into(),
            producer: "model.rs tests".into(),
            config_hash: config_hash(&config),
            horizon: config.horizon,
            config,
            actions: ActionBins::default(),
            kinematics: KinematicsSpec {
                model: KINEMATIC_MODEL.into(),
                vehicle: VehicleParams::default(),
            },
            opset: 17,
            graphs: Graphs {
                encoder: graph("encoder.onnx", names.encoder_inputs(), names.encoder_outputs()),
                step: graph("step.onnx", names.step_inputs(), names.step_outputs()),
                decoder_full: graph("decoder_full.onnx", names.full_inputs(), names.full_outputs()),
            },
            parity: Parity::default(),
        };
        std::fs::write(
            dir.join("manifest.json"),
            serde_json::to_string_pretty(&manifest).unwrap(),
        )
        .unwrap();
        manifest
    }

    #[test]
    fn files_are_checked_against_the_manifest_hashes() {
        let dir = std::env::temp_dir().join(format!("tisa-server-model-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut manifest = write_dir(&dir);
        let m = ModelFiles::load(&dir).unwrap();
        assert_eq!(m.model_id(), "unit-model");
        assert_eq!(m.manifest_json["model_id"], "unit-model");
        std::fs::write(dir.join("step.onnx"), b"tampered").unwrap();
        let e = ModelFiles::load(&dir).unwrap_err().to_string();
        assert!(e.contains("step.onnx") && e.contains("does not match"), "{e}");
        // A manifest that lacks a tensor of the contract is refused, naming the graph.
        manifest.graphs.step.outputs.retain(|s| s.name != "present.0.value");
        std::fs::write(dir.join("manifest.json"), serde_json::to_string(&manifest).unwrap()).unwrap();
        let e = ModelFiles::load(&dir).unwrap_err().to_string();
        assert!(e.contains("step.onnx") && e.contains("present.0.value"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_dir_is_named() {
        let e = ModelFiles::load(Path::new("/nonexistent/model")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/model"));
    }
}
