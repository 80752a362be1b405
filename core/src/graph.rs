//! The graph contract: every input and output of the three ONNX graphs — its name, its axes, what
//! its values are and how a caller prepares them — derived from the model config.
//!
//! The exporter declares each graph tensor from here (and refuses a graph whose interface differs),
//! the manifest lists them as they are here, and the runtimes find them by these names: the
//! producer and the consumers read one definition.
//!
//! - `encoder.onnx`: `lidar_bev` [batch, C, H, W] (+ `camera` [batch, 3, Hc, Wc]), `status`
//!   [batch, 8] → `ego_token` [batch, d] and, with cross-attention, `memory.{i}.key` /
//!   `memory.{i}.value` [batch, n_heads, n_env, d_head] per decoder layer i.
//! - `step.onnx`: `ego_token`, `state` [batch, 4], the memory tensors,
//!   `past_key_values.{i}.key/value` [batch, n_heads, past_sequence_length, d_head] → `logits`
//!   [batch, 8192], `present.{i}.key/value` [batch, n_heads, present_sequence_length, d_head].
//! - `decoder_full.onnx`: `ego_token`, `states` [batch, sequence_length, 4], the memory tensors →
//!   `logits` [batch, sequence_length, 8192], causal.

use crate::actions::JOINT_ACTIONS;
use crate::manifest::{Dim, GraphFile, ModelConfig, TensorSpec};
use crate::status::STATUS_DIM;

pub const ENCODER_FILE: &str = "encoder.onnx";
pub const STEP_FILE: &str = "step.onnx";
pub const DECODER_FULL_FILE: &str = "decoder_full.onnx";
/// The manifest beside the graphs in a model directory (`tisa_core::manifest::Manifest`).
pub const MANIFEST_FILE: &str = "manifest.json";

pub const LIDAR_BEV: &str = "lidar_bev";
pub const CAMERA: &str = "camera";
pub const STATUS: &str = "status";
pub const EGO_TOKEN: &str = "ego_token";
pub const STATE: &str = "state";
pub const STATES: &str = "states";
pub const LOGITS: &str = "logits";

/// Values per decoder state: (x, y, v, θ).
pub const STATE_DIM: usize = 4;

/// The element type of every graph tensor, as the manifest names it.
pub const DTYPE: &str = "float32";

/// The symbolic axes of the graphs; every other axis has a size fixed by the config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Axis {
    /// Rows computed at once: scenes, or one scene's samples.
    Batch,
    /// Steps whose self-attention keys and values are in the cache (0 on the first step).
    PastSequence,
    /// The cache after this step: past_sequence_length + 1.
    PresentSequence,
    /// Steps that `decoder_full.onnx` runs at once.
    Sequence,
}

impl Axis {
    pub const ALL: [Axis; 4] = [Axis::Batch, Axis::PastSequence, Axis::PresentSequence, Axis::Sequence];

    /// The name the graphs and the manifest give the axis.
    pub fn symbol(self) -> &'static str {
        match self {
            Axis::Batch => "batch",
            Axis::PastSequence => "past_sequence_length",
            Axis::PresentSequence => "present_sequence_length",
            Axis::Sequence => "sequence_length",
        }
    }

    pub fn dim(self) -> Dim {
        Dim::Symbol(self.symbol().to_string())
    }
}

pub fn memory_key(layer: usize) -> String {
    format!("memory.{layer}.key")
}

pub fn memory_value(layer: usize) -> String {
    format!("memory.{layer}.value")
}

pub fn past_key(layer: usize) -> String {
    format!("past_key_values.{layer}.key")
}

pub fn past_value(layer: usize) -> String {
    format!("past_key_values.{layer}.value")
}

pub fn present_key(layer: usize) -> String {
    format!("present.{layer}.key")
}

pub fn present_value(layer: usize) -> String {
    format!("present.{layer}.value")
}

/// The memory tensors in graph order (key then value per layer); none without cross-attention.
pub fn memory_names(cfg: &ModelConfig) -> Vec<String> {
    if !cfg.cross_attention {
        return Vec::new();
    }
    (0..cfg.decoder_layers)
        .flat_map(|i| [memory_key(i), memory_value(i)])
        .collect()
}

/// The cache inputs of `step.onnx` in graph order (key then value per layer).
pub fn past_names(cfg: &ModelConfig) -> Vec<String> {
    (0..cfg.decoder_layers)
        .flat_map(|i| [past_key(i), past_value(i)])
        .collect()
}

