//! One pre-LN decoder layer over the aligned tokens {Ego_{t+k}}: causal self-attention, optional
//! cross-attention to Env_t, FFN. Runs either over the whole sequence (training, `decoder_full`)
//! or one step at a time with the self-attention keys/values of the earlier steps cached.

use super::attention::{causal_mask, Ffn, Mha};
use super::init::Init;
use burn::module::Module;
use burn::nn::LayerNorm;
use burn::tensor::Tensor;

/// Keys and values [B, h, T, d_head] of one attention.
pub type KeyValue = (Tensor<4>, Tensor<4>);

#[derive(Module, Debug)]
pub struct DecoderLayer {
    pub norm_self: LayerNorm,
    pub self_attn: Mha,
    pub norm_cross: Option<LayerNorm>,
    pub cross_attn: Option<Mha>,
    pub norm_ffn: LayerNorm,
    pub ffn: Ffn,
}

impl DecoderLayer {
    pub fn new(init: &mut Init, d: usize, n_heads: usize, d_ffn: usize, cross_attention: bool) -> Self {
        let norm_self = init.layer_norm(d);
        let self_attn = Mha::new(init, d, n_heads);
        let (norm_cross, cross_attn) = if cross_attention {
            (Some(init.layer_norm(d)), Some(Mha::new(init, d, n_heads)))
        } else {
            (None, None)
        };
        Self {
            norm_self,
            self_attn,
            norm_cross,
            cross_attn,
            norm_ffn: init.layer_norm(d),
            ffn: Ffn::new(init, d, d_ffn),
        }
    }

    /// The cross-attention keys/values of Env_t [B, n_env, d] (no LayerNorm): `memory.{i}`.
    pub fn memory(&self, env: Tensor<3>) -> Option<KeyValue> {
        self.cross_attn.as_ref().map(|attn| attn.key_value(env))
    }

    fn cross_and_ffn(&self, mut x: Tensor<3>, memory: Option<&KeyValue>) -> Tensor<3> {
        if let (Some(norm), Some(attn), Some((k, v))) = (&self.norm_cross, &self.cross_attn, memory) {
            x = x.clone() + attn.attend_kv(norm.forward(x), k.clone(), v.clone(), None);
        }
        x.clone() + self.ffn.forward(self.norm_ffn.forward(x))
    }

    /// The whole sequence [B, T, d], causal. Also returns the self-attention keys/values.
    pub fn forward_full(&self, x: Tensor<3>, memory: Option<&KeyValue>) -> (Tensor<3>, KeyValue) {
        let t = x.dims()[1];
        let normed = self.norm_self.forward(x.clone());
        let (k, v) = self.self_attn.key_value(normed.clone());
        let mask = causal_mask(t, &x.device());
        let x = x + self.self_attn.attend_kv(normed, k.clone(), v.clone(), Some(mask));
        (self.cross_and_ffn(x, memory), (k, v))
    }

    /// One new token [B, 1, d] after `past` (keys/values of the earlier steps, or `None` for
    /// none): returns its output and the present keys/values (past ++ new, on axis 2).
    pub fn forward_step(
        &self,
        x: Tensor<3>,
        memory: Option<&KeyValue>,
        past: Option<&KeyValue>,
    ) -> (Tensor<3>, KeyValue) {
        let normed = self.norm_self.forward(x.clone());
        let (k_new, v_new) = self.self_attn.key_value(normed.clone());
        let (k, v) = match past {
            Some((pk, pv)) if pk.dims()[2] > 0 => (
                Tensor::cat(vec![pk.clone(), k_new], 2),
                Tensor::cat(vec![pv.clone(), v_new], 2),
            ),
            _ => (k_new, v_new),
        };
        let x = x + self.self_attn.attend_kv(normed, k.clone(), v.clone(), None);
        (self.cross_and_ffn(x, memory), (k, v))
    }
}
