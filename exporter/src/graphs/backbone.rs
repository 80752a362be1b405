//! The ResNet-style backbone in ONNX: ConvBn (batch norm folded into the conv), basic blocks,
//! the optional stem max-pool — the structure of `tisa_trainer::model::backbone`.

use super::ctx::Ctx;
use crate::error::ExportError;
use crate::onnx::{ops, Value};
use tisa_core::BackboneConfig;

/// One ConvBn: a k×k convolution with padding k/2 and no bias, then batch norm with `bn_eps`.
#[derive(Debug, Clone, Copy)]
pub struct ConvBnSpec {
    pub c_in: usize,
    pub c_out: usize,
    pub kernel: usize,
    pub stride: usize,
    pub bn_eps: f64,
}

/// `bn(conv(x))` with the batch norm folded: one Conv with bias.
pub fn conv_bn(c: &mut Ctx, path: &str, spec: ConvBnSpec, x: &Value) -> Result<Value, ExportError> {
    let ConvBnSpec {
        c_in,
        c_out,
        kernel,
        stride,
        bn_eps,
    } = spec;
    let w = c.param_values(&format!("{path}.conv.weight"), &[c_out, c_in, kernel, kernel])?;
    let gamma = c.param_values(&format!("{path}.bn.gamma"), &[c_out])?;
    let beta = c.param_values(&format!("{path}.bn.beta"), &[c_out])?;
    let mean = c.param_values(&format!("{path}.bn.running_mean"), &[c_out])?;
    let var = c.param_values(&format!("{path}.bn.running_var"), &[c_out])?;
    if var.iter().any(|&v| (v as f64) + bn_eps <= 0.0) {
        return Err(ExportError::Checkpoint {
            path: format!("{path}.bn.running_var"),
            message: "running variance + ε is not positive".into(),
        });
    }
    let bn = ops::BatchNormParams {
        gamma: &gamma,
        beta: &beta,
        mean: &mean,
        var: &var,
        eps: bn_eps,
    };
    let (wf, bf) = ops::fold_batch_norm(&w, c_out, None, &bn)?;
    c.scoped(path, |c| {
        let wv = c.derived(
            &format!("{path}.conv.weight+bn"),
            &[c_out, c_in, kernel, kernel],
            &wf,
            &format!("{path}.conv.weight with {path}.bn folded in"),
        )?;
        let bv = c.derived(
            &format!("{path}.conv.bias+bn"),
            &[c_out],
            &bf,
            &format!("bias of {path}.bn folded into the conv"),
        )?;
        Ok(ops::conv2d(
            &mut c.b,
            x,
            &wv,
            Some(&bv),
            [kernel, kernel],
            [stride, stride],
            [kernel / 2, kernel / 2],
        )?)
    })
}

/// `ReLU(conv2(ReLU(conv1(x))) + skip)`.
fn basic_block(
    c: &mut Ctx,
    path: &str,
    c_in: usize,
    c_out: usize,
    stride: usize,
    bn_eps: f64,
    x: &Value,
) -> Result<Value, ExportError> {
    let skip = if stride != 1 || c_in != c_out {
        conv_bn(
            c,
            &format!("{path}.downsample"),
            ConvBnSpec {
                c_in,
                c_out,
                kernel: 1,
                stride,
                bn_eps,
            },
            x,
        )?
    } else {
        x.clone()
    };
    let h = conv_bn(
        c,
        &format!("{path}.conv1"),
        ConvBnSpec {
            c_in,
            c_out,
            kernel: 3,
            stride,
            bn_eps,
        },
        x,
    )?;
    let h = ops::relu(&mut c.b, &h)?;
    let h = conv_bn(
        c,
        &format!("{path}.conv2"),
        ConvBnSpec {
            c_in: c_out,
            c_out,
            kernel: 3,
            stride: 1,
            bn_eps,
        },
        &h,
    )?;
    let s = ops::add(&mut c.b, &h, &skip)?;
    Ok(ops::relu(&mut c.b, &s)?)
}

/// [B, C, H, W] → [B, c_last, H / stride, W / stride].
pub fn backbone(
    c: &mut Ctx,
    path: &str,
    in_channels: usize,
    cfg: &BackboneConfig,
    bn_eps: f64,
    x: &Value,
) -> Result<Value, ExportError> {
    backbone_tapped(c, path, in_channels, cfg, bn_eps, x, &mut Vec::new())
}

/// [`backbone`], also returning the intermediate feature maps by module path in `taps`: the
/// stem (after its ReLU), the stem pool, and every basic block's output (for layer-by-layer
/// numeric comparisons, see `examples/backbone_probe.rs`).
pub fn backbone_tapped(
    c: &mut Ctx,
    path: &str,
    in_channels: usize,
    cfg: &BackboneConfig,
    bn_eps: f64,
    x: &Value,
    taps: &mut Vec<(String, Value)>,
) -> Result<Value, ExportError> {
    let mut x = conv_bn(
        c,
        &format!("{path}.stem"),
        ConvBnSpec {
            c_in: in_channels,
            c_out: cfg.stem_channels,
            kernel: cfg.stem_kernel,
            stride: 2,
            bn_eps,
        },
        x,
    )?;
    x = ops::relu(&mut c.b, &x)?;
    taps.push((format!("{path}.stem"), x.clone()));
    if cfg.stem_max_pool {
        x = c.scoped(&format!("{path}.stem_pool"), |c| {
            Ok(ops::max_pool(&mut c.b, &x, 3, 2, 1)?)
        })?;
        taps.push((format!("{path}.stem_pool"), x.clone()));
    }
    let mut c_in = cfg.stem_channels;
    for (s, (&c_out, &blocks)) in cfg.stage_channels.iter().zip(&cfg.blocks_per_stage).enumerate() {
        for blk in 0..blocks {
            let stride = if blk == 0 { cfg.stage_stride(s) } else { 1 };
            let p = format!("{path}.stages.{s}.{blk}");
            x = basic_block(c, &p, c_in, c_out, stride, bn_eps, &x)?;
            taps.push((p, x.clone()));
            c_in = c_out;
        }
    }
    Ok(x)
}
