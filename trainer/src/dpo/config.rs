//! What a DPO run is configured with: the pairing rule and the optimisation settings.

use crate::prefs::select::{select_multi, select_naive, Preference, SelectConfig};
use crate::prefs::store::SceneCandidates;
use serde::{Deserialize, Serialize};

/// How each scene's candidates become preference sets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Pairing {
    /// The paper's: a winner pool against one targeted loser per objective (Table I).
    /// `expert_wins`: the expert's stored plan (`trainer prefs --include-expert`) is always in
    /// the pool (`SelectConfig::anchor`).
    MultiObjective {
        winners: usize,
        ep_fail: f32,
        #[serde(default, skip_serializing_if = "std::ops::Not::not")]
        expert_wins: bool,
    },
    /// Standard DPO: the best candidate against the worst.
    Naive,
}

impl Pairing {
    pub fn name(&self) -> &'static str {
        match self {
            Pairing::MultiObjective { .. } => "multi-pair",
            Pairing::Naive => "naive",
        }
    }

    /// Whether the pairing needs the expert's plan among the stored candidates.
    pub fn needs_expert(&self) -> bool {
        matches!(self, Pairing::MultiObjective { expert_wins: true, .. })
    }

    /// The preference sets of one scene; `expert` is the index of the expert's stored plan.
    pub fn select(&self, candidates: &SceneCandidates, expert: Option<usize>) -> Option<Preference> {
        match *self {
            Pairing::MultiObjective {
                winners,
                ep_fail,
                expert_wins,
            } => {
                let anchor = expert.filter(|_| expert_wins);
                select_multi(
                    &candidates.scores,
                    &SelectConfig {
                        winners,
                        ep_fail,
                        anchor,
                    },
                )
            }
            Pairing::Naive => select_naive(&candidates.scores),
        }
    }
}

/// DPO hyper-parameters (paper §IV-B where it says).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpoConfig {
    pub pairing: Pairing,
    /// β of Eq. 3.
    pub beta: f64,
    /// Peak learning rate (paper: 6e-5) and the cosine floor (1e-6).
    pub lr: f64,
    pub lr_floor: f64,
    pub weight_decay: f64,
    /// Warm-up in epochs of the preference scenes (paper: 5), capped at this fraction of the run.
    pub warmup_epochs: f64,
    pub max_warmup_fraction: f64,
    pub steps: usize,
    /// Preference scenes per optimiser step.
    pub batch_scenes: usize,
    pub threads: usize,
    /// Seeds the scene order.
    pub seed: u64,
    pub checkpoint_every: usize,
    pub log_every: usize,
    /// Greedy PDMS on the first `val_scenes` of the validation data every `val_every` steps.
    pub val_every: usize,
    pub val_scenes: usize,
    /// Keep the sensor backbones (and their batch norms) as imitation left them.
    pub freeze_backbone: bool,
    #[serde(default)]
    pub grad_clip_norm: Option<f64>,
    /// Weight of the winners' per-token NLL added to Eq. 3 (0: Eq. 3 alone). DPO alone lowers
    /// the winners' likelihood together with the losers' (docs/results.md); this keeps it up.
    #[serde(default)]
    pub winner_nll_weight: f64,
}

impl Default for DpoConfig {
    fn default() -> Self {
        Self {
            pairing: Pairing::MultiObjective {
                winners: 5,
                ep_fail: 0.5,
                expert_wins: false,
            },
            beta: 0.1,
            lr: 6e-5,
            lr_floor: 1e-6,
            weight_decay: 1e-2,
            warmup_epochs: 5.0,
            max_warmup_fraction: 0.1,
            steps: 300,
            batch_scenes: 16,
            threads: 2,
            seed: 0,
            checkpoint_every: 50,
            log_every: 5,
            val_every: 25,
            val_scenes: 200,
            freeze_backbone: true,
            grad_clip_norm: None,
            winner_nll_weight: 0.0,
        }
    }
}

impl DpoConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.steps == 0 || self.batch_scenes == 0 || self.threads == 0 {
            return Err("steps, batch_scenes and threads must be positive".into());
        }
        if self.checkpoint_every == 0 || self.log_every == 0 || self.val_every == 0 {
            return Err("checkpoint_every, log_every and val_every must be positive".into());
        }
        if !(self.beta > 0.0 && self.beta.is_finite()) {
            return Err(format!("beta must be positive, got {}", self.beta));
        }
        if !(self.lr > 0.0 && self.lr_floor >= 0.0 && self.lr_floor <= self.lr) {
            return Err("need lr > 0 and 0 ≤ lr_floor ≤ lr".into());
        }
        if !(self.weight_decay >= 0.0 && self.warmup_epochs >= 0.0 && self.winner_nll_weight >= 0.0) {
            return Err("weight_decay, warmup_epochs and winner_nll_weight must be ≥ 0".into());
        }
        if !(0.0..=1.0).contains(&self.max_warmup_fraction) {
            return Err("max_warmup_fraction must be in [0, 1]".into());
        }
        if let Pairing::MultiObjective { winners, ep_fail, .. } = self.pairing {
            if winners == 0 || !(0.0..1.0).contains(&ep_fail) {
                return Err("the winner pool needs ≥ 1 winner and 0 ≤ ep_fail < 1".into());
            }
        }
        Ok(())
    }
}
