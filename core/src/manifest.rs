//! The model manifest: what the exporter writes beside the ONNX graphs and the server reads.
//!
//! It carries everything needed to run a plan without the trainer: the model config, the action
//! bins, the kinematic constants, the horizon, the input specs with their normalisation, the
//! graph files with their SHA-256, and the parity figures measured at export.

use crate::actions::ActionBins;
use crate::bev::BevConfig;
use crate::trajectory::Horizon;
use crate::vehicle::VehicleParams;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// Bumped whenever a field changes meaning; a reader refuses other versions.
pub const MANIFEST_FORMAT_VERSION: u32 = 1;

/// A ResNet-style backbone: a stride-2 stem convolution (`stem_kernel` × `stem_kernel`, then
/// BN + ReLU, then optionally a 3×3 stride-2 max-pool), then stages of basic blocks. The first
/// block of each stage has stride 2, except the first stage's when the stem pools (as ResNet).
/// ResNet-34: `stem_kernel = 7`, `stem_max_pool = true`, `stage_channels = [64, 128, 256, 512]`,
/// `blocks_per_stage = [3, 4, 6, 3]`: stride 32.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BackboneConfig {
    pub stem_channels: usize,
    pub stem_kernel: usize,
    pub stem_max_pool: bool,
    pub stage_channels: Vec<usize>,
    pub blocks_per_stage: Vec<usize>,
}

impl BackboneConfig {
    /// ResNet-34's layout (a 7×7 stem with max-pool, then 3, 4, 6 and 3 blocks) at the given
    /// stage widths, the stem as wide as the first stage.
    pub fn resnet34_layout(stage_channels: [usize; 4]) -> BackboneConfig {
        BackboneConfig {
            stem_channels: stage_channels[0],
            stem_kernel: 7,
            stem_max_pool: true,
            stage_channels: stage_channels.to_vec(),
            blocks_per_stage: vec![3, 4, 6, 3],
        }
    }

    /// The stride of the first block of stage `s`.
    pub fn stage_stride(&self, s: usize) -> usize {
        if s == 0 && self.stem_max_pool {
            1
        } else {
            2
        }
    }

    /// Total downsampling factor of the backbone.
    pub fn stride(&self) -> usize {
        let stem = if self.stem_max_pool { 4 } else { 2 };
        stem * (0..self.stage_channels.len())
            .map(|s| self.stage_stride(s))
            .product::<usize>()
    }

    /// Channels of the output feature map.
    pub fn out_channels(&self) -> usize {
        *self.stage_channels.last().unwrap_or(&self.stem_channels)
    }
}

/// The optional camera input: three front views cropped and concatenated, RGB in [0, 1].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraConfig {
    pub width: usize,
    pub height: usize,
    pub backbone: BackboneConfig,
}

/// The shape of the model: every switch the paper ablates is a field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    pub preset: String,
    pub d_model: usize,
    pub n_heads: usize,
    pub d_ffn: usize,
    pub bev: BevConfig,
    pub backbone: BackboneConfig,
    #[serde(default)]
    pub camera: Option<CameraConfig>,
    /// TISA on (paper) or off (the ablation baseline: the prospective token goes straight on).
    pub tisa: bool,
    pub tisa_slots: usize,
    /// TISA as a pre-norm residual block, Ego_{t+k} = p_k + out(MHA(query(norm(p_k)), K, V)),
    /// the same reading of "Attn" as the ego query's block (paper Eq. 4). False: the literal
    /// Ego_{t+k} = out(MHA(…)) with no residual, which squeezes the token through m value slots
    /// (docs/results.md: it trains worse than TISA off). Absent in configs written before it.
    #[serde(default, skip_serializing_if = "is_false")]
    pub tisa_residual: bool,
    pub decoder_layers: usize,
    /// Whether each decoder layer cross-attends the BEV tokens Env_t.
    pub cross_attention: bool,
    pub map_segmentation: bool,
    pub seg_classes: usize,
    pub detection: bool,
    pub detection_queries: usize,
    pub horizon: Horizon,
    /// Divisors applied to (x, y, v, θ) before the state embedding.
    pub state_scale: [f32; 4],
    /// Divisors applied to the status vector (command one-hot, velocity, acceleration).
    pub status_scale: [f32; 8],
    /// The ego-status baseline: no sensors reach the model; Env_t is the learned positional
    /// tokens alone, so the plan is a function of the status vector (and the same decoder).
    /// Absent in configs written before it.
    #[serde(default, skip_serializing_if = "is_false")]
    pub status_only: bool,
}