/// One input or output of a graph.
#[derive(Debug, Clone, PartialEq)]
pub struct TensorContract {
    pub name: String,
    pub shape: Vec<Dim>,
    /// What the values are (the graph's doc string of the tensor).
    pub doc: &'static str,
    /// How a caller prepares the values (inputs only); the graph does the scaling itself.
    pub normalization: Option<&'static str>,
}

impl TensorContract {
    pub fn new(name: impl Into<String>, shape: Vec<Dim>, doc: &'static str) -> TensorContract {
        TensorContract {
            name: name.into(),
            shape,
            doc,
            normalization: None,
        }
    }

    /// The tensor with how a caller prepares its values.
    pub fn prepared(mut self, normalization: &'static str) -> TensorContract {
        self.normalization = Some(normalization);
        self
    }

    /// The manifest's description of the tensor.
    pub fn spec(&self) -> TensorSpec {
        TensorSpec {
            name: self.name.clone(),
            shape: self.shape.clone(),
            dtype: DTYPE.to_string(),
            normalization: self.normalization.map(str::to_string),
        }
    }

    /// The sizes after the leading batch axis, when all of them are fixed.
    pub fn row_shape(&self) -> Option<Vec<usize>> {
        match self.shape.split_first() {
            Some((first, rest)) if *first == Axis::Batch.dim() => rest
                .iter()
                .map(|d| match d {
                    Dim::Fixed(n) => Some(*n),
                    Dim::Symbol(_) => None,
                })
                .collect(),
            _ => None,
        }
    }
}

/// The interface of one graph: its file and its tensors, in graph order.
#[derive(Debug, Clone, PartialEq)]
pub struct GraphContract {
    pub file: &'static str,
    pub inputs: Vec<TensorContract>,
    pub outputs: Vec<TensorContract>,
}

const STATE_NORMALISATION: &str =
    "(x, y, v, θ) in the frame of t, metres, m/s, radians; the graph divides by config.state_scale itself";

fn fixed(sizes: &[usize]) -> Vec<Dim> {
    sizes.iter().map(|&n| Dim::Fixed(n)).collect()
}

/// [batch, sizes…].
fn rows_of(sizes: &[usize]) -> Vec<Dim> {
    let mut shape = vec![Axis::Batch.dim()];
    shape.extend(fixed(sizes));
    shape
}

/// [batch, n_heads, `length`, d_head]: attention keys or values split into heads.
fn heads_of(cfg: &ModelConfig, length: Dim) -> Vec<Dim> {
    vec![
        Axis::Batch.dim(),
        Dim::Fixed(cfg.n_heads),
        length,
        Dim::Fixed(cfg.d_head()),
    ]
}

fn memory_inputs(cfg: &ModelConfig) -> Vec<TensorContract> {
    memory_names(cfg)
        .into_iter()
        .map(|name| TensorContract::new(name, heads_of(cfg, Dim::Fixed(cfg.env_tokens())), "from encoder.onnx"))
        .collect()
}

fn ego_token_input(cfg: &ModelConfig) -> TensorContract {
    TensorContract::new(EGO_TOKEN, rows_of(&[cfg.d_model]), "Ego_t from encoder.onnx")
}

impl GraphContract {
    /// `encoder.onnx`.
    pub fn encoder(cfg: &ModelConfig) -> GraphContract {
        let (c, s) = (cfg.bev.channels(), cfg.bev.size);
        let mut inputs = vec![TensorContract::new(
            LIDAR_BEV,
            rows_of(&[c, s, s]),
            "LiDAR BEV raster (tisa_core::bev::build_bev)",
        )
        .prepared(
            "tisa_core::bev::build_bev: point counts capped at max_points_per_pixel and divided by it (0..1); row 0 is the far front, column 0 the far left",
        )];
        if let Some(cam) = &cfg.camera {
            inputs.push(
                TensorContract::new(
                    CAMERA,
                    rows_of(&[3, cam.height, cam.width]),
                    "three front camera views, cropped and concatenated",
                )
                .prepared("RGB in [0, 1], [3, height, width] row-major"),
            );
        }
        inputs.push(
            TensorContract::new(
                STATUS,
                rows_of(&[STATUS_DIM]),
                "command one-hot (4), velocity (2), acceleration (2) in the ego frame",
            )
            .prepared("raw units (m/s, m/s²); the graph divides by config.status_scale itself"),
        );
        let mut outputs = vec![TensorContract::new(EGO_TOKEN, rows_of(&[cfg.d_model]), "Ego_t")];
        if cfg.cross_attention {
            let memory = || heads_of(cfg, Dim::Fixed(cfg.env_tokens()));
            for i in 0..cfg.decoder_layers {
                outputs.push(TensorContract::new(
                    memory_key(i),
                    memory(),
                    "decoder cross-attention keys of Env_t",
                ));
                outputs.push(TensorContract::new(
                    memory_value(i),
                    memory(),
                    "decoder cross-attention values of Env_t",
                ));
            }
        }
        GraphContract {
            file: ENCODER_FILE,
            inputs,
            outputs,
        }
    }

