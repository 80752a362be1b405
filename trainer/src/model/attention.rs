//! Multi-head scaled dot-product attention written out by hand, so that its parameter names and
//! math are exactly those of docs/architecture.md: `Mha = { query, key, value, out }`, heads
//! split as [B, T, h, d_head] → [B, h, T, d_head], softmax(q kᵀ / √d_head) v.

use super::init::Init;
use burn::module::Module;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::activation::{relu, softmax};
use burn::tensor::{Bool, Tensor};

/// Added to masked scores before the softmax: exp underflows to exactly 0.
pub const MASK_VALUE: f32 = -1.0e9;

/// [B, T, d] → [B, h, T, d_head].
pub fn split_heads(x: Tensor<3>, heads: usize) -> Tensor<4> {
    let [b, t, d] = x.dims();
    x.reshape([b, t, heads, d / heads]).swap_dims(1, 2)
}

/// [B, h, T, d_head] → [B, T, d].
pub fn merge_heads(x: Tensor<4>) -> Tensor<3> {
    let [b, h, t, dh] = x.dims();
    x.swap_dims(1, 2).reshape([b, t, h * dh])
}

/// softmax(q kᵀ / √d_head [masked]) v over [B, h, Tq, d_head] × [B, h, Tk, d_head].
/// `mask` is true where a query may NOT look ([Tq, Tk], broadcast over batch and heads).
pub fn attend(q: Tensor<4>, k: Tensor<4>, v: Tensor<4>, mask: Option<Tensor<2, Bool>>) -> Tensor<4> {
    let [b, h, tq, dh] = q.dims();
    let tk = k.dims()[2];
    let scale = 1.0 / (dh as f64).sqrt();
    let mut scores = q.matmul(k.swap_dims(2, 3)).mul_scalar(scale);
    if let Some(mask) = mask {
        let mask = mask.unsqueeze_dims::<4>(&[0, 1]).expand([b, h, tq, tk]);
        scores = scores.mask_fill(mask, MASK_VALUE);
    }
    softmax(scores, 3).matmul(v)
}

/// The causal mask of a sequence of `t` tokens: true above the diagonal (burn's `tril_mask` is
/// false on the lower triangle and the diagonal, true elsewhere).
pub fn causal_mask(t: usize, device: &burn::tensor::Device) -> Tensor<2, Bool> {
    Tensor::<2, Bool>::tril_mask([t, t], 0, device)
}

#[derive(Module, Debug)]
pub struct Mha {
    pub query: Linear,
    pub key: Linear,
    pub value: Linear,
    pub out: Linear,
    pub n_heads: usize,
}

impl Mha {
    pub fn new(init: &mut Init, d: usize, n_heads: usize) -> Self {
        Self {
            query: init.linear(d, d),
            key: init.linear(d, d),
            value: init.linear(d, d),
            out: init.linear(d, d),
            n_heads,
        }
    }

    /// Keys and values of `mem` [B, T, d], split into heads: what the cache and the encoder's
    /// `memory.{i}` hold.
    pub fn key_value(&self, mem: Tensor<3>) -> (Tensor<4>, Tensor<4>) {
        let k = split_heads(self.key.forward(mem.clone()), self.n_heads);
        let v = split_heads(self.value.forward(mem), self.n_heads);
        (k, v)
    }

    /// Attention of `x` [B, Tq, d] over precomputed keys/values [B, h, Tk, d_head].
    pub fn attend_kv(&self, x: Tensor<3>, k: Tensor<4>, v: Tensor<4>, mask: Option<Tensor<2, Bool>>) -> Tensor<3> {
        let q = split_heads(self.query.forward(x), self.n_heads);
        self.out.forward(merge_heads(attend(q, k, v, mask)))
    }

    /// Attention of `x` over `mem` (keys and values projected from `mem`).
    pub fn forward(&self, x: Tensor<3>, mem: Tensor<3>, mask: Option<Tensor<2, Bool>>) -> Tensor<3> {
        let (k, v) = self.key_value(mem);
        self.attend_kv(x, k, v, mask)
    }
}

#[derive(Module, Debug)]
pub struct Ffn {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Ffn {
    pub fn new(init: &mut Init, d: usize, d_ffn: usize) -> Self {
        Self {
            fc1: init.linear(d, d_ffn),
            fc2: init.linear(d_ffn, d),
        }
    }

    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(relu(self.fc1.forward(x)))
    }
}

/// A learnable query attending a token set (paper Eq. 4):
/// `h = q + attn(norm_q(q), norm_kv(mem))`, `out = h + ffn(norm_ffn(h))`.
#[derive(Module, Debug)]
pub struct QueryBlock {
    pub norm_q: LayerNorm,
    pub norm_kv: LayerNorm,
    pub norm_ffn: LayerNorm,
    pub attn: Mha,
    pub ffn: Ffn,
}

impl QueryBlock {
    pub fn new(init: &mut Init, d: usize, n_heads: usize, d_ffn: usize) -> Self {
        Self {
            norm_q: init.layer_norm(d),
            norm_kv: init.layer_norm(d),
            norm_ffn: init.layer_norm(d),
            attn: Mha::new(init, d, n_heads),
            ffn: Ffn::new(init, d, d_ffn),
        }
    }

    /// `q` [B, Tq, d] over `mem` [B, Tk, d].
    pub fn forward(&self, q: Tensor<3>, mem: Tensor<3>) -> Tensor<3> {
        let h = q.clone()
            + self
                .attn
                .forward(self.norm_q.forward(q), self.norm_kv.forward(mem), None);
        h.clone() + self.ffn.forward(self.norm_ffn.forward(h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, Tolerance};

    #[test]
    fn heads_split_and_merge_round_trip() {
        let device = Device::flex();
        let x = Tensor::<3>::random([2, 5, 12], Distribution::Default, &device);
        let y = merge_heads(split_heads(x.clone(), 3));
        y.into_data().assert_eq(&x.into_data(), true);
    }

    #[test]
    fn attention_matches_a_hand_computation() {
        // One head, one query, two keys: weights softmax([1, 0] / √2)·… on values [1], [3].
        let device = Device::flex();
        let q = Tensor::<4>::from_floats([[[[1.0, 1.0]]]], &device);
        let k = Tensor::<4>::from_floats([[[[1.0, 0.0], [0.0, 0.0]]]], &device);
        let v = Tensor::<4>::from_floats([[[[1.0, 0.0], [3.0, 0.0]]]], &device);
        let out = attend(q, k, v, None);
        let w0 = 1.0 / (1.0 + (-1.0f64 / 2f64.sqrt()).exp());
        let expected = w0 * 1.0 + (1.0 - w0) * 3.0;
        out.slice([0..1, 0..1, 0..1, 0..1])
            .reshape([1])
            .into_data()
            .assert_approx_eq::<f32>(
                &burn::tensor::TensorData::from([expected as f32]),
                Tolerance::absolute(1e-6),
            );
    }

    #[test]
    fn causal_mask_is_strictly_upper() {
        let device = Device::flex();
        let m = causal_mask(3, &device).into_data();
        let v: Vec<bool> = m.try_to_vec().unwrap_or_default();
        assert_eq!(v, vec![false, true, true, false, false, true, false, false, false]);
    }
}