impl ModelConfig {
    pub fn d_head(&self) -> usize {
        self.d_model / self.n_heads
    }

    /// BEV tokens: the backbone's output grid.
    pub fn bev_tokens(&self) -> usize {
        let side = self.bev.size / self.backbone.stride();
        side * side
    }

    pub fn camera_tokens(&self) -> usize {
        self.camera
            .as_ref()
            .map(|c| (c.width / c.backbone.stride()) * (c.height / c.backbone.stride()))
            .unwrap_or(0)
    }

    /// Tokens of Env_t (what the decoder cross-attends).
    pub fn env_tokens(&self) -> usize {
        self.bev_tokens() + self.camera_tokens()
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return Err(format!(
                "d_model {} must be a multiple of n_heads {}",
                self.d_model, self.n_heads
            ));
        }
        if self.backbone.stage_channels.len() != self.backbone.blocks_per_stage.len() {
            return Err("backbone.stage_channels and backbone.blocks_per_stage differ in length".into());
        }
        if !self.bev.size.is_multiple_of(self.backbone.stride()) {
            return Err(format!(
                "bev.size {} is not a multiple of the backbone stride {}",
                self.bev.size,
                self.backbone.stride()
            ));
        }
        let seg_kinds = [crate::example::SEG_CLASSES, crate::example::SEG_CLASSES_WITH_MOTION];
        if self.map_segmentation && !seg_kinds.contains(&self.seg_classes) {
            return Err(format!(
                "seg_classes is {}: the segmentation target has {} classes, or {} with moving road users apart",
                self.seg_classes, seg_kinds[0], seg_kinds[1]
            ));
        }
        if self.tisa && self.tisa_slots == 0 {
            return Err("tisa_slots must be positive when TISA is on".into());
        }
        if self.decoder_layers == 0 || self.horizon.steps == 0 {
            return Err("decoder_layers and horizon.steps must be positive".into());
        }
        if self.status_only && (self.map_segmentation || self.detection || self.camera.is_some()) {
            return Err("a status-only model has no sensors: no map segmentation, detection or camera".into());
        }
        self.bev.validate()
    }
}

/// A tensor's axis: a fixed size or a named symbol (`batch`, `past_sequence_length`, …).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Dim {
    Fixed(usize),
    Symbol(String),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<Dim>,
    pub dtype: String,
    /// How a caller prepares the values (units, ranges); the graph does the scaling itself.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normalization: Option<String>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraphFile {
    pub file: String,
    pub sha256: String,
    pub inputs: Vec<TensorSpec>,
    pub outputs: Vec<TensorSpec>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Graphs {
    pub encoder: GraphFile,
    pub step: GraphFile,
    pub decoder_full: GraphFile,
}

/// One parity measurement: a graph run in a runtime against the burn model. What each figure
/// means is written beside the records, in [`Parity::measures`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParityRecord {
    pub graph: String,
    pub runtime: String,
    /// `random` or `scenes`.
    pub inputs: String,
    pub cases: usize,
    /// The largest |runtime − reference| over every output value and case.
    pub max_abs_diff: f64,
    /// The largest |reference| over the same values.
    pub max_abs_reference: f64,
    /// max |Δ| / max |reference| of each output tensor, the largest over tensors and batches.
    pub max_rel_diff: f64,
}

impl ParityRecord {
    /// Whether the record is over logits (every graph but the encoder, whose outputs are
    /// features held to a relative bound).
    pub fn is_logits(&self) -> bool {
        self.graph != "encoder"
    }
}

/// The bounds the exporter held every record to (keys in the order the exporter has always
/// written them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ParityCriteria {
    pub encoder_max_rel_diff: f64,
    /// What greedy plans must share across runtimes.
    pub greedy_plans: String,
    pub logits_max_abs_diff: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Parity {
    pub records: Vec<ParityRecord>,
    /// Greedy plans whose 8 action indices agree in every runtime, out of `plans_compared`.
    pub plans_agreeing: usize,
    pub plans_compared: usize,
    pub criteria: ParityCriteria,
    /// What each record's figures mean, in words.
    pub measures: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KinematicsSpec {
    /// Names the model in `kinematics.rs` so a reader can refuse a different one.
    pub model: String,
    pub vehicle: VehicleParams,
}

pub const KINEMATIC_MODEL: &str = "tisa-arc-v1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub model_id: String,
    pub producer: String,
    pub config: ModelConfig,
    /// SHA-256 of the canonical JSON of `config`.
    pub config_hash: String,
    pub actions: ActionBins,
    pub kinematics: KinematicsSpec,
    pub horizon: Horizon,
    pub opset: i64,
    pub graphs: Graphs,
    pub parity: Parity,
}

