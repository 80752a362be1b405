//! A model directory: the manifest, checked, and the graph bytes, checked against its hashes and
//! against the graph contract (`tisa_core::graph`) of the manifest's config.

use crate::runtime::GraphBytes;
use std::path::{Path, PathBuf};
use tisa_core::graph::GraphContract;
use tisa_core::manifest::{GraphFile, Manifest, ManifestError};

/// Why a model directory cannot be served.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{0}")]
    Manifest(#[from] ManifestError),
    #[error("{file}: {message}")]
    Contract { file: String, message: String },
    #[error("model directory {0} does not exist")]
    MissingDir(String),
}

/// A verified model directory, with the graph bytes read once.
#[derive(Debug, Clone)]
pub struct ModelFiles {
    pub dir: PathBuf,
    pub manifest: Manifest,
    /// The manifest as it is on disk (the server's `GET /v1/model` answers it).
    pub manifest_json: serde_json::Value,
    pub encoder: Vec<u8>,
    pub step: Vec<u8>,
    pub decoder_full: Vec<u8>,
}

impl ModelFiles {
    /// Reads `dir/manifest.json`, checks it, checks each graph's description against the
    /// contract and each graph file against its SHA-256. The error names the offending file.
    pub fn load(dir: &Path) -> Result<ModelFiles, ModelError> {
        if !dir.is_dir() {
            return Err(ModelError::MissingDir(dir.display().to_string()));
        }
        let manifest_path = dir.join(tisa_core::graph::MANIFEST_FILE);
        let manifest = Manifest::load(&manifest_path)?;
        let text = std::fs::read_to_string(&manifest_path).map_err(|source| ManifestError::Io {
            path: manifest_path.display().to_string(),
            source,
        })?;
        let manifest_json: serde_json::Value = serde_json::from_str(&text).map_err(|e| ModelError::Contract {
            file: manifest_path.display().to_string(),
            message: e.to_string(),
        })?;
        let g = &manifest.graphs;
        let [encoder, step, decoder_full] = GraphContract::all(&manifest.config);
        for (contract, described) in [
            (&encoder, &g.encoder),
            (&step, &g.step),
            (&decoder_full, &g.decoder_full),
        ] {
            check_contract(dir, contract, described)?;
        }
        Ok(ModelFiles {
            dir: dir.to_path_buf(),
            encoder: manifest.verify_file(dir, &g.encoder)?,
            step: manifest.verify_file(dir, &g.step)?,
            decoder_full: manifest.verify_file(dir, &g.decoder_full)?,
            manifest,
            manifest_json,
        })
    }

    /// The graphs as the runtimes load them.
    pub fn graphs(&self) -> GraphBytes<'_> {
        GraphBytes {
            config: &self.manifest.config,
            encoder: &self.encoder,
            step: &self.step,
            decoder_full: &self.decoder_full,
        }
    }

    pub fn model_id(&self) -> &str {
        &self.manifest.model_id
    }
}

fn check_contract(dir: &Path, contract: &GraphContract, described: &GraphFile) -> Result<(), ModelError> {
    contract.check(described).map_err(|message| ModelError::Contract {
        file: dir.join(&described.file).display().to_string(),
        message,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::manifest::{config_hash, sha256_hex, Graphs, KinematicsSpec, Parity, KINEMATIC_MODEL};
    use tisa_core::{ActionBins, ModelConfig, VehicleParams, MANIFEST_FORMAT_VERSION};

    /// The shipped model's config (its graphs are not needed here).
    fn shipped_config() -> ModelConfig {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default");
        Manifest::load(&dir.join("manifest.json"))
            .expect("the shipped manifest")
            .config
    }

    /// A model directory whose graph files are arbitrary bytes with their true hashes.
    fn write_dir(dir: &Path) -> Manifest {
        let config = shipped_config();
        std::fs::create_dir_all(dir).unwrap();
        let graph = |contract: GraphContract| {
            let bytes = format!("not really onnx: {}", contract.file).into_bytes();
            std::fs::write(dir.join(contract.file), &bytes).unwrap();
            GraphFile {
                file: contract.file.into(),
                sha256: sha256_hex(&bytes),
                inputs: contract.inputs.iter().map(|t| t.spec()).collect(),
                outputs: contract.outputs.iter().map(|t| t.spec()).collect(),
            }
        };
        let manifest = Manifest {
            format_version: MANIFEST_FORMAT_VERSION,
            model_id: "unit-model".into(),
            producer: "model_dir.rs tests".into(),
            config_hash: config_hash(&config),
            horizon: config.horizon,
            actions: ActionBins::default(),
            kinematics: KinematicsSpec {
                model: KINEMATIC_MODEL.into(),
                vehicle: VehicleParams::default(),
            },
            opset: 17,
            graphs: Graphs {
                encoder: graph(GraphContract::encoder(&config)),
                step: graph(GraphContract::step(&config)),
                decoder_full: graph(GraphContract::decoder_full(&config)),
            },
            parity: Parity::default(),
            config,
        };
        std::fs::write(
            dir.join("manifest.json"),
            serde_json::to_string_pretty(&manifest).unwrap(),
        )
        .unwrap();
        manifest
    }

    #[test]
    fn files_are_checked_against_the_manifest_hashes_and_the_contract() {
        let dir = std::env::temp_dir().join(format!("tisa-runtime-model-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut manifest = write_dir(&dir);
        let m = ModelFiles::load(&dir).unwrap();
        assert_eq!(m.model_id(), "unit-model");
        assert_eq!(m.manifest_json["model_id"], "unit-model");
        assert_eq!(m.graphs().step, m.step.as_slice());
        std::fs::write(dir.join("step.onnx"), b"tampered").unwrap();
        let e = ModelFiles::load(&dir).unwrap_err().to_string();
        assert!(e.contains("step.onnx") && e.contains("does not match"), "{e}");
        // A manifest that lacks a tensor of the contract is refused, naming the graph.
        manifest.graphs.step.outputs.retain(|s| s.name != "present.0.value");
        std::fs::write(dir.join("manifest.json"), serde_json::to_string(&manifest).unwrap()).unwrap();
        let e = ModelFiles::load(&dir).unwrap_err().to_string();
        assert!(e.contains("step.onnx") && e.contains("outputs"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_dir_is_named() {
        let e = ModelFiles::load(Path::new("/nonexistent/model")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/model"));
    }
}
