//! Time-Invariant Spatial Alignment (paper §III-B): the state embedding S_{t+k} and the slot
//! attention that turns the prospective token p_k = Ego_t + S_{t+k} into Ego_{t+k}.

use super::attention::{attend, merge_heads, split_heads};
use super::init::Init;
use burn::module::{Module, Param};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::activation::relu;
use burn::tensor::Tensor;

/// `S_{t+k} = fc2(ReLU(fc1(state_k / state_scale)))`, state = (x, y, v, θ) in the frame of t.
#[derive(Module, Debug)]
pub struct StateMlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl StateMlp {
    pub fn new(init: &mut Init, d: usize) -> Self {
        Self {
            fc1: init.linear(4, d),
            fc2: init.linear(d, d),
        }
    }

    /// `scaled` is the state already divided by `state_scale`: [.., 4] → [.., d].
    pub fn forward<const D: usize>(&self, scaled: Tensor<D>) -> Tensor<D> {
        self.fc2.forward(relu(self.fc1.forward(scaled)))
    }
}

/// `Ego_{t+k} = p_k + out(MHA(query(norm(p_k)), keys, values))` (`residual`; without it the
/// literal `out(MHA(…))`), with `m` learnable key/value slots shared across steps, split into
/// heads as they are (no key/value projection).
#[derive(Module, Debug)]
pub struct Tisa {
    pub norm: LayerNorm,
    pub query: Linear,
    pub out: Linear,
    pub keys: Param<Tensor<2>>,
    pub values: Param<Tensor<2>>,
    pub n_heads: usize,
    pub residual: bool,
}

impl Tisa {
    pub fn new(init: &mut Init, d: usize, n_heads: usize, slots: usize, residual: bool) -> Self {
        let bound = 1.0 / (d as f64).sqrt();
        Self {
            norm: init.layer_norm(d),
            query: init.linear(d, d),
            out: init.linear(d, d),
            keys: init.param([slots, d], bound),
            values: init.param([slots, d], bound),
            n_heads,
            residual,
        }
    }

    /// `p` [B, T, d] (prospective tokens) → the aligned tokens [B, T, d].
    pub fn forward(&self, p: Tensor<3>) -> Tensor<3> {
        let [b, _, _] = p.dims();
        let q = split_heads(self.query.forward(self.norm.forward(p.clone())), self.n_heads);
        let slots = |t: Tensor<2>| {
            let [m, d] = t.dims();
            split_heads(t.reshape([1, m, d]), self.n_heads).expand([b as i64, -1, -1, -1])
        };
        let k = slots(self.keys.val());
        let v = slots(self.values.val());
        let aligned = self.out.forward(merge_heads(attend(q, k, v, None)));
        if self.residual {
            p + aligned
        } else {
            aligned
        }
    }
}
