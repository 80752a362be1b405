//! The model's building blocks in ONNX, with the math of the trainer (docs/architecture.md):
//! Linear (x W + b, W [d_in, d_out]), LayerNorm (ε = 1e-5), Ffn, and multi-head attention
//! split as [B, T, h, d_head] → [B, h, T, d_head], softmax(q kᵀ / √d_head, masked) v.

use super::ctx::Ctx;
use crate::error::ExportError;
use crate::onnx::{ops, Value};

/// LayerNorm ε of the model contract.
pub const LAYER_NORM_EPS: f32 = 1e-5;
/// What the trainer writes into masked attention scores (exp underflows to exactly 0).
pub const MASK_VALUE: f32 = -1.0e9;

/// `x · {path}.weight + {path}.bias`.
pub fn linear(c: &mut Ctx, path: &str, d_in: usize, d_out: usize, x: &Value) -> Result<Value, ExportError> {
    c.scoped(path, |c| {
        let w = c.param(&format!("{path}.weight"), &[d_in, d_out])?;
        let bias = c.param(&format!("{path}.bias"), &[d_out])?;
        Ok(ops::linear(&mut c.b, x, &w, Some(&bias))?)
    })
}

pub fn layer_norm(c: &mut Ctx, path: &str, d: usize, x: &Value) -> Result<Value, ExportError> {
    c.scoped(path, |c| {
        let g = c.param(&format!("{path}.gamma"), &[d])?;
        let beta = c.param(&format!("{path}.beta"), &[d])?;
        Ok(ops::layer_norm(&mut c.b, x, &g, &beta, LAYER_NORM_EPS)?)
    })
}

/// `fc2(ReLU(fc1(x)))`.
pub fn ffn(c: &mut Ctx, path: &str, d: usize, d_ffn: usize, x: &Value) -> Result<Value, ExportError> {
    let h = linear(c, &format!("{path}.fc1"), d, d_ffn, x)?;
    let h = ops::relu(&mut c.b, &h)?;
    linear(c, &format!("{path}.fc2"), d_ffn, d, &h)
}

/// The head layout of attention.
#[derive(Debug, Clone, Copy)]
pub struct Heads {
    pub d: usize,
    pub n: usize,
}

impl Heads {
    pub fn d_head(self) -> usize {
        self.d / self.n
    }
}

/// [B, T, d] → [B, h, T, d_head].
pub fn split_heads(c: &mut Ctx, x: &Value, h: Heads) -> Result<Value, ExportError> {
    let r = ops::reshape(&mut c.b, x, &[0, -1, h.n as i64, h.d_head() as i64])?;
    Ok(ops::transpose(&mut c.b, &r, &[0, 2, 1, 3])?)
}

/// [B, h, T, d_head] → [B, T, d].
pub fn merge_heads(c: &mut Ctx, x: &Value, h: Heads) -> Result<Value, ExportError> {
    let t = ops::transpose(&mut c.b, x, &[0, 2, 1, 3])?;
    Ok(ops::reshape(&mut c.b, &t, &[0, -1, h.d as i64])?)
}

/// softmax(q kᵀ / √d_head [masked]) v. `mask` (bool, broadcast to the scores) is true where a
/// query may not look.
pub fn attend(
    c: &mut Ctx,
    q: &Value,
    k: &Value,
    v: &Value,
    mask: Option<&Value>,
    h: Heads,
) -> Result<Value, ExportError> {
    let b = &mut c.b;
    let kt = ops::transpose(b, k, &[0, 1, 3, 2])?;
    let scores = ops::matmul(b, q, &kt)?;
    let scale = b.scalar_f32("scale", (1.0 / (h.d_head() as f64).sqrt()) as f32)?;
    let mut scores = ops::mul(b, &scores, &scale)?;
    if let Some(m) = mask {
        let neg = b.scalar_f32("mask_value", MASK_VALUE)?;
        scores = ops::where_(b, m, &neg, &scores)?;
    }
    let p = ops::softmax_last(b, &scores)?;
    Ok(ops::matmul(b, &p, v)?)
}

/// The keys and values of `mem` [B, T, d] through `{path}.key` / `{path}.value`, split into heads.
pub fn key_value(c: &mut Ctx, path: &str, mem: &Value, h: Heads) -> Result<(Value, Value), ExportError> {
    let k = linear(c, &format!("{path}.key"), h.d, h.d, mem)?;
    let k = split_heads(c, &k, h)?;
    let v = linear(c, &format!("{path}.value"), h.d, h.d, mem)?;
    let v = split_heads(c, &v, h)?;
    Ok((k, v))
}

/// `{path}.out(merge(attend({path}.query(x), k, v)))`.
pub fn attend_kv(
    c: &mut Ctx,
    path: &str,
    x: &Value,
    k: &Value,
    v: &Value,
    mask: Option<&Value>,
    h: Heads,
) -> Result<Value, ExportError> {
    let q = linear(c, &format!("{path}.query"), h.d, h.d, x)?;
    let q = split_heads(c, &q, h)?;
    let a = c.scoped(path, |c| attend(c, &q, k, v, mask, h))?;
    let m = merge_heads(c, &a, h)?;
    linear(c, &format!("{path}.out"), h.d, h.d, &m)
}
