//! The detection set loss (DETR): per example, the queries are matched one-to-one to the targets
//! at the least total cost (Hungarian); then every query's class is trained by cross-entropy
//! (matched queries to their target's class, the others to "no object", down-weighted) and the
//! matched queries' boxes by a weighted L1.
//!
//! Like the other losses these are sums over a share of the batch divided by whole-batch
//! denominators ([`SetLossNorm`]), so that thread shares add up to the batch mean. The
//! denominators do not depend on the predictions: every target is matched while queries last.

use crate::assignment::min_cost_assignment;
use crate::cross_entropy::cross_entropy_sum;
use crate::model::detection::{DetTarget, Detections, BOX_DIMS, OBJECT_CLASSES};
use burn::tensor::{Int, Tensor, TensorData};

/// Weights of the matching cost and of the loss (DETR uses the same for both).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetLossWeights {
    /// Of the class term: −p(target class) in the cost, the cross-entropy in the loss.
    pub class: f64,
    /// Of the L1 on position and size.
    pub l1: f64,
    /// Of the L1 on (sin θ, cos θ).
    pub heading: f64,
    /// Cross-entropy weight of the queries that should say "no object" (DETR's eos_coef):
    /// most queries are empty, and at full weight they teach the head to say nothing.
    pub no_object: f64,
}

impl SetLossWeights {
    pub const DETR: SetLossWeights = SetLossWeights {
        class: 1.0,
        l1: 5.0,
        heading: 1.0,
        no_object: 0.1,
    };

    /// Per box parameter (x, y, sin, cos, length, width).
    fn per_dim(&self) -> [f64; BOX_DIMS] {
        [self.l1, self.l1, self.heading, self.heading, self.l1, self.l1]
    }
}

impl Default for SetLossWeights {
    fn default() -> Self {
        Self::DETR
    }
}

/// Whole-batch denominators of the set loss.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SetLossNorm {
    /// Σ of the class weights over every query of the batch.
    pub class_weight: f64,
    /// Matched boxes in the batch: Σ min(targets, queries).
    pub boxes: f64,
}

impl SetLossNorm {
    pub fn of(targets: &[Vec<DetTarget>], queries: usize, weights: &SetLossWeights) -> SetLossNorm {
        let mut norm = SetLossNorm::default();
        for t in targets {
            let matched = t.len().min(queries);
            norm.boxes += matched as f64;
            norm.class_weight += matched as f64 + (queries - matched) as f64 * weights.no_object;
        }
        norm
    }
}

#[derive(Debug, Clone)]
pub struct SetLoss {
    /// `class + boxes`.
    pub total: Tensor<1>,
    pub class: Tensor<1>,
    pub boxes: Tensor<1>,
}

/// Softmax of each row of `logits` (`width` values per row).
pub(crate) fn softmax_rows(logits: &[f32], width: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(logits.len());
    for row in logits.chunks(width) {
        let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let exp: Vec<f32> = row.iter().map(|v| (v - max).exp()).collect();
        let sum: f32 = exp.iter().sum();
        out.extend(exp.iter().map(|e| e / sum));
    }
    out
}

/// The matching cost [Q × N] (row-major) of one example: `probs` [Q, OBJECT_CLASSES + 1] are the
/// class probabilities and `boxes` [Q, BOX_DIMS] the predicted boxes of its queries.
pub fn matching_costs(probs: &[f32], boxes: &[f32], targets: &[DetTarget], weights: &SetLossWeights) -> Vec<f64> {
    let dim_w = weights.per_dim();
    let mut costs = Vec::with_capacity(boxes.len() / BOX_DIMS * targets.len());
    for (p, b) in probs.chunks(OBJECT_CLASSES + 1).zip(boxes.chunks(BOX_DIMS)) {
        for t in targets {
            let l1: f64 = (0..BOX_DIMS)
                .map(|d| dim_w[d] * (b[d] - t.params[d]).abs() as f64)
                .sum();
            costs.push(l1 - weights.class * p[t.class] as f64);
        }
    }
    costs
}

/// The least-cost (query, target) pairs of every example of a batch of detections.
pub fn match_batch(det: &Detections, targets: &[Vec<DetTarget>], weights: &SetLossWeights) -> Vec<Vec<(usize, usize)>> {
    let [b, q, _] = det.boxes.dims();
    assert_eq!(
        b,
        targets.len(),
        "detections of {b} examples, targets of {}",
        targets.len()
    );
    // The outputs of the head are f32 tensors, so reading them back cannot fail.
    let read = |t: Tensor<3>| {
        t.into_data()
            .try_to_vec::<f32>()
            .expect("the detection head outputs f32")
    };
    let boxes = read(det.boxes.clone());
    let probs = softmax_rows(&read(det.logits.clone()), OBJECT_CLASSES + 1);
    let (per_box, per_prob) = (q * BOX_DIMS, q * (OBJECT_CLASSES + 1));
    targets
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let costs = matching_costs(
                &probs[i * per_prob..(i + 1) * per_prob],
                &boxes[i * per_box..(i + 1) * per_box],
                t,
                weights,
            );
            min_cost_assignment(&costs, q, t.len())
        })
        .collect()
}

/// The set loss of `det` against `targets` (one list per example; any may be empty).
pub fn set_loss(det: &Detections, targets: &[Vec<DetTarget>], norm: SetLossNorm, weights: &SetLossWeights) -> SetLoss {
    let [b, q, _] = det.boxes.dims();
    let device = det.boxes.device();
    let matches = match_batch(det, targets, weights);

    let mut classes = vec![OBJECT_CLASSES as i64; b * q];
    let mut class_w = vec![weights.no_object as f32; b * q];
    let mut rows = Vec::new();
    let mut box_targets = Vec::new();
    for (i, pairs) in matches.iter().enumerate() {
        for &(query, target) in pairs {
            let t = &targets[i][target];
            let row = i * q + query;
            classes[row] = t.class as i64;
            class_w[row] = 1.0;
            rows.push(row as i64);
            box_targets.extend_from_slice(&t.params);
        }
    }
    let logits = det.logits.clone().reshape([b * q, OBJECT_CLASSES + 1]);
    let classes = Tensor::<1, Int>::from_data(TensorData::new(classes, [b * q]), &device);
    let class_w = Tensor::<1>::from_data(TensorData::new(class_w, [b * q]), &device);
    let class = cross_entropy_sum(logits, classes, Some(class_w), norm.class_weight).mul_scalar(weights.class);

    let boxes = if rows.is_empty() || norm.boxes <= 0.0 {
        Tensor::<1>::zeros([1], &device)
    } else {
        let m = rows.len();
        let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [m]), &device);
        let predicted = det.boxes.clone().reshape([b * q, BOX_DIMS]).select(0, rows);
        let wanted = Tensor::<2>::from_data(TensorData::new(box_targets, [m, BOX_DIMS]), &device);
        let dim_w: Vec<f32> = weights.per_dim().iter().map(|&w| w as f32).collect();
        let dim_w = Tensor::<2>::from_data(TensorData::new(dim_w, [1, BOX_DIMS]), &device);
        ((predicted - wanted).abs() * dim_w).sum().div_scalar(norm.boxes)
    };
    SetLoss {
        total: class.clone() + boxes.clone(),
        class,
        boxes,
    }
}

#[cfg(test)]
mod tests;
