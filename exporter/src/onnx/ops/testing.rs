//! Test support: build a one-output graph and run it in tract and in ONNX Runtime.

use crate::onnx::{encode_model, BuildError, Dim, Elem, GraphBuilder, ModelMeta, Opset, Value};
use crate::runtime::{OrtModel, TensorF32, TractModel};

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
pub fn check_both(case: &Case, inputs: &[(&str, TensorF32)], shape: &[usize], want: &[f32], tol: f32) {
    check_both_opset(case, Opset::default(), inputs, shape, want, tol)
}

pub fn check_both_opset(
    case: &Case,
    opset: Opset,
    inputs: &[(&str, TensorF32)],
    shape: &[usize],
    want: &[f32],
    tol: f32,
) {
    let bytes = case.bytes(opset, shape.len());
    let named: Vec<(String, TensorF32)> = inputs.iter().map(|(n, t)| (n.to_string(), t.clone())).collect();
    let tract = TractModel::load(&bytes).expect("tract loads the graph");
    let out = tract.run(&named).expect("tract runs the graph");
    let y = &out[0].1;
    assert_eq!(y.shape, shape, "tract shape, opset {}", opset.version());
    assert!(
        close(&y.data, want, tol),
        "tract, opset {}: got {:?}, want {:?}",
        opset.version(),
        y.data,
        want
    );
    let mut ort = OrtModel::load(&bytes).expect("onnxruntime loads the graph");
    let out = ort.run(&named).expect("onnxruntime runs the graph");
    let y = &out[0].1;
    assert_eq!(y.shape, shape, "onnxruntime shape, opset {}", opset.version());
    assert!(
        close(&y.data, want, tol),
        "onnxruntime, opset {}: got {:?}, want {:?}",
        opset.version(),
        y.data,
        want
    );
}