#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    #[error("cannot read {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{path} is not a valid manifest: {message}")]
    Invalid { path: String, message: String },
}

pub fn sha256_hex(bytes: &[u8]) -> String {
    let digest = Sha256::digest(bytes);
    digest.iter().map(|b| format!("{b:02x}")).collect()
}

fn is_false(b: &bool) -> bool {
    !*b
}

pub fn config_hash(config: &ModelConfig) -> String {
    sha256_hex(serde_json::to_string(config).unwrap_or_default().as_bytes())
}

impl Manifest {
    /// Reads and checks a manifest: format version, config, bins, kinematics and horizon.
    pub fn load(path: &Path) -> Result<Manifest, ManifestError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ManifestError::Io {
            path: p.clone(),
            source,
        })?;
        let m: Manifest = serde_json::from_str(&text).map_err(|e| ManifestError::Invalid {
            path: p.clone(),
            message: e.to_string(),
        })?;
        m.check()
            .map_err(|message| ManifestError::Invalid { path: p, message })?;
        Ok(m)
    }

    pub fn check(&self) -> Result<(), String> {
        if self.format_version != MANIFEST_FORMAT_VERSION {
            return Err(format!(
                "format_version {} is not the supported {}",
                self.format_version, MANIFEST_FORMAT_VERSION
            ));
        }
        self.config.validate()?;
        self.actions.validate()?;
        if self.kinematics.model != KINEMATIC_MODEL {
            return Err(format!(
                "kinematic model {:?} is not {:?}",
                self.kinematics.model, KINEMATIC_MODEL
            ));
        }
        if self.horizon != self.config.horizon {
            return Err("horizon differs from config.horizon".into());
        }
        if self.config_hash != config_hash(&self.config) {
            return Err("config_hash does not match the config".into());
        }
        Ok(())
    }

    /// Checks a graph file's bytes against the hash the manifest records for it.
    pub fn verify_file(&self, dir: &Path, graph: &GraphFile) -> Result<Vec<u8>, ManifestError> {
        let path = dir.join(&graph.file);
        let p = path.display().to_string();
        let bytes = std::fs::read(&path).map_err(|source| ManifestError::Io {
            path: p.clone(),
            source,
        })?;
        let got = sha256_hex(&bytes);
        if got != graph.sha256 {
            return Err(ManifestError::Invalid {
                path: p,
                message: format!("SHA-256 {got} does not match the manifest's {}", graph.sha256),
            });
        }
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resnet34_stride_is_32() {
        let r34 = BackboneConfig::resnet34_layout([64, 128, 256, 512]);
        assert_eq!(r34.stride(), 32);
        assert_eq!(r34.out_channels(), 512);
        let small = BackboneConfig {
            stem_channels: 8,
            stem_kernel: 3,
            stem_max_pool: false,
            stage_channels: vec![16, 32],
            blocks_per_stage: vec![1, 1],
        };
        assert_eq!(small.stride(), 8);
    }

    #[test]
    fn the_shipped_manifests_round_trip_through_the_schema_byte_for_byte() {
        // Every field the exporter writes is in the schema, and every float reads back to the
        // value written (serde_json's `float_roundtrip`; without it the action bins came back
        // an ulp off): reading and writing again changes nothing.
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for file in ["models/default/manifest.json", "import-check/golden/manifest.json"] {
            let text = std::fs::read_to_string(root.join(file)).expect("a shipped manifest");
            let m: Manifest = serde_json::from_str(&text).expect("parses");
            let again = serde_json::to_string_pretty(&m).expect("serialises") + "\n";
            assert!(again == text, "{file} does not round-trip");
            assert!(m.parity.records.iter().all(|r| r.max_abs_reference > 0.0), "{file}");
            assert_eq!(m.parity.criteria.logits_max_abs_diff, 1e-4, "{file}");
        }
    }

    #[test]
    fn hash_is_hex_sha256() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