    /// `step.onnx`: one decoder step with the self-attention cache.
    pub fn step(cfg: &ModelConfig) -> GraphContract {
        let mut inputs = vec![
            ego_token_input(cfg),
            TensorContract::new(STATE, rows_of(&[STATE_DIM]), "the state of this step").prepared(STATE_NORMALISATION),
        ];
        inputs.extend(memory_inputs(cfg));
        let mut outputs = vec![TensorContract::new(
            LOGITS,
            rows_of(&[JOINT_ACTIONS]),
            "logits over the joint action vocabulary",
        )];
        for i in 0..cfg.decoder_layers {
            let past = || heads_of(cfg, Axis::PastSequence.dim());
            inputs.push(TensorContract::new(
                past_key(i),
                past(),
                "self-attention keys of the earlier steps (length 0 on the first)",
            ));
            inputs.push(TensorContract::new(
                past_value(i),
                past(),
                "self-attention values of the earlier steps",
            ));
            let present = || heads_of(cfg, Axis::PresentSequence.dim());
            outputs.push(TensorContract::new(
                present_key(i),
                present(),
                "past keys + this step's",
            ));
            outputs.push(TensorContract::new(
                present_value(i),
                present(),
                "past values + this step's",
            ));
        }
        GraphContract {
            file: STEP_FILE,
            inputs,
            outputs,
        }
    }

    /// `decoder_full.onnx`: every step at once, causal, no cache.
    pub fn decoder_full(cfg: &ModelConfig) -> GraphContract {
        let steps = || vec![Axis::Batch.dim(), Axis::Sequence.dim()];
        let mut inputs = vec![
            ego_token_input(cfg),
            TensorContract::new(
                STATES,
                [steps(), fixed(&[STATE_DIM])].concat(),
                "the states of every step",
            )
            .prepared(STATE_NORMALISATION),
        ];
        inputs.extend(memory_inputs(cfg));
        let outputs = vec![TensorContract::new(
            LOGITS,
            [steps(), fixed(&[JOINT_ACTIONS])].concat(),
            "logits of every step, causal",
        )];
        GraphContract {
            file: DECODER_FULL_FILE,
            inputs,
            outputs,
        }
    }

    /// The three graphs: encoder, step, decoder_full.
    pub fn all(cfg: &ModelConfig) -> [GraphContract; 3] {
        [Self::encoder(cfg), Self::step(cfg), Self::decoder_full(cfg)]
    }

    pub fn input(&self, name: &str) -> Option<&TensorContract> {
        self.inputs.iter().find(|t| t.name == name)
    }

    pub fn output(&self, name: &str) -> Option<&TensorContract> {
        self.outputs.iter().find(|t| t.name == name)
    }

    pub fn input_names(&self) -> Vec<&str> {
        self.inputs.iter().map(|t| t.name.as_str()).collect()
    }

    pub fn output_names(&self) -> Vec<&str> {
        self.outputs.iter().map(|t| t.name.as_str()).collect()
    }

