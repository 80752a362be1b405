//! One optimiser step's forward and backward passes: each thread's share through the policy,
//! their gradients summed, and the optimiser the run uses.

use super::batches::{LoadedStep, ShareHost};
use super::loss::{group_dpo_loss, DpoLoss, WinnerNll};
use super::{DpoConfig, DpoError};
use crate::likelihood::sequence_log_probs;
use crate::model::TisaPlanner;
use crate::step_loop::fork_gradients;
use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer, MultiGradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};

pub(super) fn to_vec(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// The sequence log-probabilities [N] of a share's candidates under `model`, and the loss.
pub(super) fn share_forward(
    model: &TisaPlanner,
    share: &ShareHost,
    beta: f64,
    nll_weight: f64,
    norm: f64,
    device: &Device,
) -> (DpoLoss, Tensor<1>) {
    let batch = share.scenes.to_device(0..share.scenes.size, device);
    let enc = model.encode(batch.bev, batch.status, batch.camera);
    let n = share.sequences();
    let t = share.steps;
    let index = Tensor::<1, Int>::from_data(TensorData::new(share.sequence_scene.clone(), [n]), device);
    let ego = enc.ego_token.select(0, index.clone());
    let memory: Vec<_> = enc
        .memory
        .into_iter()
        .map(|(k, v)| (k.select(0, index.clone()), v.select(0, index.clone())))
        .collect();
    let states = Tensor::<3>::from_data(TensorData::new(share.states.clone(), [n, t, 4]), device);
    let actions = Tensor::<2, Int>::from_data(TensorData::new(share.actions.clone(), [n, t]), device);
    let logits = model.decode_full(ego, states, &memory);
    let log_probs = sequence_log_probs(logits, actions);
    let reference = Tensor::<1>::from_data(TensorData::new(share.reference.clone(), [n]), device);
    let weights = Tensor::<2>::from_data(TensorData::new(share.weights.clone(), [share.scenes.size, n]), device);
    let nll = WinnerNll {
        weight: nll_weight,
        steps: t,
    };
    (
        group_dpo_loss(log_probs.clone(), reference, weights, beta, norm, nll),
        log_probs,
    )
}

pub(super) fn share_gradients(
    fork: TisaPlanner,
    share: &ShareHost,
    cfg: &DpoConfig,
    norm: f64,
    device: &Device,
) -> (GradientsParams, StepStats) {
    let (l, log_probs) = share_forward(&fork, share, cfg.beta, cfg.winner_nll_weight, norm, device);
    let margins = to_vec(l.margins.clone());
    let log_probs = to_vec(log_probs);
    let mut stats = StepStats {
        loss: l.loss.clone().into_scalar::<f32>() as f64,
        winner_nll: l.winner_nll.clone().into_scalar::<f32>() as f64,
        scenes: margins.len(),
        positive: margins.iter().filter(|m| **m > 0.0).count(),
        margin_sum: margins.iter().map(|m| *m as f64).sum(),
        ..Default::default()
    };
    for ((lp, r), winner) in log_probs.iter().zip(&share.reference).zip(&share.winner) {
        let ratio = (*lp - *r) as f64;
        if *winner {
            stats.winner_ratio_sum += ratio;
            stats.winners += 1;
        } else {
            stats.loser_ratio_sum += ratio;
            stats.losers += 1;
        }
    }
    let grads = GradientsParams::from_grads(l.loss.backward(), &fork);
    (grads, stats)
}

/// The gradients of a step's shares, one thread each, and what they measured summed.
pub(super) fn step_gradients(
    model: &TisaPlanner,
    loaded: &LoadedStep,
    cfg: &DpoConfig,
    device: &Device,
) -> Result<(MultiGradientsParams, StepStats), DpoError> {
    let norm = loaded.scenes as f64;
    let (grads, measured) = fork_gradients(model, &loaded.shares, device, |fork, share| {
        share_gradients(fork, share, cfg, norm, device)
    })
    .map_err(DpoError::Thread)?;
    let mut stats = StepStats::default();
    for s in measured {
        stats += s;
    }
    Ok((grads, stats))
}

pub(super) fn freeze_backbones(mut model: TisaPlanner) -> TisaPlanner {
    model.bev_backbone = model.bev_backbone.freeze();
    model.camera_backbone = model.camera_backbone.map(|b| b.freeze());
    model
}

pub(super) fn adamw(cfg: &DpoConfig) -> ModuleOptimizer {
    crate::step_loop::adamw(cfg.weight_decay, cfg.grad_clip_norm)
}

/// What one step measured, summed over its thread shares.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct StepStats {
    pub(super) loss: f64,
    pub(super) winner_nll: f64,
    pub(super) margin_sum: f64,
    pub(super) positive: usize,
    pub(super) scenes: usize,
    pub(super) winner_ratio_sum: f64,
    pub(super) winners: usize,
    pub(super) loser_ratio_sum: f64,
    pub(super) losers: usize,
}

impl std::ops::AddAssign for StepStats {
    fn add_assign(&mut self, o: StepStats) {
        self.loss += o.loss;
        self.winner_nll += o.winner_nll;
        self.margin_sum += o.margin_sum;
        self.positive += o.positive;
        self.scenes += o.scenes;
        self.winner_ratio_sum += o.winner_ratio_sum;
        self.winners += o.winners;
        self.loser_ratio_sum += o.loser_ratio_sum;
        self.losers += o.losers;
    }
}
