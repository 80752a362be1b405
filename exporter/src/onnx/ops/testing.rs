//! Test support: build a one-output graph and run it in tract and in ONNX Runtime.

use crate::onnx::{encode_model, BuildError, Dim, Elem, GraphBuilder, ModelMeta, Opset, Value};
use tisa_runtime::ort::OrtGraph;
use tisa_runtime::tract::TractGraph;
use tisa_runtime::{RuntimeKind, RuntimeOptions, Tensor};

type BuildFn<'a> = Box<dyn Fn(&mut GraphBuilder) -> Result<Value, BuildError> + 'a>;

/// A tiny graph: whatever the closure computes becomes the output `result`.
pub struct Case<'a> {
    build: BuildFn<'a>,
}

impl<'a> Case<'a> {
    pub fn new(f: impl Fn(&mut GraphBuilder) -> Result<Value, BuildError> + 'a) -> Self {
        Case { build: Box::new(f) }
    }

    pub fn bytes(&self, opset: Opset, out_rank: usize) -> Vec<u8> {
        let mut b = GraphBuilder::new("case", opset);
        let y = (self.build)(&mut b).expect("the test graph builds");
        let dims: Vec<Dim> = (0..out_rank).map(|i| Dim::Sym(format!("y{i}"))).collect();
        b.output(&y, "result", Elem::F32, &dims, "result").expect("output");
        encode_model(&b.finish(&ModelMeta {
            producer_name: "test".into(),
            ..Default::default()
        }))
    }
}

/// A fixed-shape f32 input.
pub fn f32_in(b: &mut GraphBuilder, name: &str, shape: &[usize]) -> Result<Value, BuildError> {
    let dims: Vec<Dim> = shape.iter().map(|&d| Dim::Fixed(d)).collect();
    b.input(name, Elem::F32, &dims, name)
}

fn close(got: &[f32], want: &[f32], tol: f32) -> bool {
    got.len() == want.len()
        && got
            .iter()
            .zip(want)
            .all(|(g, w)| (g.is_nan() && w.is_nan()) || (g - w).abs() <= tol)
}

/// Runs the case at the default opset in both runtimes and compares with the hand values.
pub fn check_both(case: &Case, inputs: &[(&str, Tensor)], shape: &[usize], want: &[f32], tol: f32) {
    check_both_opset(case, Opset::default(), inputs, shape, want, tol)
}

pub fn check_both_opset(case: &Case, opset: Opset, inputs: &[(&str, Tensor)], shape: &[usize], want: &[f32], tol: f32) {
    let bytes = case.bytes(opset, shape.len());
    let (tract, names, _) = TractGraph::load_as_is("case", &bytes).expect("tract loads the graph");
    let ordered: Vec<&Tensor> = names
        .iter()
        .map(|n| &inputs.iter().find(|(k, _)| k == n).expect("every graph input given").1)
        .collect();
    let out = tract.run_host(&ordered).expect("tract runs the graph");
    let y = &out[0];
    assert_eq!(y.shape, shape, "tract shape, opset {}", opset.version());
    assert!(
        close(&y.data, want, tol),
        "tract, opset {}: got {:?}, want {:?}",
        opset.version(),
        y.data,
        want
    );
    let options = RuntimeOptions {
        kind: RuntimeKind::Ort,
        ..RuntimeOptions::default()
    };
    let (ort, _) = OrtGraph::load_as_is("case", &bytes, &options).expect("onnxruntime loads the graph");
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (*n, t)).collect();
    let out = ort.run_host(&named).expect("onnxruntime runs the graph");
    let y = &out[0];
    assert_eq!(y.shape, shape, "onnxruntime shape, opset {}", opset.version());
    assert!(
        close(&y.data, want, tol),
        "onnxruntime, opset {}: got {:?}, want {:?}",
        opset.version(),
        y.data,
        want
    );
}
