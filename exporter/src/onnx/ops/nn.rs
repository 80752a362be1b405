//! Neural-network operators: Conv (with batch-norm folded into its weight and bias), MaxPool,
//! Softmax, ReduceMean, and LayerNormalization — native from opset 17, decomposed into
//! ReduceMean/Sub/Mul/Add/Sqrt/Div before it.

use super::math::{add, div, mul, sqrt, sub};
use crate::onnx::{Attr, BuildError, GraphBuilder, Value};

/// A 2-D convolution (NCHW), symmetric padding, no groups or dilation.
pub fn conv2d(
    b: &mut GraphBuilder,
    x: &Value,
    w: &Value,
    bias: Option<&Value>,
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 2],
) -> Result<Value, BuildError> {
    let mut inputs = vec![x, w];
    if let Some(c) = bias {
        inputs.push(c);
    }
    let attrs = [
        ("kernel_shape", Attr::Ints(vec![kernel[0] as i64, kernel[1] as i64])),
        ("strides", Attr::Ints(vec![stride[0] as i64, stride[1] as i64])),
        (
            "pads",
            Attr::Ints(vec![pad[0] as i64, pad[1] as i64, pad[0] as i64, pad[1] as i64]),
        ),
        ("dilations", Attr::Ints(vec![1, 1])),
        ("group", Attr::Int(1)),
    ];
    let doc = format!("conv {}×{} stride {} pad {}", kernel[0], kernel[1], stride[0], pad[0]);
    b.node("Conv", &inputs, &attrs, &doc)
}

/// The parameters and running statistics of an inference-mode batch norm.
#[derive(Debug, Clone, Copy)]
pub struct BatchNormParams<'a> {
    pub gamma: &'a [f32],
    pub beta: &'a [f32],
    pub mean: &'a [f32],
    pub var: &'a [f32],
    pub eps: f64,
}

/// Folds an inference-mode batch norm into the convolution before it.
///
/// `w` is [out, in, kh, kw] and `bias` (if any) [out]; the result computes
/// `gamma · (conv(x) - mean) / sqrt(var + eps) + beta`.
pub fn fold_batch_norm(
    w: &[f32],
    out_channels: usize,
    bias: Option<&[f32]>,
    bn: &BatchNormParams,
) -> Result<(Vec<f32>, Vec<f32>), BuildError> {
    let BatchNormParams {
        gamma,
        beta,
        mean,
        var,
        eps,
    } = *bn;
    let n = out_channels;
    if gamma.len() != n || beta.len() != n || mean.len() != n || var.len() != n || bias.is_some_and(|c| c.len() != n) {
        return Err(BuildError::Shape(format!(
            "batch norm over {n} channels has parameters of other lengths"
        )));
    }
    if n == 0 || !w.len().is_multiple_of(n) {
        return Err(BuildError::Shape(format!(
            "conv weight of {} values does not split into {n} output channels",
            w.len()
        )));
    }
    let per = w.len() / n;
    let mut w2 = Vec::with_capacity(w.len());
    let mut b2 = Vec::with_capacity(n);
    for o in 0..n {
        // In f64, then rounded once: the folded weights are as close to the exact fold as f32 allows.
        let scale = gamma[o] as f64 / (var[o] as f64 + eps).sqrt();
        w2.extend(w[o * per..(o + 1) * per].iter().map(|&v| (v as f64 * scale) as f32));
        let b0 = bias.map(|c| c[o] as f64).unwrap_or(0.0);
        b2.push(((b0 - mean[o] as f64) * scale + beta[o] as f64) as f32);
    }
    Ok((w2, b2))
}

/// Max pooling (NCHW), symmetric padding.
pub fn max_pool(
    b: &mut GraphBuilder,
    x: &Value,
    kernel: usize,
    stride: usize,
    pad: usize,
) -> Result<Value, BuildError> {
    let (k, s, p) = (kernel as i64, stride as i64, pad as i64);
    let attrs = [
        ("kernel_shape", Attr::Ints(vec![k, k])),
        ("strides", Attr::Ints(vec![s, s])),
        ("pads", Attr::Ints(vec![p, p, p, p])),
    ];
    b.node(
        "MaxPool",
        &[x],
        &attrs,
        &format!("max-pool {kernel}×{kernel} stride {stride} pad {pad}"),
    )
}

/// Softmax over the last axis. Opsets before 13 flatten from `axis` on, which for the last axis
/// is the same computation, so one attribute serves every opset.
pub fn softmax_last(b: &mut GraphBuilder, x: &Value) -> Result<Value, BuildError> {
    b.node(
        "Softmax",
        &[x],
        &[("axis", Attr::Int(-1))],
        "softmax over the last axis",
    )
}

