//! The state of one graph under construction: the builder, the checkpoint's weights (each
//! initializer named by its module path), and the graph's declared inputs and outputs.

use crate::error::ExportError;
use crate::onnx::{Dim, Elem, GraphBuilder, Opset, Value};
use crate::weights::Weights;
use std::collections::BTreeMap;

/// A graph input or output as the manifest describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct IoSpec {
    pub name: String,
    pub dims: Vec<Dim>,
    pub normalization: Option<String>,
}

pub struct Ctx<'w> {
    pub b: GraphBuilder,
    weights: &'w mut Weights,
    added: BTreeMap<String, Value>,
    pub inputs: Vec<IoSpec>,
    pub outputs: Vec<IoSpec>,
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

    pub fn input(
        &mut self,
        name: &str,
        dims: Vec<Dim>,
        doc: &str,
        normalization: Option<&str>,
    ) -> Result<Value, ExportError> {
        let v = self.b.input(name, Elem::F32, &dims, doc)?;
        self.inputs.push(IoSpec {
            name: name.into(),
            dims,
            normalization: normalization.map(str::to_string),
        });
        Ok(v)
    }

    pub fn output(&mut self, v: &Value, name: &str, dims: Vec<Dim>, doc: &str) -> Result<(), ExportError> {
        self.b.output(v, name, Elem::F32, &dims, doc)?;
        self.outputs.push(IoSpec {
            name: name.into(),
            dims,
            normalization: None,
        });
        Ok(())
    }
}
