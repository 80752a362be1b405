//! Presets (`trainer/presets/{tiny,small,paper}.json`): the model config and the training
//! hyper-parameters of a run.

use crate::batch::SegPooling;
use serde::{Deserialize, Serialize};
use std::path::Path;
use tisa_core::ModelConfig;

/// Hyper-parameters of imitation training (paper §IV-B where it says).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    pub batch_size: usize,
    /// Peak learning rate (paper: 6e-4).
    pub lr: f64,
    /// AdamW decoupled weight decay (paper: 1e-2).
    pub weight_decay: f64,
    /// The cosine schedule's floor (paper: 1e-6).
    pub lr_floor: f64,
    /// Linear warm-up length in epochs of the training set (paper: 5) ...
    pub warmup_epochs: f64,
    /// ... but never more than this fraction of the run (short CPU runs).
    pub max_warmup_fraction: f64,
    /// Optimiser steps of a run, unless `--steps` says otherwise.
    pub steps: usize,
    pub checkpoint_every: usize,
    pub log_every: usize,
    /// Weight of the map-segmentation cross-entropy in the total loss.
    pub seg_weight: f64,
    /// Seeds the weights and the data order.
    pub seed: u64,
    /// Compute threads: each takes a share of the batch with its own fork of the model.
    pub threads: usize,
    #[serde(default)]
    pub grad_clip_norm: Option<f64>,
    /// Weight of the detection set loss in the total (used when the model has the head).
    /// Absent in configs written before the head; written only when it is not the default, so
    /// those configs read and write back unchanged.
    #[serde(default = "default_det_weight", skip_serializing_if = "is_default_det_weight")]
    pub det_weight: f64,
    /// The probability that an example's ego velocity and acceleration are zeroed in the
    /// encoder's status input (the decoder still starts from the true speed): so that the plan
    /// cannot be read off the ego's own motion and must come from what the sensors show.
    /// Absent in configs written before it.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub status_dropout: f64,
    /// With `status_dropout`: also zero the decoder's teacher-forced state inputs (position,
    /// speed and heading at every step) of a dropped example, so that its ego motion reaches the
    /// model through nothing but the sensors (the past sweep shows it). Without it the decoder's
    /// first state carries the true speed, and dropping the status hides nothing. Absent in
    /// configs written before it.
    #[serde(default, skip_serializing_if = "is_false")]
    pub status_dropout_states: bool,
    /// How the map-segmentation target is pooled to the backbone's grid. Absent in configs
    /// written before it (they trained with the majority).
    #[serde(default, skip_serializing_if = "is_majority")]
    pub seg_pooling: SegPooling,
}

fn is_majority(p: &SegPooling) -> bool {
    *p == SegPooling::Majority
}

