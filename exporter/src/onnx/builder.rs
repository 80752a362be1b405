//! A small graph builder over the ONNX protobuf types of `tract_onnx::pb`.
//!
//! It hands out [`Value`]s (tensor names), writes typed inputs and outputs with named symbolic
//! axes, stores initializers as raw little-endian data, names every node after the module scope
//! it belongs to (with a doc string), and assembles the model with its metadata and opset import.
//! Everything is kept in insertion order, so the same calls give the same bytes.

use super::error::BuildError;
use super::opset::Opset;
use prost::Message;
use std::collections::BTreeSet;
use tract_onnx::pb;

/// A tensor in the graph under construction: the name of an input, initializer or node output.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Value(String);

impl Value {
    pub fn name(&self) -> &str {
        &self.0
    }
}

/// An axis of a graph input or output: a size, or a named symbol such as `batch`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dim {
    Fixed(usize),
    Sym(String),
}

impl Dim {
    pub fn sym(name: &str) -> Dim {
        Dim::Sym(name.to_string())
    }
}

/// The element types the exporter writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Elem {
    F32,
    I64,
    Bool,
}

impl Elem {
    fn data_type(self) -> pb::tensor_proto::DataType {
        match self {
            Elem::F32 => pb::tensor_proto::DataType::Float,
            Elem::I64 => pb::tensor_proto::DataType::Int64,
            Elem::Bool => pb::tensor_proto::DataType::Bool,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Elem::F32 => "float32",
            Elem::I64 => "int64",
            Elem::Bool => "bool",
        }
    }
}

/// An attribute of a node.
#[derive(Debug, Clone, PartialEq)]
pub enum Attr {
    Int(i64),
    Ints(Vec<i64>),
    Float(f32),
}

/// What the model says about itself (`ModelProto` fields and `metadata_props`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelMeta {
    pub producer_name: String,
    pub producer_version: String,
    pub doc_string: String,
    /// Written as `metadata_props` in this order (keep it fixed for byte-identical files).
    pub props: Vec<(String, String)>,
}

/// Builds one ONNX graph.
#[derive(Debug)]
pub struct GraphBuilder {
    name: String,
    opset: Opset,
    inputs: Vec<pb::ValueInfoProto>,
    outputs: Vec<pb::ValueInfoProto>,
    initializers: Vec<pb::TensorProto>,
    nodes: Vec<pb::NodeProto>,
    names: BTreeSet<String>,
    scope: Vec<String>,
    counter: usize,
}

fn value_info(name: &str, elem: Elem, dims: &[Dim], doc: &str) -> pb::ValueInfoProto {
    use pb::tensor_shape_proto::{dimension::Value as D, Dimension};
    let dim = dims
        .iter()
        .map(|d| Dimension {
            denotation: String::new(),
            value: Some(match d {
                Dim::Fixed(n) => D::DimValue(*n as i64),
                Dim::Sym(s) => D::DimParam(s.clone()),
            }),
        })
        .collect();
    pb::ValueInfoProto {
        name: name.to_string(),
        r#type: Some(pb::TypeProto {
            denotation: String::new(),
            value: Some(pb::type_proto::Value::TensorType(pb::type_proto::Tensor {
                elem_type: elem.data_type() as i32,
                shape: Some(pb::TensorShapeProto { dim }),
            })),
        }),
        doc_string: doc.to_string(),
    }
}

fn attribute(name: &str, value: &Attr) -> pb::AttributeProto {
    use pb::attribute_proto::AttributeType as T;
    let mut a = pb::AttributeProto {
        name: name.to_string(),
        ..Default::default()
    };
    match value {
        Attr::Int(i) => {
            a.r#type = T::Int as i32;
            a.i = *i;
        }
        Attr::Ints(v) => {
            a.r#type = T::Ints as i32;
            a.ints = v.clone();
        }
        Attr::Float(f) => {
            a.r#type = T::Float as i32;
            a.f = *f;
        }
    }
    a
}

impl GraphBuilder {
    pub fn new(name: &str, opset: Opset) -> GraphBuilder {
        GraphBuilder {
            name: name.to_string(),
            opset,
            inputs: Vec::new(),
            outputs: Vec::new(),
            initializers: Vec::new(),
            nodes: Vec::new(),
            names: BTreeSet::new(),
            scope: Vec::new(),
            counter: 0,
        }
    }

    pub fn opset(&self) -> Opset {
        self.opset
    }

    fn claim(&mut self, name: &str) -> Result<(), BuildError> {
        if !self.names.insert(name.to_string()) {
            return Err(BuildError::DuplicateName(name.to_string()));
        }
        Ok(())
    }

