//! The group DPO loss of paper Eq. 3:
//!
//! L = −E_x log σ( β ( E_{y_w ∈ 𝒴_w} log π_θ(y_w|x)/π_ref(y_w|x) − E_{y_l ∈ 𝒴_l} log π_θ(y_l|x)/π_ref(y_l|x) ) )
//!
//! with sequence log-probabilities log π(y|x) = Σ_k log softmax(logits_k)[a_k] of the teacher-
//! forced candidate (`crate::likelihood`). The inner expectations are a matrix: row s of
//! `weights` [S, N] holds +1/|𝒴_w| at scene s's winners and −1/|𝒴_l| at its losers, so the
//! margin of scene s is `weights[s] · (log π_θ − log π_ref)`. The naive baseline is the same loss
//! with one winner and one loser per scene.

use burn::tensor::activation::log_sigmoid;
use burn::tensor::Tensor;

/// The loss of a batch (or of one thread's share of it).
#[derive(Debug, Clone)]
pub struct DpoLoss {
    /// −Σ_s log σ(β · margin_s) / `norm` (+ the winners' NLL term when weighted).
    pub loss: Tensor<1>,
    /// Σ_s E_w[−log π_θ(y_w)] / (T · `norm`): the winners' per-token NLL.
    pub winner_nll: Tensor<1>,
    /// margin_s = E_w[log ratio] − E_l[log ratio] per scene [S].
    pub margins: Tensor<1>,
}

/// Eq. 3 over the scenes of `weights` [S, N], from the policy's and the reference's sequence
/// log-probabilities [N]; divided by `norm` (the scenes of the whole batch).
///
/// `nll_weight` > 0 adds that multiple of the winners' per-token NLL (`steps` tokens a sequence),
/// the "DPO + NLL" regulariser that keeps the winners' likelihood from falling with the losers'.
pub fn group_dpo_loss(
    policy_log_probs: Tensor<1>,
    reference_log_probs: Tensor<1>,
    weights: Tensor<2>,
    beta: f64,
    norm: f64,
    regulariser: WinnerNll,
) -> DpoLoss {
    let [s, n] = weights.dims();
    let norm = norm.max(1e-12);
    let winner_nll = weights
        .clone()
        .clamp_min(0.0)
        .matmul(policy_log_probs.clone().reshape([n, 1]))
        .sum()
        .neg()
        .div_scalar(norm * regulariser.steps.max(1) as f64);
    let ratios = (policy_log_probs - reference_log_probs).reshape([n, 1]);
    let margins = weights.matmul(ratios).reshape([s]);
    let dpo = log_sigmoid(margins.clone().mul_scalar(beta))
        .sum()
        .neg()
        .div_scalar(norm);
    let loss = if regulariser.weight > 0.0 {
        dpo + winner_nll.clone().mul_scalar(regulariser.weight)
    } else {
        dpo
    };
    DpoLoss {
        loss,
        winner_nll,
        margins,
    }
}

/// The weight of the winners' NLL in the loss (0: the paper's Eq. 3 alone) and the tokens per
/// sequence it is normalised by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WinnerNll {
    pub weight: f64,
    pub steps: usize,
}

impl WinnerNll {
    pub const NONE: WinnerNll = WinnerNll { weight: 0.0, steps: 1 };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::likelihood::sequence_log_probs;
    use burn::module::Param;
    use burn::tensor::{Device, Distribution, Int, TensorData};

    /// Two scenes: scene 0 has winners 0, 1 and losers 2, 3; scene 1 winner 4, loser 5.
    fn weights(device: &Device) -> Tensor<2> {
        Tensor::from_data(
            TensorData::new(
                vec![
                    0.5f32, 0.5, -0.5, -0.5, 0.0, 0.0, //
                    0.0, 0.0, 0.0, 0.0, 1.0, -1.0,
                ],
                [2, 6],
            ),
            device,
        )
    }

    #[test]
    fn equals_ln2_when_the_policy_is_the_reference() {
        let device = Device::flex();
        let logp = Tensor::<1>::random([6], Distribution::Uniform(-40.0, -5.0), &device);
        let l = group_dpo_loss(logp.clone(), logp, weights(&device), 0.1, 2.0, WinnerNll::NONE);
        let loss: f32 = l.loss.into_scalar();
        assert!((loss as f64 - std::f64::consts::LN_2).abs() < 1e-6, "{loss}");
        let margins = l.margins.into_data().try_to_vec::<f32>().unwrap();
        assert!(margins.iter().all(|m| m.abs() < 1e-6));
    }

    #[test]
    fn matches_a_hand_computation() {
        let device = Device::flex();
        let policy = Tensor::<1>::from_floats([-1.0, -2.0, -3.0, -4.0, -5.0, -6.0], &device);
        let reference = Tensor::<1>::from_floats([-1.5, -2.0, -2.0, -4.0, -5.5, -5.0], &device);
        let got: f32 = group_dpo_loss(
            policy.clone(),
            reference.clone(),
            weights(&device),
            0.5,
            2.0,
            WinnerNll::NONE,
        )
        .loss
        .into_scalar();
        // Ratios 0.5, 0, −1, 0, 0.5, −1: margins (0.25 + 0.5) = 0.75 and 0.5 + 1 = 1.5.
        let nls = |x: f64| (1.0 + (-x).exp()).ln();
        let expected = (nls(0.5 * 0.75) + nls(0.5 * 1.5)) / 2.0;
        assert!((got as f64 - expected).abs() < 1e-6, "{got} vs {expected}");
        // The winners' NLL: scene 0 winners −1, −2 (mean 1.5), scene 1 winner −5; 2 tokens each.
        let with = group_dpo_loss(
            policy,
            reference,
            weights(&device),
            0.5,
            2.0,
            WinnerNll { weight: 0.3, steps: 2 },
        );
        let nll: f32 = with.winner_nll.into_scalar();
        assert!((nll as f64 - (1.5 + 5.0) / (2.0 * 2.0)).abs() < 1e-6, "{nll}");
        let total: f32 = with.loss.into_scalar();
        assert!((total as f64 - (expected + 0.3 * nll as f64)).abs() < 1e-5);
    }

    #[test]
    fn a_gradient_step_raises_winners_and_lowers_losers() {
        let device = Device::flex().autodiff();
        let (n, t, k) = (6, 3, 5);
        let logits = Param::from_tensor(Tensor::<3>::random([n, t, k], Distribution::Normal(0.0, 1.0), &device));
        let actions = Tensor::<2, Int>::from_data(
            TensorData::new((0..n * t).map(|i| (i * 7 % k) as i64).collect::<Vec<_>>(), [n, t]),
            &device,
        );
        let before = sequence_log_probs(logits.val(), actions.clone());
        let reference = before.clone().detach();
        let l = group_dpo_loss(before.clone(), reference, weights(&device), 1.0, 2.0, WinnerNll::NONE);
        let grads = l.loss.backward();
        let grad = logits.val().grad(&grads).unwrap();
        let stepped = logits.val().inner() - grad.mul_scalar(0.5);
        let after = sequence_log_probs(stepped, actions.inner());
        let before = before.inner().into_data().try_to_vec::<f32>().unwrap();
        let after = after.into_data().try_to_vec::<f32>().unwrap();
        for i in [0, 1, 4] {
            assert!(after[i] > before[i], "winner {i}: {} → {}", before[i], after[i]);
        }
        for i in [2, 3, 5] {
            assert!(after[i] < before[i], "loser {i}: {} → {}", before[i], after[i]);
        }
    }
}