/// Mean over `axes`, keeping them (axes as an attribute before opset 18, as an input from 18).
pub fn reduce_mean(b: &mut GraphBuilder, x: &Value, axes: &[i64]) -> Result<Value, BuildError> {
    let doc = format!("mean over axes {axes:?}, kept");
    if b.opset().reduce_axes_as_input() {
        let a = b.const_i64("axes", axes)?;
        b.node("ReduceMean", &[x, &a], &[("keepdims", Attr::Int(1))], &doc)
    } else {
        b.node(
            "ReduceMean",
            &[x],
            &[("axes", Attr::Ints(axes.to_vec())), ("keepdims", Attr::Int(1))],
            &doc,
        )
    }
}

/// Layer normalisation over the last axis: `(x - mean) / sqrt(var + eps) · gamma + beta`, with the
/// biased variance. Opset 17 on: the LayerNormalization operator; earlier: its decomposition.
pub fn layer_norm(b: &mut GraphBuilder, x: &Value, gamma: &Value, beta: &Value, eps: f32) -> Result<Value, BuildError> {
    if b.opset().has_layer_normalization() {
        layer_norm_native(b, x, gamma, beta, eps)
    } else {
        layer_norm_decomposed(b, x, gamma, beta, eps)
    }
}

/// The LayerNormalization operator (opset 17); refuses earlier opsets naming it.
pub fn layer_norm_native(
    b: &mut GraphBuilder,
    x: &Value,
    gamma: &Value,
    beta: &Value,
    eps: f32,
) -> Result<Value, BuildError> {
    b.opset().require("LayerNormalization", 17)?;
    let attrs = [("axis", Attr::Int(-1)), ("epsilon", Attr::Float(eps))];
    b.node(
        "LayerNormalization",
        &[x, gamma, beta],
        &attrs,
        "layer norm over the last axis",
    )
}

