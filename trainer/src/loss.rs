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
use burn::module::{Module, ModuleVisitor, Param};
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

/// Sums the parameters it visits, each times zero.
#[derive(Default)]
struct ZeroSum(Option<Tensor<1>>);

impl ModuleVisitor for ZeroSum {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let term = param.val().sum().mul_scalar(0.0);
        self.0 = Some(match self.0.take() {
            Some(sum) => sum + term,
            None => term,
        });
    }
}

impl TisaPlanner {
    /// Zero times the parameters the loss does not reach (a status-only model's BEV backbone and
    /// projection), so that they join the backward pass. burn's autodiff keeps a graph for every
    /// tracked tensor that no backward pass visits and scans them all after each backward: left
    /// out, the forks' copies of these parameters pile up, and an `ego-mlp` step grew from 0.06 s
    /// to over 1 s within 1,400 steps. The term adds exactly 0 to the loss and to every gradient
    /// the loss has.
    fn unreached_parameters_term(&self) -> Option<Tensor<1>> {
        if !self.config().status_only {
            return None;
        }
        let mut zero = ZeroSum::default();
        self.bev_backbone.visit(&mut zero);
        self.bev_proj.visit(&mut zero);
        zero.0
    }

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
        if let Some(zero) = self.unreached_parameters_term() {
            total = total + zero;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::HostBatch;
    use crate::config::Preset;
    use burn::optim::GradientsParams;
    use burn::tensor::Device;

    #[test]
    fn a_status_only_backward_reaches_the_unused_backbone_with_zero_gradients() {
        let mut cfg = Preset::builtin("tiny").unwrap().model;
        cfg.status_only = true;
        cfg.map_segmentation = false;
        let device = Device::flex().autodiff();
        let model = TisaPlanner::new(&cfg, &device, 5).unwrap();
        let examples = crate::synthetic::examples(&cfg, 3, 4);
        let refs: Vec<_> = examples.iter().collect();
        let host = HostBatch::from_examples(&refs, &cfg).unwrap();
        // Unnormalised sums: the normaliser does not matter here.
        let norm = LossNorm {
            tokens: 1.0,
            seg_cells: 1.0,
            det: Default::default(),
        };
        let losses = model.forward_train(&host.to_device(0..host.size, &device), norm, AuxWeights::default());
        // The total is the action CE exactly: the term only adds zeros.
        let total: f32 = losses.total.clone().into_scalar();
        let ce: f32 = losses.ce.clone().into_scalar();
        assert_eq!(total.to_bits(), ce.to_bits());
        let grads = GradientsParams::from_grads(losses.total.backward(), &model);
        let proj = grads
            .get::<4>(model.bev_proj.weight.id)
            .expect("the BEV projection joins the backward pass");
        assert!(proj.into_data().try_to_vec::<f32>().unwrap().iter().all(|&g| g == 0.0));
        let stem = grads
            .get::<4>(model.bev_backbone.stem.conv.weight.id)
            .expect("so does the backbone");
        assert!(stem.into_data().try_to_vec::<f32>().unwrap().iter().all(|&g| g == 0.0));
    }
}
