//! The imitation objective: cross-entropy of the 8192-way head on the inferred action labels
//! (teacher forcing), plus the auxiliary losses: the map-segmentation cross-entropy on the BEV
//! features and the detection set loss of the query head.
//!
//! Losses are sums divided by a normaliser given by the caller, so that a batch split over
//! several threads adds up to exactly the mean over the whole batch.

use crate::batch::Batch;
use crate::cross_entropy::cross_entropy_sum;
use crate::model::TisaPlanner;
use crate::set_loss::{set_loss, SetLossNorm, SetLossWeights};
use burn::tensor::{Int, Tensor};
use tisa_core::actions::JOINT_ACTIONS;

/// Denominators of the losses over the whole batch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossNorm {
    /// Action tokens (examples × T).
    pub tokens: f64,
    /// Segmentation cells with weight 1.
    pub seg_cells: f64,
    /// Of the detection set loss.
    pub det: SetLossNorm,
}

/// Weights of the auxiliary losses in the total. A zero `det` skips the detection head and its
/// matching (evaluation does not need them).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AuxWeights {
    pub seg: f64,
    pub det: f64,
}

#[derive(Debug, Clone)]
pub struct Losses {
    /// `ce + seg_weight · seg + det_weight · det`, the quantity minimised.
    pub total: Tensor<1>,
    pub ce: Tensor<1>,
    pub seg: Option<Tensor<1>>,
    /// The detection set loss, with its class and box terms.
    pub det: Option<crate::set_loss::SetLoss>,
    /// Tokens whose argmax is the label (a count, not normalised).
    pub correct: Tensor<1, Int>,
}

impl TisaPlanner {
    /// Teacher-forced forward pass and losses of `batch` (or of one thread's share of it).
    pub fn forward_train(&self, batch: &Batch, norm: LossNorm, weights: AuxWeights) -> Losses {
        let (enc, features) = self.encode_with_features(batch.bev.clone(), batch.status.clone(), batch.camera.clone());
        let det = match &batch.det {
            Some(targets) if weights.det > 0.0 => self
                .detections(enc.env.clone())
                .map(|det| set_loss(&det, targets, norm.det, &SetLossWeights::DETR)),
            _ => None,
        };
        let logits = self.decode_full(enc.ego_token, batch.states.clone(), &enc.memory);
        let [b, t, _] = logits.dims();
        let logits = logits.reshape([b * t, JOINT_ACTIONS]);
        let correct = logits
            .clone()
            .argmax(1)
            .reshape([b * t])
            .equal(batch.targets.clone())
            .int()
            .sum();
        let ce = cross_entropy_sum(logits, batch.targets.clone(), None, norm.tokens);
        let seg = match (self.segmentation(features), &batch.seg) {
            (Some(seg_logits), Some((classes, weights))) if norm.seg_cells > 0.0 => {
                let [sb, k, h, w] = seg_logits.dims();
                let rows = seg_logits.permute([0, 2, 3, 1]).reshape([sb * h * w, k]);
                Some(cross_entropy_sum(
                    rows,
                    classes.clone(),
                    Some(weights.clone()),
                    norm.seg_cells,
                ))
            }
            _ => None,
        };
        let mut total = ce.clone();
        if let Some(s) = &seg {
            total = total + s.clone().mul_scalar(weights.seg);
        }
        if let Some(d) = &det {
            total = total + d.total.clone().mul_scalar(weights.det);
        }
        Losses {
            total,
            ce,
            seg,
            det,
            correct,
        }
    }
}
