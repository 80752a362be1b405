//! The three graphs of the graph contract (`tisa_core::graph`; layer by layer in
//! docs/architecture.md), built from a model config and its weights. Every graph input and
//! output is declared from the contract, and a graph whose interface differs from it is refused.

pub mod backbone;
pub mod blocks;
pub mod ctx;
pub mod decoder;
pub mod encoder;

use crate::error::ExportError;
use crate::onnx::{encode_model, ModelMeta, Opset};
use crate::weights::Weights;
use tisa_core::graph::{GraphContract, TensorContract};
use tisa_core::ModelConfig;

/// One serialised graph with its interface (the contract's).
#[derive(Debug, Clone)]
pub struct BuiltGraph {
    pub file: &'static str,
    pub bytes: Vec<u8>,
    pub inputs: Vec<TensorContract>,
    pub outputs: Vec<TensorContract>,
    pub nodes: usize,
}

/// Whether a built graph declared exactly the contract's tensors, in its order.
fn check_declared(
    contract: &GraphContract,
    inputs: &[TensorContract],
    outputs: &[TensorContract],
) -> Result<(), ExportError> {
    let names = |t: &[TensorContract]| t.iter().map(|t| t.name.clone()).collect::<Vec<_>>();
    if inputs != contract.inputs || outputs != contract.outputs {
        return Err(ExportError::Contract(format!(
            "{} declared inputs {:?} and outputs {:?}, the contract {:?} and {:?}",
            contract.file,
            names(inputs),
            names(outputs),
            contract.input_names(),
            contract.output_names()
        )));
    }
    Ok(())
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
               contract: GraphContract,
               weights: &mut Weights,
               f: &dyn Fn(&mut ctx::Ctx, &GraphContract) -> Result<(), ExportError>|
     -> Result<BuiltGraph, ExportError> {
        let mut c = ctx::Ctx::new(name, opset, weights);
        f(&mut c, &contract)?;
        let (inputs, outputs) = (c.inputs, c.outputs);
        check_declared(&contract, &inputs, &outputs)?;
        let nodes = c.b.node_count();
        let mut m = meta.clone();
        m.props.push(("graph".into(), name.into()));
        let bytes = encode_model(&c.b.finish(&m));
        Ok(BuiltGraph {
            file: contract.file,
            bytes,
            inputs,
            outputs,
            nodes,
        })
    };
    let encoder = one("encoder", GraphContract::encoder(cfg), weights, &|c, g| {
        encoder::build(c, cfg, g, bn_eps)
    })?;
    let step = one("step", GraphContract::step(cfg), weights, &|c, g| {
        decoder::build_step(c, cfg, g)
    })?;
    let decoder_full = one("decoder_full", GraphContract::decoder_full(cfg), weights, &|c, g| {
        decoder::build_full(c, cfg, g)
    })?;
    weights.check_all_used(&training_only_paths(cfg))?;
    Ok(GraphSet {
        encoder,
        step,
        decoder_full,
    })
}