    /// Enters a module scope (`decoder.0.self_attn`): node names are prefixed with it.
    pub fn push_scope(&mut self, scope: &str) {
        self.scope.push(scope.to_string());
    }

    pub fn pop_scope(&mut self) {
        self.scope.pop();
    }

    /// Runs `f` inside `scope`.
    pub fn scoped<T>(
        &mut self,
        scope: &str,
        f: impl FnOnce(&mut Self) -> Result<T, BuildError>,
    ) -> Result<T, BuildError> {
        self.push_scope(scope);
        let r = f(self);
        self.pop_scope();
        r
    }

    fn scope_path(&self) -> String {
        self.scope.join("/")
    }

    /// Declares a graph input.
    pub fn input(&mut self, name: &str, elem: Elem, dims: &[Dim], doc: &str) -> Result<Value, BuildError> {
        self.claim(name)?;
        self.inputs.push(value_info(name, elem, dims, doc));
        Ok(Value(name.to_string()))
    }

    /// Declares `value` as the graph output `name` (through an `Identity` when the names differ).
    pub fn output(&mut self, value: &Value, name: &str, elem: Elem, dims: &[Dim], doc: &str) -> Result<(), BuildError> {
        let value = if value.name() == name {
            value.clone()
        } else {
            self.claim(name)?;
            let node = pb::NodeProto {
                input: vec![value.0.clone()],
                output: vec![name.to_string()],
                name: format!("output/{name}"),
                op_type: "Identity".into(),
                doc_string: format!("graph output {name}"),
                ..Default::default()
            };
            self.nodes.push(node);
            Value(name.to_string())
        };
        self.outputs.push(value_info(value.name(), elem, dims, doc));
        Ok(())
    }

    /// An f32 initializer, stored as raw little-endian bytes.
    pub fn initializer_f32(
        &mut self,
        name: &str,
        dims: &[usize],
        data: &[f32],
        doc: &str,
    ) -> Result<Value, BuildError> {
        check_len(name, dims, data.len())?;
        self.claim(name)?;
        let raw = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push_initializer(name, dims, Elem::F32, raw, doc);
        Ok(Value(name.to_string()))
    }

    /// An i64 initializer (shapes, axes, indices).
    pub fn initializer_i64(
        &mut self,
        name: &str,
        dims: &[usize],
        data: &[i64],
        doc: &str,
    ) -> Result<Value, BuildError> {
        check_len(name, dims, data.len())?;
        self.claim(name)?;
        let raw = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.push_initializer(name, dims, Elem::I64, raw, doc);
        Ok(Value(name.to_string()))
    }

