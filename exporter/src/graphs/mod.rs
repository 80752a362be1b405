//! The three graphs of DESIGN.md "ONNX graphs", built from a model config and its weights.

pub mod backbone;
pub mod blocks;
pub mod ctx;
pub mod decoder;
pub mod encoder;

use crate::error::ExportError;
use crate::onnx::{encode_model, ModelMeta, Opset};
use crate::weights::Weights;
pub use ctx::IoSpec;
use tisa_core::ModelConfig;

/// Axis symbols, spelled as DESIGN.md fixes them.
pub const BATCH: &str = "batch";
pub const PAST: &str = "past_sequence_length";
pub const PRESENT: &str = "present_sequence_length";
pub const SEQUENCE: &str = "sequence_length";

pub const ENCODER_FILE: &str = "encoder.onnx";
pub const STEP_FILE: &str = "step.onnx";
pub const DECODER_FULL_FILE: &str = "decoder_full.onnx";

/// One serialised graph with its interface.
#[derive(Debug, Clone)]
pub struct BuiltGraph {
    pub file: &'static str,
    pub bytes: Vec<u8>,
    pub inputs: Vec<IoSpec>,
    pub outputs: Vec<IoSpec>,
    pub nodes: usize,
}

/// The three graphs.
#[derive(Debug, Clone)]
pub struct GraphSet {
    pub encoder: BuiltGraph,
    pub step: BuiltGraph,
    pub decoder_full: BuiltGraph,
}

impl GraphSet {
    pub fn all(&self) -> [&BuiltGraph; 3] {
        [&self.encoder, &self.step, &self.decoder_full]
    }
}

/// Module paths that exist only for training (auxiliary heads): their parameters are expected
/// in the checkpoint and deliberately left out of every graph.
pub fn training_only_paths(cfg: &ModelConfig) -> Vec<String> {
    let mut v = Vec::new();
    if cfg.map_segmentation {
        v.push("seg_head".to_string());
    }
    if cfg.detection {
        v.push("det_head".to_string());
    }
    v
}

/// Builds the three graphs; every checkpoint parameter must be used by one of them.
pub fn build_graphs(
    cfg: &ModelConfig,
    weights: &mut Weights,
    opset: Opset,
    bn_eps: f64,
    meta: &ModelMeta,
) -> Result<GraphSet, ExportError> {
    cfg.validate().map_err(ExportError::Config)?;
    weights.reset_usage();
    let one = |name: &str,
               file: &'static str,
               weights: &mut Weights,
               f: &dyn Fn(&mut ctx::Ctx) -> Result<(), ExportError>|
     -> Result<BuiltGraph, ExportError> {
        let mut c = ctx::Ctx::new(name, opset, weights);
        f(&mut c)?;
        let (inputs, outputs) = (c.inputs, c.outputs);
        let nodes = c.b.node_count();
        let mut m = meta.clone();
        m.props.push(("graph".into(), name.into()));
        let bytes = encode_model(&c.b.finish(&m));
        Ok(BuiltGraph {
            file,
            bytes,
            inputs,
            outputs,
            nodes,
        })
    };
    let encoder = one("encoder", ENCODER_FILE, weights, &|c| encoder::build(c, cfg, bn_eps))?;
    let step = one("step", STEP_FILE, weights, &|c| decoder::build_step(c, cfg))?;
    let decoder_full = one("decoder_full", DECODER_FULL_FILE, weights, &|c| {
        decoder::build_full(c, cfg)
    })?;
    weights.check_all_used(&training_only_paths(cfg))?;
    Ok(GraphSet {
        encoder,
        step,
        decoder_full,
    })
}
