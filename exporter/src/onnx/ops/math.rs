//! Elementwise arithmetic and matrix products: Add, Sub, Mul, Div, Pow, Sqrt, Relu, MatMul, Gemm.
//! All of them exist unchanged from opset 7 (broadcasting) or 13 (wider types), so none refuses
//! an opset the exporter writes.

use crate::onnx::{Attr, BuildError, GraphBuilder, Value};

pub fn add(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Add", &[x, y], &[], "x + y (broadcast)")
}

pub fn sub(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Sub", &[x, y], &[], "x - y (broadcast)")
}

pub fn mul(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Mul", &[x, y], &[], "x · y (broadcast)")
}

pub fn div(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Div", &[x, y], &[], "x / y (broadcast)")
}

pub fn pow(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("Pow", &[x, y], &[], "x ^ y")
}

pub fn sqrt(b: &mut GraphBuilder, x: &Value) -> Result<Value, BuildError> {
    b.node("Sqrt", &[x], &[], "√x")
}

pub fn relu(b: &mut GraphBuilder, x: &Value) -> Result<Value, BuildError> {
    b.node("Relu", &[x], &[], "max(x, 0)")
}

/// Batched matrix product with numpy broadcasting of the leading axes.
pub fn matmul(b: &mut GraphBuilder, x: &Value, y: &Value) -> Result<Value, BuildError> {
    b.node("MatMul", &[x, y], &[], "x · y")
}

/// `x · W + bias` for a 2-D `x` (Gemm; `W` is [d_in, d_out], burn's Linear layout, so no transpose).
pub fn gemm(b: &mut GraphBuilder, x: &Value, w: &Value, bias: Option<&Value>) -> Result<Value, BuildError> {
    let mut inputs = vec![x, w];
    if let Some(c) = bias {
        inputs.push(c);
    }
    b.node(
        "Gemm",
        &inputs,
        &[("alpha", Attr::Float(1.0)), ("beta", Attr::Float(1.0))],
        "x · W + b (2-D)",
    )
}

/// `x · W + bias` for an `x` of any rank ≥ 2: MatMul, then Add.
pub fn linear(b: &mut GraphBuilder, x: &Value, w: &Value, bias: Option<&Value>) -> Result<Value, BuildError> {
    let y = matmul(b, x, w)?;
    match bias {
        Some(c) => add(b, &y, c),
        None => Ok(y),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::ops::testing::{check_both, f32_in, Case};
    use tisa_runtime::Tensor;

    #[test]
    fn elementwise_against_hand_values() {
        let x = Tensor::new(vec![2, 2], vec![1.0, -2.0, 3.0, 4.0]).unwrap();
        let y = Tensor::new(vec![2], vec![2.0, 0.5]).unwrap();
        type Op = fn(&mut GraphBuilder, &Value, &Value) -> Result<Value, BuildError>;
        let cases: [(Op, Vec<f32>); 5] = [
            (add, vec![3.0, -1.5, 5.0, 4.5]),
            (sub, vec![-1.0, -2.5, 1.0, 3.5]),
            (mul, vec![2.0, -1.0, 6.0, 2.0]),
            (div, vec![0.5, -4.0, 1.5, 8.0]),
            (pow, vec![1.0, f32::NAN, 9.0, 2.0]),
        ];
        for (op, want) in cases {
            let case = Case::new(|b| {
                let xi = f32_in(b, "x", &[2, 2])?;
                let yi = f32_in(b, "y", &[2])?;
                op(b, &xi, &yi)
            });
            // (-2)^0.5 is NaN in every runtime; compare the others.
            check_both(&case, &[("x", x.clone()), ("y", y.clone())], &[2, 2], &want, 1e-6);
        }
    }

    #[test]
    fn sqrt_and_relu() {
        let x = Tensor::new(vec![4], vec![4.0, 0.25, 9.0, 0.0]).unwrap();
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[4])?;
            sqrt(b, &xi)
        });
        check_both(&case, &[("x", x)], &[4], &[2.0, 0.5, 3.0, 0.0], 1e-6);
        let x = Tensor::new(vec![4], vec![-1.0, 0.5, -0.0, 3.0]).unwrap();
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[4])?;
            relu(b, &xi)
        });
        check_both(&case, &[("x", x)], &[4], &[0.0, 0.5, 0.0, 3.0], 0.0);
    }

    #[test]
    fn matmul_gemm_and_linear() {
        // x [2, 3] · W [3, 2] + b [2]
        let x = Tensor::new(vec![2, 3], vec![1.0, 2.0, 3.0, -1.0, 0.0, 1.0]).unwrap();
        let w = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let bias = [0.5, -0.5];
        // row 0: [1+3, 2+3] = [4, 5]; row 1: [-1+1, 0+1] = [0, 1]
        let plain = [4.0, 5.0, 0.0, 1.0];
        let with_bias = [4.5, 4.5, 0.5, 0.5];
        let mm = Case::new(move |b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            let wi = b.initializer_f32("w", &[3, 2], &w, "W")?;
            matmul(b, &xi, &wi)
        });
        check_both(&mm, &[("x", x.clone())], &[2, 2], &plain, 1e-6);
        let g = Case::new(move |b| {
            let xi = f32_in(b, "x", &[2, 3])?;
            let wi = b.initializer_f32("w", &[3, 2], &w, "W")?;
            let bi = b.initializer_f32("b", &[2], &bias, "b")?;
            gemm(b, &xi, &wi, Some(&bi))
        });
        check_both(&g, &[("x", x.clone())], &[2, 2], &with_bias, 1e-6);
        // Rank 3: [1, 2, 3] through linear.
        let x3 = Tensor::new(vec![1, 2, 3], x.data.clone()).unwrap();
        let l = Case::new(move |b| {
            let xi = f32_in(b, "x", &[1, 2, 3])?;
            let wi = b.initializer_f32("w", &[3, 2], &w, "W")?;
            let bi = b.initializer_f32("b", &[2], &bias, "b")?;
            linear(b, &xi, &wi, Some(&bi))
        });
        check_both(&l, &[("x", x3)], &[1, 2, 2], &with_bias, 1e-6);
    }
}