    /// Checks a manifest's description of this graph: the same file, and every tensor of the
    /// contract listed, in order, with its shape. The message names the first difference.
    pub fn check(&self, described: &GraphFile) -> Result<(), String> {
        if described.file != self.file {
            return Err(format!(
                "the manifest names the file {:?}, the contract {:?}",
                described.file, self.file
            ));
        }
        let compare = |want: &[TensorContract], have: &[TensorSpec], what: &str| -> Result<(), String> {
            if want.len() != have.len() {
                return Err(format!(
                    "the manifest lists {} {what}s, the contract {} ({:?})",
                    have.len(),
                    want.len(),
                    want.iter().map(|t| t.name.as_str()).collect::<Vec<_>>()
                ));
            }
            for (w, h) in want.iter().zip(have) {
                if w.name != h.name {
                    return Err(format!(
                        "{what} {:?} stands where the contract has {:?}",
                        h.name, w.name
                    ));
                }
                if w.shape != h.shape {
                    return Err(format!(
                        "{what} {:?} has shape {:?} in the manifest, {:?} in the contract",
                        w.name, h.shape, w.shape
                    ));
                }
            }
            Ok(())
        };
        compare(&self.inputs, &described.inputs, "input")?;
        compare(&self.outputs, &described.outputs, "output")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::Manifest;
    use std::path::Path;

    fn shipped(file: &str) -> Manifest {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(file);
        let text = std::fs::read_to_string(&path).expect("a shipped manifest");
        serde_json::from_str(&text).expect("parses")
    }

    /// What the exporter wrote into the shipped manifests is the contract, tensor for tensor.
    #[test]
    fn the_shipped_manifests_describe_the_contract() {
        for file in ["models/default/manifest.json", "import-check/golden/manifest.json"] {
            let m = shipped(file);
            let [encoder, step, full] = GraphContract::all(&m.config);
            for (contract, described) in [
                (&encoder, &m.graphs.encoder),
                (&step, &m.graphs.step),
                (&full, &m.graphs.decoder_full),
            ] {
                contract.check(described).unwrap_or_else(|e| panic!("{file}: {e}"));
                let specs: Vec<TensorSpec> = contract.inputs.iter().map(TensorContract::spec).collect();
                assert_eq!(specs, described.inputs, "{file}: {}", contract.file);
                let specs: Vec<TensorSpec> = contract.outputs.iter().map(TensorContract::spec).collect();
                assert_eq!(specs, described.outputs, "{file}: {}", contract.file);
            }
        }
    }

    #[test]
    fn names_and_axes_follow_the_config() {
        let mut cfg = shipped("models/default/manifest.json").config;
        cfg.decoder_layers = 2;
        let step = GraphContract::step(&cfg);
        assert_eq!(
            step.input_names(),
            [
                "ego_token",
                "state",
                "memory.0.key",
                "memory.0.value",
                "memory.1.key",
                "memory.1.value",
                "past_key_values.0.key",
                "past_key_values.0.value",
                "past_key_values.1.key",
                "past_key_values.1.value"
            ]
        );
        assert_eq!(
            step.output_names(),
            [
                "logits",
                "present.0.key",
                "present.0.value",
                "present.1.key",
                "present.1.value"
            ]
        );
        let past = step.input(&past_key(1)).expect("past key");
        assert_eq!(past.shape[2], Axis::PastSequence.dim());
        assert_eq!(
            step.output(&present_value(0)).expect("present").shape[2],
            Axis::PresentSequence.dim()
        );
        cfg.cross_attention = false;
        cfg.camera = Some(crate::manifest::CameraConfig {
            width: 64,
            height: 16,
            backbone: cfg.backbone.clone(),
        });
        assert_eq!(GraphContract::decoder_full(&cfg).input_names(), ["ego_token", "states"]);
        let encoder = GraphContract::encoder(&cfg);
        assert_eq!(encoder.input_names(), ["lidar_bev", "camera", "status"]);
        assert_eq!(encoder.output_names(), ["ego_token"]);
        assert_eq!(
            encoder.input(CAMERA).and_then(TensorContract::row_shape),
            Some(vec![3, 16, 64])
        );
        assert_eq!(step.input(STATE).and_then(TensorContract::row_shape), Some(vec![4]));
        assert_eq!(past.row_shape(), None, "the past length is symbolic");
    }

    #[test]
    fn a_description_that_differs_is_named() {
        let m = shipped("models/default/manifest.json");
        let step = GraphContract::step(&m.config);
        let mut described = m.graphs.step.clone();
        described.inputs.swap(0, 1);
        let e = step.check(&described).unwrap_err();
        assert!(e.contains("\"state\"") && e.contains("\"ego_token\""), "{e}");
        let mut described = m.graphs.step.clone();
        described.outputs[0].shape[1] = Dim::Fixed(8191);
        let e = step.check(&described).unwrap_err();
        assert!(e.contains("logits") && e.contains("8191"), "{e}");
        let mut described = m.graphs.encoder.clone();
        described.outputs.pop();
        assert!(GraphContract::encoder(&m.config)
            .check(&described)
            .unwrap_err()
            .contains("outputs"));
        assert!(step.check(&m.graphs.encoder).unwrap_err().contains("encoder.onnx"));
    }
}
