//! The state of one graph under construction: the builder, the checkpoint's weights (each
//! initializer named by its module path), and the graph's declared inputs and outputs, each as
//! the graph contract (`tisa_core::graph`) describes it.

use crate::error::ExportError;
use crate::onnx::{Dim, Elem, GraphBuilder, Opset, Value};
use crate::weights::Weights;
use std::collections::BTreeMap;
use tisa_core::graph::{GraphContract, TensorContract};
use tisa_core::manifest::Dim as ContractDim;

/// The contract's input `name` of `graph`.
pub(crate) fn input_of<'c>(graph: &'c GraphContract, name: &str) -> Result<&'c TensorContract, ExportError> {
    graph
        .input(name)
        .ok_or_else(|| ExportError::Contract(format!("{} has no input {name:?} in the graph contract", graph.file)))
}

/// The contract's output `name` of `graph`.
pub(crate) fn output_of<'c>(graph: &'c GraphContract, name: &str) -> Result<&'c TensorContract, ExportError> {
    graph
        .output(name)
        .ok_or_else(|| ExportError::Contract(format!("{} has no output {name:?} in the graph contract", graph.file)))
}

/// The contract's axes as the ONNX builder writes them.
fn onnx_dims(shape: &[ContractDim]) -> Vec<Dim> {
    shape
        .iter()
        .map(|d| match d {
            ContractDim::Fixed(n) => Dim::Fixed(*n),
            ContractDim::Symbol(s) => Dim::Sym(s.clone()),
        })
        .collect()
}

pub struct Ctx<'w> {
    pub b: GraphBuilder,
    weights: &'w mut Weights,
    added: BTreeMap<String, Value>,
    pub inputs: Vec<TensorContract>,
    pub outputs: Vec<TensorContract>,
}

impl<'w> Ctx<'w> {
    pub fn new(name: &str, opset: Opset, weights: &'w mut Weights) -> Ctx<'w> {
        Ctx {
            b: GraphBuilder::new(name, opset),
            weights,
            added: BTreeMap::new(),
            inputs: Vec::new(),
            outputs: Vec::new(),
        }
    }

    /// Runs `f` with node names under `scope` (a module path).
    pub fn scoped<T>(
        &mut self,
        scope: &str,
        f: impl FnOnce(&mut Self) -> Result<T, ExportError>,
    ) -> Result<T, ExportError> {
        self.b.push_scope(scope);
        let r = f(self);
        self.b.pop_scope();
        r
    }

    /// The checkpoint parameter at `path` as an initializer of the same name, in burn's layout.
    pub fn param(&mut self, path: &str, shape: &[usize]) -> Result<Value, ExportError> {
        if let Some(v) = self.added.get(path) {
            return Ok(v.clone());
        }
        let p = self.weights.take(path, shape)?;
        let doc = format!("parameter {path} {shape:?}");
        let v = self.b.initializer_f32(path, shape, &p.data, &doc)?;
        self.added.insert(path.to_string(), v.clone());
        Ok(v)
    }

    /// Raw parameter values (for transforms such as batch-norm folding), marking them used.
    pub fn param_values(&mut self, path: &str, shape: &[usize]) -> Result<Vec<f32>, ExportError> {
        Ok(self.weights.take(path, shape)?.data.clone())
    }

    /// An initializer derived from parameters (named after them, documented by `doc`).
    pub fn derived(&mut self, name: &str, shape: &[usize], data: &[f32], doc: &str) -> Result<Value, ExportError> {
        Ok(self.b.initializer_f32(name, shape, data, doc)?)
    }

    /// Declares the graph input `t` (name, axes and doc string as it describes them).
    pub fn input(&mut self, t: &TensorContract) -> Result<Value, ExportError> {
        let v = self.b.input(&t.name, Elem::F32, &onnx_dims(&t.shape), t.doc)?;
        self.inputs.push(t.clone());
        Ok(v)
    }

    /// Declares `v` as the graph output `t`.
    pub fn output(&mut self, v: &Value, t: &TensorContract) -> Result<(), ExportError> {
        self.b.output(v, &t.name, Elem::F32, &onnx_dims(&t.shape), t.doc)?;
        self.outputs.push(t.clone());
        Ok(())
    }
}