fn is_false(v: &bool) -> bool {
    !*v
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

pub const DEFAULT_DET_WEIGHT: f64 = 0.5;

fn default_det_weight() -> f64 {
    DEFAULT_DET_WEIGHT
}

fn is_default_det_weight(w: &f64) -> bool {
    *w == DEFAULT_DET_WEIGHT
}

impl TrainConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.batch_size == 0 || self.threads == 0 || self.checkpoint_every == 0 || self.log_every == 0 {
            return Err("batch_size, threads, checkpoint_every and log_every must be positive".into());
        }
        if self.threads > self.batch_size {
            return Err(format!(
                "threads {} exceeds batch_size {}",
                self.threads, self.batch_size
            ));
        }
        if !(self.lr > 0.0 && self.lr_floor >= 0.0 && self.lr_floor <= self.lr) {
            return Err("need lr > 0 and 0 ≤ lr_floor ≤ lr".into());
        }
        if !(self.weight_decay >= 0.0 && self.seg_weight >= 0.0 && self.det_weight >= 0.0 && self.warmup_epochs >= 0.0)
        {
            return Err("weight_decay, seg_weight, det_weight and warmup_epochs must be ≥ 0".into());
        }
        if !(0.0..=1.0).contains(&self.max_warmup_fraction) {
            return Err("max_warmup_fraction must be in [0, 1]".into());
        }
        if !(0.0..=1.0).contains(&self.status_dropout) {
            return Err("status_dropout must be in [0, 1]".into());
        }
        if self.status_dropout_states && self.status_dropout == 0.0 {
            return Err("status_dropout_states drops nothing without status_dropout > 0".into());
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Preset {
    pub model: ModelConfig,
    pub train: TrainConfig,
}

/// The built-in presets. `small-paper` and `paper-strict` are `small` and `paper` with the
/// paper's own decoder: it attends only Ego_t and the TISA-aligned tokens, never Env_t (the
/// other two add cross-attention to Env_t, which is why TISA shows no effect there).
pub const PRESET_NAMES: [&str; 6] = ["tiny", "small", "small-paper", "paper", "paper-strict", "ego-mlp"];

#[derive(Debug, thiserror::Error)]
pub enum PresetError {
    #[error("unknown preset {0:?}: use tiny, small, small-paper, paper, paper-strict, ego-mlp or the path of a preset JSON file")]
    Unknown(String),
    #[error("cannot read preset {path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("preset {name} is invalid: {message}")]
    Invalid { name: String, message: String },
}

fn builtin(name: &str) -> Option<&'static str> {
    match name {
        "tiny" => Some(include_str!("../presets/tiny.json")),
        "small" => Some(include_str!("../presets/small.json")),
        "small-paper" => Some(include_str!("../presets/small-paper.json")),
        "paper" => Some(include_str!("../presets/paper.json")),
        "paper-strict" => Some(include_str!("../presets/paper-strict.json")),
        "ego-mlp" => Some(include_str!("../presets/ego-mlp.json")),
        _ => None,
    }
}

impl Preset {
    pub fn from_json(name: &str, text: &str) -> Result<Preset, PresetError> {
        let invalid = |message: String| PresetError::Invalid {
            name: name.to_string(),
            message,
        };
        let preset: Preset = serde_json::from_str(text).map_err(|e| invalid(e.to_string()))?;
        preset.model.validate().map_err(invalid)?;
        preset.train.validate().map_err(invalid)?;
        Ok(preset)
    }

    /// A built-in preset by name, or a preset file by path.
    pub fn load(name_or_path: &str) -> Result<Preset, PresetError> {
        if let Some(text) = builtin(name_or_path) {
            return Preset::from_json(name_or_path, text);
        }
        let path = Path::new(name_or_path);
        if path.extension().is_some_and(|e| e == "json") || path.exists() {
            let text = std::fs::read_to_string(path).map_err(|source| PresetError::Io {
                path: name_or_path.to_string(),
                source,
            })?;
            return Preset::from_json(name_or_path, &text);
        }
        Err(PresetError::Unknown(name_or_path.to_string()))
    }

    /// A built-in preset; panics only if the files shipped in this crate are broken (tested).
    pub fn builtin(name: &str) -> Result<Preset, PresetError> {
        let text = builtin(name).ok_or_else(|| PresetError::Unknown(name.to_string()))?;
        Preset::from_json(name, text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ablation_presets_parse_validate_and_name_themselves_by_file() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("presets/ablations");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let p = Preset::load(path.to_str().unwrap()).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(Some(p.model.preset.as_str()), path.file_stem().and_then(|s| s.to_str()));
            seen += 1;
        }
        assert!(seen >= 5, "{seen} ablation presets");
    }

    #[test]
    fn builtin_presets_parse_and_validate() {
        for name in PRESET_NAMES {
            let p = Preset::builtin(name).unwrap();
            assert_eq!(p.model.preset, name);
        }
        let tiny = Preset::builtin("tiny").unwrap();
        assert_eq!(tiny.model.bev_tokens(), 64);
        let paper = Preset::builtin("paper").unwrap();
        assert_eq!(paper.model.backbone.stride(), 32);
        assert_eq!(paper.model.backbone.blocks_per_stage, vec![3, 4, 6, 3]);
        assert_eq!(
            paper.model.camera.as_ref().map(|c| (c.width, c.height)),
            Some((1024, 256))
        );
        assert!(matches!(Preset::load("nope"), Err(PresetError::Unknown(_))));
        // The paper's decoder: TISA on, its residual reading, no cross-attention to Env_t; the
        // rest as the preset it is named after.
        for (strict, of) in [("small-paper", "small"), ("paper-strict", "paper")] {
            let (mut s, o) = (Preset::builtin(strict).unwrap(), Preset::builtin(of).unwrap());
            assert!(
                s.model.tisa && s.model.tisa_residual && !s.model.cross_attention,
                "{strict}"
            );
            s.model.preset = o.model.preset.clone();
            s.model.cross_attention = true;
            assert_eq!(s, o, "{strict} differs from {of} in more than the decoder");
        }
    }

    #[test]
    fn det_weight_defaults_and_old_configs_write_back_unchanged() {
        let tiny = Preset::builtin("tiny").unwrap();
        assert_eq!(tiny.train.det_weight, DEFAULT_DET_WEIGHT);
        let text = serde_json::to_string(&tiny.train).unwrap();
        assert!(!text.contains("det_weight"), "{text}");
        let mut set = tiny.train.clone();
        set.det_weight = 0.25;
        let text = serde_json::to_string(&set).unwrap();
        assert!(text.contains("\"det_weight\":0.25"), "{text}");
        let back: TrainConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back, set);
        set.det_weight = -1.0;
        assert!(set.validate().is_err());
    }
}