/// LayerNormalization written with opset-11 operators.
pub fn layer_norm_decomposed(
    b: &mut GraphBuilder,
    x: &Value,
    gamma: &Value,
    beta: &Value,
    eps: f32,
) -> Result<Value, BuildError> {
    let mean = reduce_mean(b, x, &[-1])?;
    let centred = sub(b, x, &mean)?;
    // The square as a product: exact, and the same rounding as x·x in any runtime.
    let sq = mul(b, &centred, &centred)?;
    let var = reduce_mean(b, &sq, &[-1])?;
    let e = b.scalar_f32("epsilon", eps)?;
    let var_eps = add(b, &var, &e)?;
    let std = sqrt(b, &var_eps)?;
    let normed = div(b, &centred, &std)?;
    let scaled = mul(b, &normed, gamma)?;
    add(b, &scaled, beta)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::onnx::ops::testing::{check_both, check_both_opset, f32_in, Case};
    use crate::onnx::Opset;
    use tisa_runtime::Tensor;

    #[test]
    fn conv_against_hand_computation() {
        // One 3×3 input channel, one output channel, 2×2 kernel of ones, stride 1, no pad, bias 1.
        let x = Tensor::new(vec![1, 1, 3, 3], (1..=9).map(|v| v as f32).collect()).unwrap();
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[1, 1, 3, 3])?;
            let w = b.initializer_f32("w", &[1, 1, 2, 2], &[1.0; 4], "W")?;
            let c = b.initializer_f32("c", &[1], &[1.0], "b")?;
            conv2d(b, &xi, &w, Some(&c), [2, 2], [1, 1], [0, 0])
        });
        // windows: 1+2+4+5=12, 2+3+5+6=16, 4+5+7+8=24, 5+6+8+9=28, each +1
        check_both(
            &case,
            &[("x", x.clone())],
            &[1, 1, 2, 2],
            &[13.0, 17.0, 25.0, 29.0],
            1e-5,
        );
        // 3×3 kernel, stride 2, pad 1 on the same input: centre weight only → picks x[0,0], x[0,2], x[2,0], x[2,2].
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[1, 1, 3, 3])?;
            let mut k = [0.0; 9];
            k[4] = 2.0;
            let w = b.initializer_f32("w", &[1, 1, 3, 3], &k, "W")?;
            conv2d(b, &xi, &w, None, [3, 3], [2, 2], [1, 1])
        });
        check_both(&case, &[("x", x)], &[1, 1, 2, 2], &[2.0, 6.0, 14.0, 18.0], 1e-5);
    }

    #[test]
    fn batch_norm_fold_matches_the_formula() {
        // Two output channels, weight per channel [1 value].
        let bn = BatchNormParams {
            gamma: &[1.0, 3.0],
            beta: &[0.5, 0.0],
            mean: &[1.0, -2.0],
            var: &[3.0, 0.0],
            eps: 1.0,
        };
        let (w, c) = fold_batch_norm(&[2.0, -1.0], 2, None, &bn).unwrap();
        // channel 0: scale 1/2 → w 1, b (0-1)/2+0.5 = 0; channel 1: scale 3/1 → w -3, b (0+2)·3 = 6
        assert_eq!(w, vec![1.0, -3.0]);
        assert_eq!(c, vec![0.0, 6.0]);
        let short = BatchNormParams {
            gamma: &[1.0],
            beta: &[0.0; 2],
            mean: &[0.0; 2],
            var: &[1.0; 2],
            eps: 1e-5,
        };
        assert!(fold_batch_norm(&[1.0; 4], 2, None, &short).is_err());
    }

    #[test]
    fn max_pool_against_hand_computation() {
        let x = Tensor::new(vec![1, 1, 4, 4], (0..16).map(|v| v as f32).collect()).unwrap();
        let case = Case::new(|b| {
            let xi = f32_in(b, "x", &[1, 1, 4, 4])?;
            max_pool(b, &xi, 3, 2, 1)
        });
        // windows centred at (0,0),(0,2),(2,0),(2,2) with padding: maxima 5, 7, 13, 15
        check_both(&case, &[("x", x)], &[1, 1, 2, 2], &[5.0, 7.0, 13.0, 15.0], 0.0);
    }

    #[test]
    fn softmax_against_hand_computation() {
        let x = Tensor::new(vec![2, 2], vec![0.0, 0.0, 0.0, 2.0f32.ln()]).unwrap();
        for opset in [11, 13, 17] {
            let case = Case::new(|b| {
                let xi = f32_in(b, "x", &[2, 2])?;
                softmax_last(b, &xi)
            });
            check_both_opset(
                &case,
                Opset::new(opset).unwrap(),
                &[("x", x.clone())],
                &[2, 2],
                &[0.5, 0.5, 1.0 / 3.0, 2.0 / 3.0],
                1e-6,
            );
        }
    }

    #[test]
    fn reduce_mean_in_both_signatures() {
        let x = Tensor::new(vec![2, 3], vec![1.0, 2.0, 3.0, -3.0, 0.0, 6.0]).unwrap();
        for opset in [13, 18] {
            let case = Case::new(|b| {
                let xi = f32_in(b, "x", &[2, 3])?;
                reduce_mean(b, &xi, &[-1])
            });
            check_both_opset(
                &case,
                Opset::new(opset).unwrap(),
                &[("x", x.clone())],
                &[2, 1],
                &[2.0, 1.0],
                1e-6,
            );
        }
    }

    #[test]
    fn layer_norm_native_and_decomposed() {
        // Row [1, 2, 3, 6]: mean 3, var (4+1+0+9)/4 = 3.5.
        let x = Tensor::new(vec![1, 4], vec![1.0, 2.0, 3.0, 6.0]).unwrap();
        let eps = 1e-5f32;
        let gamma = [1.0f32, 2.0, 0.5, 1.0];
        let beta = [0.0f32, 1.0, 0.0, -1.0];
        let s = (3.5f64 + eps as f64).sqrt();
        let want: Vec<f32> = [1.0f64, 2.0, 3.0, 6.0]
            .iter()
            .zip(gamma.iter().zip(beta.iter()))
            .map(|(&v, (&g, &bb))| (((v - 3.0) / s) * g as f64 + bb as f64) as f32)
            .collect();
        for opset in [13, 14, 17, 18, 21] {
            let case = Case::new(move |b| {
                let xi = f32_in(b, "x", &[1, 4])?;
                let g = b.initializer_f32("gamma", &[4], &gamma, "gamma")?;
                let bb = b.initializer_f32("beta", &[4], &beta, "beta")?;
                layer_norm(b, &xi, &g, &bb, eps)
            });
            check_both_opset(
                &case,
                Opset::new(opset).unwrap(),
                &[("x", x.clone())],
                &[1, 4],
                &want,
                1e-5,
            );
        }
        // The native operator refuses opsets before 17, naming itself.
        let mut b = GraphBuilder::new("g", Opset::new(14).unwrap());
        let xi = f32_in(&mut b, "x", &[1, 4]).unwrap();
        let g = b.initializer_f32("gamma", &[4], &gamma, "").unwrap();
        let e = layer_norm_native(&mut b, &xi, &g, &g, eps).unwrap_err().to_string();
        assert!(e.contains("LayerNormalization"), "{e}");
    }
}
