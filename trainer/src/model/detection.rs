//! The query-based detection head (paper §III-B, DETR-style): `detection_queries` learnable
//! queries attend each other, then cross-attend the BEV (+ camera) tokens Env_t; per query an MLP
//! gives a box and a linear layer the class logits (the object classes, then "no object").
//!
//! Training only: nothing downstream of the planner reads it, and the exporter leaves its
//! parameters (`det_head.*`) out of every graph.

use super::attention::{Mha, QueryBlock};
use super::init::Init;
use burn::module::{Module, Param};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::activation::relu;
use burn::tensor::Tensor;
use tisa_core::example::ObjectBox;

/// Object classes of `ObjectBox::class`: vehicle, pedestrian, cyclist. The head has one more
/// logit, "no object", at index `OBJECT_CLASSES`.
pub const OBJECT_CLASSES: usize = 3;
/// Box parameters: x, y (÷ the BEV range), sin θ, cos θ, length, width (÷ `SIZE_SCALE`).
pub const BOX_DIMS: usize = 6;
/// Metres of box size that map to 1: keeps the size terms on the scale of the others.
pub const SIZE_SCALE: f64 = 5.0;

/// A detection target: its class and its box in the head's parameterisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetTarget {
    pub class: usize,
    pub params: [f32; BOX_DIMS],
}

impl DetTarget {
    /// `object` (ego frame) as a target, positions divided by `range` (the BEV half-width);
    /// `None` for a class the head does not know.
    pub fn new(object: &ObjectBox, range: f64) -> Option<DetTarget> {
        let class = usize::from(object.class);
        if class >= OBJECT_CLASSES {
            return None;
        }
        let (s, c) = object.center.heading.sin_cos();
        let params = [
            object.center.x / range,
            object.center.y / range,
            s,
            c,
            object.length / SIZE_SCALE,
            object.width / SIZE_SCALE,
        ]
        .map(|v| v as f32);
        Some(DetTarget { class, params })
    }
}

/// The head's outputs for a batch: `boxes` [B, Q, BOX_DIMS] and `logits` [B, Q, OBJECT_CLASSES + 1].
#[derive(Debug, Clone)]
pub struct Detections {
    pub boxes: Tensor<3>,
    pub logits: Tensor<3>,
}

#[derive(Module, Debug)]
pub struct DetectionHead {
    /// The learnable object queries [Q, d].
    pub queries: Param<Tensor<2>>,
    /// Self-attention among the queries (pre-norm, residual): lets them split the objects
    /// between them instead of all reporting the most visible one.
    pub self_norm: LayerNorm,
    pub self_attn: Mha,
    /// Cross-attention over Env_t and a feed-forward block.
    pub cross: QueryBlock,
    pub out_norm: LayerNorm,
    pub box_hidden: Linear,
    pub box_out: Linear,
    pub class_out: Linear,
}

impl DetectionHead {
    pub fn new(init: &mut Init, d: usize, n_heads: usize, d_ffn: usize, queries: usize, token_init: f64) -> Self {
        Self {
            queries: init.param([queries, d], token_init),
            self_norm: init.layer_norm(d),
            self_attn: Mha::new(init, d, n_heads),
            cross: QueryBlock::new(init, d, n_heads, d_ffn),
            out_norm: init.layer_norm(d),
            box_hidden: init.linear(d, d),
            box_out: init.linear(d, BOX_DIMS),
            class_out: init.linear(d, OBJECT_CLASSES + 1),
        }
    }

    /// Boxes and class logits of every query over `env` [B, n_env, d].
    pub fn forward(&self, env: Tensor<3>) -> Detections {
        let b = env.dims()[0];
        let q = self.queries.val().unsqueeze_dim::<3>(0).expand([b as i64, -1, -1]);
        let normed = self.self_norm.forward(q.clone());
        let q = q + self.self_attn.forward(normed.clone(), normed, None);
        let x = self.out_norm.forward(self.cross.forward(q, env));
        let boxes = self.box_out.forward(relu(self.box_hidden.forward(x.clone())));
        let logits = self.class_out.forward(x);
        Detections { boxes, logits }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::Pose2;

    #[test]
    fn targets_are_normalised_and_unknown_classes_refused() {
        let object = ObjectBox {
            center: Pose2::new(16.0, -8.0, std::f64::consts::FRAC_PI_2),
            length: 4.5,
            width: 2.0,
            class: 2,
        };
        let t = DetTarget::new(&object, 32.0).expect("a cyclist is a class of the head");
        assert_eq!(t.class, 2);
        let expected = [0.5, -0.25, 1.0, 0.0, 0.9, 0.4];
        for (got, want) in t.params.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{:?} vs {expected:?}", t.params);
        }
        let static_object = ObjectBox { class: 3, ..object };
        assert_eq!(DetTarget::new(&static_object, 32.0), None);
    }
}