    fn push_initializer(&mut self, name: &str, dims: &[usize], elem: Elem, raw: Vec<u8>, doc: &str) {
        self.initializers.push(pb::TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: elem.data_type() as i32,
            name: name.to_string(),
            doc_string: doc.to_string(),
            raw_data: raw,
            ..Default::default()
        });
    }

    /// A constant i64 vector named after the current scope (for shapes and axes).
    pub fn const_i64(&mut self, what: &str, data: &[i64]) -> Result<Value, BuildError> {
        let name = self.fresh_name(what);
        self.initializer_i64(&name, &[data.len()], data, what)
    }

    /// A constant i64 scalar.
    pub fn scalar_i64(&mut self, what: &str, value: i64) -> Result<Value, BuildError> {
        let name = self.fresh_name(what);
        self.initializer_i64(&name, &[], &[value], what)
    }

    /// A constant f32 scalar.
    pub fn scalar_f32(&mut self, what: &str, value: f32) -> Result<Value, BuildError> {
        let name = self.fresh_name(what);
        self.initializer_f32(&name, &[], &[value], what)
    }

    /// A constant f32 tensor that is not a model parameter (scales, folded constants).
    pub fn const_f32(&mut self, what: &str, dims: &[usize], data: &[f32]) -> Result<Value, BuildError> {
        let name = self.fresh_name(what);
        self.initializer_f32(&name, dims, data, what)
    }

    fn fresh_name(&mut self, what: &str) -> String {
        self.counter += 1;
        let scope = self.scope_path();
        if scope.is_empty() {
            format!("{what}_{}", self.counter)
        } else {
            format!("{scope}/{what}_{}", self.counter)
        }
    }

    /// Appends a node with one output and returns that output.
    pub fn node(
        &mut self,
        op: &str,
        inputs: &[&Value],
        attrs: &[(&str, Attr)],
        doc: &str,
    ) -> Result<Value, BuildError> {
        let outs = self.node_n(op, inputs, attrs, 1, doc)?;
        outs.into_iter()
            .next()
            .ok_or_else(|| BuildError::Shape(format!("{op} produced no output")))
    }

    /// Appends a node with `n_out` outputs.
    pub fn node_n(
        &mut self,
        op: &str,
        inputs: &[&Value],
        attrs: &[(&str, Attr)],
        n_out: usize,
        doc: &str,
    ) -> Result<Vec<Value>, BuildError> {
        let node_name = self.fresh_name(op);
        self.claim(&node_name)?;
        let mut outputs = Vec::with_capacity(n_out);
        for i in 0..n_out {
            let out = if n_out == 1 {
                format!("{node_name}:out")
            } else {
                format!("{node_name}:out{i}")
            };
            self.claim(&out)?;
            outputs.push(Value(out));
        }
        let scope = self.scope_path();
        let doc = if scope.is_empty() {
            doc.to_string()
        } else {
            format!("{scope}: {doc}")
        };
        self.nodes.push(pb::NodeProto {
            input: inputs.iter().map(|v| v.0.clone()).collect(),
            output: outputs.iter().map(|v| v.0.clone()).collect(),
            name: node_name,
            op_type: op.to_string(),
            domain: String::new(),
            attribute: attrs.iter().map(|(n, a)| attribute(n, a)).collect(),
            doc_string: doc,
        });
        Ok(outputs)
    }

    /// Number of nodes so far.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Assembles the model.
    pub fn finish(self, meta: &ModelMeta) -> pb::ModelProto {
        let graph = pb::GraphProto {
            node: self.nodes,
            name: self.name,
            initializer: self.initializers,
            input: self.inputs,
            output: self.outputs,
            ..Default::default()
        };
        pb::ModelProto {
            ir_version: self.opset.ir_version(),
            opset_import: vec![pb::OperatorSetIdProto {
                domain: String::new(),
                version: self.opset.version(),
            }],
            producer_name: meta.producer_name.clone(),
            producer_version: meta.producer_version.clone(),
            domain: String::new(),
            model_version: 1,
            doc_string: meta.doc_string.clone(),
            graph: Some(graph),
            metadata_props: meta
                .props
                .iter()
                .map(|(k, v)| pb::StringStringEntryProto {
                    key: k.clone(),
                    value: v.clone(),
                })
                .collect(),
            ..Default::default()
        }
    }
}

/// Serialises a model to its protobuf bytes.
pub fn encode_model(model: &pb::ModelProto) -> Vec<u8> {
    model.encode_to_vec()
}

/// An initializer's data must fill its shape exactly.
fn check_len(name: &str, dims: &[usize], len: usize) -> Result<(), BuildError> {
    let expected: usize = dims.iter().product();
    if expected != len {
        return Err(BuildError::Shape(format!(
            "initializer {name}: shape {dims:?} holds {expected} values, got {len}"
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_outputs_and_initializers_are_typed() {
        let mut b = GraphBuilder::new("g", Opset::default());
        let x = b
            .input("x", Elem::F32, &[Dim::sym("batch"), Dim::Fixed(3)], "input x")
            .unwrap();
        let w = b.initializer_f32("w", &[3], &[1.0, 2.0, 3.0], "weight").unwrap();
        b.push_scope("layer");
        let y = b.node("Mul", &[&x, &w], &[], "x · w").unwrap();
        b.pop_scope();
        b.output(&y, "y", Elem::F32, &[Dim::sym("batch"), Dim::Fixed(3)], "output y")
            .unwrap();
        let meta = ModelMeta {
            producer_name: "p".into(),
            props: vec![("k".into(), "v".into())],
            ..Default::default()
        };
        let m = b.finish(&meta);
        let g = m.graph.as_ref().unwrap();
        assert_eq!(g.node[0].name, "layer/Mul_1");
        assert_eq!(g.node[0].doc_string, "layer: x · w");
        assert_eq!(g.node[1].op_type, "Identity");
        assert_eq!(
            g.initializer[0].raw_data,
            [1.0f32, 2.0, 3.0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect::<Vec<_>>()
        );
        assert_eq!(m.metadata_props[0].key, "k");
        assert_eq!(m.opset_import[0].version, 17);
        let bytes = encode_model(&m);
        let back = pb::ModelProto::decode(bytes.as_slice()).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn names_are_unique_and_shapes_checked() {
        let mut b = GraphBuilder::new("g", Opset::default());
        b.input("x", Elem::F32, &[Dim::Fixed(1)], "").unwrap();
        assert!(matches!(
            b.input("x", Elem::F32, &[Dim::Fixed(1)], ""),
            Err(BuildError::DuplicateName(_))
        ));
        assert!(matches!(
            b.initializer_f32("w", &[2, 2], &[0.0; 3], ""),
            Err(BuildError::Shape(_))
        ));
    }
}
