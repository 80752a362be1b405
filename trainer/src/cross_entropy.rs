//! The summed cross-entropy every classification loss of the trainer is built from (the action
//! head's, the segmentation's, the detection classes'), divided by a whole-batch normaliser so
//! that thread shares add up to the batch mean.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor};

/// Σ −log softmax(logits)[target] / `norm` over the rows of `logits` [N, K].
pub fn cross_entropy_sum(
    logits: Tensor<2>,
    targets: Tensor<1, Int>,
    weights: Option<Tensor<1>>,
    norm: f64,
) -> Tensor<1> {
    let [n, _] = logits.dims();
    let picked = log_softmax(logits, 1).gather(1, targets.reshape([n, 1])).reshape([n]);
    let picked = match weights {
        Some(w) => picked * w,
        None => picked,
    };
    picked.sum().neg().div_scalar(norm.max(1e-12))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn cross_entropy_matches_a_hand_computation() {
        let device = Device::flex();
        let logits = Tensor::<2>::from_floats([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]], &device);
        let targets = Tensor::<1, Int>::from_data(TensorData::from([2i64, 0]), &device);
        let got: f32 = cross_entropy_sum(logits, targets, None, 2.0).into_scalar();
        let lse = (1f64.exp() + 2f64.exp() + 3f64.exp()).ln();
        let expected = ((lse - 3.0) + 3f64.ln()) / 2.0;
        assert!((got as f64 - expected).abs() < 1e-6, "{got} vs {expected}");
    }
}
