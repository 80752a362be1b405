//! `trainer dpo`: multi-objective post-training (paper §III-D, Eq. 3) and its naive baseline.
//!
//! The policy starts from the imitation run's latest checkpoint, which is also the frozen
//! reference π_ref: the candidates of the preference file were sampled from it and carry its
//! sequence log-probabilities, so the reference needs no forward pass here (the file is refused
//! unless it was sampled from exactly these weights). Each step takes `batch_scenes` preference
//! scenes, encodes each scene once, teacher-forces its winners and losers through the decoder,
//! and minimises the group DPO loss. With `freeze_backbone` the sensor backbones and their batch
//! norms stay as imitation left them (batch norm in inference mode), so the policy equals the
//! reference exactly at step 0 and preferences shape the planning layers only.
//!
//! ```text
//! RUN2/
//!   config.json, latest, checkpoints/   as an imitation run (loadable by eval and the exporter)
//!   dpo.json                            DpoRun: base run, reference checkpoint, prefs, config
//!   dpo-metrics.jsonl                   DpoRecord per logged step; val PDMS every val_every
//!   dpo-loss.png, dpo-val-pdms.png      the curves
//! ```

pub mod loss;

use crate::batch::HostBatch;
use crate::checkpoint::{
    self, latest_checkpoint, read_run_config, read_state, save_checkpoint, write_run_config, CheckpointError,
    DataPosition, RunConfig, TrainState, MODEL_FILE,
};
use crate::curves::{self, PlotError, Series};
use crate::data::{epoch_order, DataError, ExampleSource};
use crate::eval::{evaluate_model, EvalError, EvalOptions};
use crate::metrics::{read_records, MetricsWriter, StepRecord};
use crate::model::TisaPlanner;
use crate::prefs::select::{select_multi, select_naive, Preference, SelectConfig};
use crate::prefs::store::{read_prefs, SceneCandidates, StoreError};
use crate::schedule::CosineSchedule;
use crate::train::{progress_bar, shares, STEPS_TEMPLATE};
use burn::grad_clipping::GradientClippingConfig;
use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer, MultiGradientsParams};
use burn::tensor::{Device, Int, Tensor, TensorData};
use loss::{group_dpo_loss, sequence_log_probs, WinnerNll};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::time::Instant;
use tisa_core::actions::ActionIndex;
use tisa_core::kinematics::{step as kinematic_step, EgoState};
use tisa_core::ActionBins;
use tisa_scenes::PdmSummary;

pub const DPO_FILE: &str = "dpo.json";
pub const DPO_METRICS_FILE: &str = "dpo-metrics.jsonl";
pub const DPO_LOSS_CURVE: &str = "dpo-loss.png";
pub const DPO_VAL_CURVE: &str = "dpo-val-pdms.png";
pub const DPO_FORMAT_VERSION: u32 = 1;

#[derive(Debug, thiserror::Error)]
pub enum DpoError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Eval(#[from] EvalError),
    #[error("{0}")]
    Config(String),
    #[error("DPO diverged at step {step}: loss {loss}")]
    Diverged { step: usize, loss: f64 },
    #[error("a compute thread failed: {0}")]
    Thread(String),
}

/// How each scene's candidates become preference sets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Pairing {
    /// The paper's: a winner pool against one targeted loser per objective (Table I).
    MultiObjective { winners: usize, ep_fail: f32 },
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

    pub fn select(&self, candidates: &SceneCandidates) -> Option<Preference> {
        match *self {
            Pairing::MultiObjective { winners, ep_fail } => {
                select_multi(&candidates.scores, &SelectConfig { winners, ep_fail })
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
        if let Pairing::MultiObjective { winners, ep_fail } = self.pairing {
            if winners == 0 || !(0.0..1.0).contains(&ep_fail) {
                return Err("the winner pool needs ≥ 1 winner and 0 ≤ ep_fail < 1".into());
            }
        }
        Ok(())
    }
}

/// What a DPO run was started from (`RUN2/dpo.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpoRun {
    pub format_version: u32,
    /// The imitation run and its checkpoint: the initial policy and the reference.
    pub from: String,
    pub reference_checkpoint: String,
    pub reference_weights_sha256: String,
    pub prefs: String,
    pub val_data: Option<String>,
    pub config: DpoConfig,
}

/// One line of `dpo-metrics.jsonl`: training means since the previous line, and/or val PDMS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DpoRecord {
    pub step: usize,
    pub epoch: u64,
    pub lr: f64,
    pub loss: Option<f64>,
    /// The winners' per-token NLL (in the loss only with `winner_nll_weight` > 0).
    #[serde(default)]
    pub winner_nll: Option<f64>,
    /// Mean margin E_w[log ratio] − E_l[log ratio] and the fraction of scenes where it is > 0.
    pub margin: Option<f64>,
    pub accuracy: Option<f64>,
    /// Mean log π_θ/π_ref of the winners and of the losers.
    pub winner_log_ratio: Option<f64>,
    pub loser_log_ratio: Option<f64>,
    pub scenes_per_s: Option<f64>,
    pub elapsed_s: f64,
    pub val: Option<PdmSummary>,
}

impl StepRecord for DpoRecord {
    fn step(&self) -> usize {
        self.step
    }
}

/// One candidate sequence of a preference scene.
#[derive(Debug, Clone, PartialEq)]
struct Sequence {
    /// Teacher-forcing inputs s_0 … s_{T−1} (x, y, v, θ).
    states: Vec<[f32; 4]>,
    actions: Vec<i64>,
    reference_log_prob: f64,
    /// +1/|𝒴_w| for a winner, −1/|𝒴_l| for a loser.
    weight: f32,
    winner: bool,
}

/// One scene's preference sets, ready to batch.
#[derive(Debug, Clone, PartialEq)]
struct PreferenceItem {
    scene: usize,
    sequences: Vec<Sequence>,
}

/// The teacher-forcing inputs of an action sequence from speed `v0`.
fn teacher_inputs(v0: f64, actions: &[ActionIndex], dt: f64) -> Vec<[f32; 4]> {
    let bins = ActionBins::default();
    let mut s = EgoState::initial(v0);
    let mut out = Vec::with_capacity(actions.len());
    for a in actions {
        out.push(s.to_input());
        s = kinematic_step(&s, bins.action(*a), dt);
    }
    out
}

/// Counts of what the pairing found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PairingStats {
    pub scenes: usize,
    pub used: usize,
    pub losers: BTreeMap<String, usize>,
}

fn preference_items(records: &[SceneCandidates], pairing: &Pairing, dt: f64) -> (Vec<PreferenceItem>, PairingStats) {
    let mut stats = PairingStats {
        scenes: records.len(),
        ..Default::default()
    };
    let mut items = Vec::new();
    for r in records {
        let Some(p) = pairing.select(r) else { continue };
        stats.used += 1;
        let mut sequences = Vec::with_capacity(p.winners.len() + p.losers.len());
        let seq = |i: usize, weight: f32, winner: bool| Sequence {
            states: teacher_inputs(r.speed, &r.actions[i], dt),
            actions: r.actions[i].iter().map(|a| a.joint() as i64).collect(),
            reference_log_prob: r.scores[i].log_prob,
            weight,
            winner,
        };
        let w = 1.0 / p.winners.len() as f32;
        let l = -1.0 / p.losers.len() as f32;
        sequences.extend(p.winners.iter().map(|&i| seq(i, w, true)));
        for &(objective, i) in &p.losers {
            let name = match pairing {
                Pairing::Naive => "worst",
                Pairing::MultiObjective { .. } => objective.name(),
            };
            *stats.losers.entry(name.to_string()).or_default() += 1;
            sequences.push(seq(i, l, false));
        }
        items.push(PreferenceItem {
            scene: r.scene,
            sequences,
        });
    }
    (items, stats)
}

/// One thread's share of a step, on the host.
struct ShareHost {
    scenes: HostBatch,
    sequence_scene: Vec<i64>,
    states: Vec<f32>,
    actions: Vec<i64>,
    reference: Vec<f32>,
    weights: Vec<f32>,
    winner: Vec<bool>,
    steps: usize,
}

impl ShareHost {
    fn build(
        items: &[&PreferenceItem],
        source: &dyn ExampleSource,
        model: &tisa_core::ModelConfig,
    ) -> Result<ShareHost, DataError> {
        let examples: Vec<_> = items
            .iter()
            .map(|it| source.example(it.scene))
            .collect::<Result<_, _>>()?;
        let refs: Vec<_> = examples.iter().collect();
        let scenes = HostBatch::from_examples(&refs, model)?;
        let n: usize = items.iter().map(|it| it.sequences.len()).sum();
        let s = items.len();
        let t = model.horizon.steps;
        let mut share = ShareHost {
            scenes,
            sequence_scene: Vec::with_capacity(n),
            states: Vec::with_capacity(n * t * 4),
            actions: Vec::with_capacity(n * t),
            reference: Vec::with_capacity(n),
            weights: vec![0.0; s * n],
            winner: Vec::with_capacity(n),
            steps: t,
        };
        let mut j = 0;
        for (si, item) in items.iter().enumerate() {
            for seq in &item.sequences {
                share.sequence_scene.push(si as i64);
                share.states.extend(seq.states.iter().flatten());
                share.actions.extend(&seq.actions);
                share.reference.push(seq.reference_log_prob as f32);
                share.weights[si * n + j] = seq.weight;
                share.winner.push(seq.winner);
                j += 1;
            }
        }
        Ok(share)
    }

    fn sequences(&self) -> usize {
        self.sequence_scene.len()
    }
}

/// Where a step's scenes come from: a per-epoch permutation of the preference items.
struct StepStream {
    items: Arc<Vec<PreferenceItem>>,
    source: Arc<dyn ExampleSource>,
    model: tisa_core::ModelConfig,
    batch: usize,
    threads: usize,
    seed: u64,
    position: DataPosition,
    order: Vec<usize>,
}

struct LoadedStep {
    shares: Vec<ShareHost>,
    next: DataPosition,
    scenes: usize,
}

impl StepStream {
    fn next_step(&mut self) -> Result<LoadedStep, DataError> {
        let n = self.items.len();
        let mut picked = Vec::with_capacity(self.batch);
        while picked.len() < self.batch.min(n) {
            if self.position.cursor >= n {
                self.position = DataPosition {
                    epoch: self.position.epoch + 1,
                    cursor: 0,
                };
            }
            if self.order.len() != n || self.position.cursor == 0 {
                self.order = epoch_order(self.seed, self.position.epoch, n);
            }
            picked.push(self.order[self.position.cursor]);
            self.position.cursor += 1;
        }
        let items: Vec<&PreferenceItem> = picked.iter().map(|&i| &self.items[i]).collect();
        let shares = shares(items.len(), self.threads)
            .into_iter()
            .map(|r| ShareHost::build(&items[r], self.source.as_ref(), &self.model))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(LoadedStep {
            shares,
            next: self.position,
            scenes: items.len(),
        })
    }
}

/// Builds steps on a thread ahead of the model.
struct StepLoader {
    rx: Option<Receiver<Result<LoadedStep, DataError>>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl StepLoader {
    fn spawn(mut stream: StepStream, prefetch: usize) -> StepLoader {
        let (tx, rx) = sync_channel(prefetch.max(1));
        let handle = std::thread::Builder::new()
            .name("tisa-dpo-data".into())
            .spawn(move || loop {
                let item = stream.next_step();
                let failed = item.is_err();
                if tx.send(item).is_err() || failed {
                    break;
                }
            })
            .ok();
        StepLoader { rx: Some(rx), handle }
    }

    fn next(&self) -> Result<LoadedStep, DataError> {
        self.rx
            .as_ref()
            .ok_or_else(|| DataError::Source("the data thread stopped".into()))?
            .recv()
            .map_err(|_| DataError::Source("the data thread stopped".into()))?
    }
}

impl Drop for StepLoader {
    fn drop(&mut self) {
        drop(self.rx.take());
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct StepStats {
    loss: f64,
    winner_nll: f64,
    margin_sum: f64,
    positive: usize,
    scenes: usize,
    winner_ratio_sum: f64,
    winners: usize,
    loser_ratio_sum: f64,
    losers: usize,
}

impl StepStats {
    fn add(&mut self, o: &StepStats) {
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

fn to_vec(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// The sequence log-probabilities [N] of a share's candidates under `model`, and the loss.
fn share_forward(
    model: &TisaPlanner,
    share: &ShareHost,
    beta: f64,
    nll_weight: f64,
    norm: f64,
    device: &Device,
) -> (loss::DpoLoss, Tensor<1>) {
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

fn share_gradients(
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

fn step_gradients(
    model: &TisaPlanner,
    loaded: &LoadedStep,
    cfg: &DpoConfig,
    device: &Device,
) -> Result<(MultiGradientsParams, StepStats), DpoError> {
    let norm = loaded.scenes as f64;
    let results: Vec<(GradientsParams, StepStats)> = std::thread::scope(|scope| {
        let handles: Vec<_> = loaded
            .shares
            .iter()
            .map(|share| {
                let fork = model.clone().fork(device);
                scope.spawn(move || share_gradients(fork, share, cfg, norm, device))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .map_err(|e| DpoError::Thread(format!("{:?}", e.downcast_ref::<String>())))
            })
            .collect::<Result<Vec<_>, _>>()
    })?;
    let mut multi = MultiGradientsParams::default();
    let mut stats = StepStats::default();
    for (grads, s) in results {
        stats.add(&s);
        multi.grads.push((grads, device.clone()));
    }
    Ok((multi, stats))
}

fn freeze_backbones(mut model: TisaPlanner) -> TisaPlanner {
    model.bev_backbone = model.bev_backbone.freeze();
    model.camera_backbone = model.camera_backbone.map(|b| b.freeze());
    model
}

fn adamw(cfg: &DpoConfig) -> ModuleOptimizer {
    AdamWConfig::new()
        .with_weight_decay(cfg.weight_decay as f32)
        .with_epsilon(1e-8)
        .with_grad_clipping(cfg.grad_clip_norm.map(|n| GradientClippingConfig::Norm(n as f32)))
        .init()
}

/// Options of one `trainer dpo` invocation.
#[derive(Clone, Default)]
pub struct DpoOptions {
    /// Validation scenes (greedy PDMS every `val_every` steps); none: no validation.
    pub val: Option<(String, Arc<dyn ExampleSource>)>,
    /// Stop after this many steps without a final checkpoint, as if killed.
    pub stop_after: Option<usize>,
    pub progress: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct DpoReport {
    pub resumed_from: Option<usize>,
    pub steps_done: usize,
    pub total_steps: usize,
    pub pairing: PairingStats,
    pub final_loss: f64,
    pub elapsed_s: f64,
    pub scenes_per_s: f64,
    pub last_val: Option<PdmSummary>,
}

fn validate(
    model: &TisaPlanner,
    source: &dyn ExampleSource,
    cfg: &DpoConfig,
    step: usize,
) -> Result<PdmSummary, DpoError> {
    let report = evaluate_model(
        &model.valid(),
        "dpo",
        step,
        source,
        &EvalOptions {
            limit: Some(cfg.val_scenes),
            batch: 32,
            progress: false,
            pictures: None,
            imitation_metrics: false,
        },
    )?;
    report
        .pdm
        .ok_or_else(|| DpoError::Config("the validation data has no scenes to score".into()))
}

/// Post-trains `from` (an imitation run) on the preferences in `prefs_dir` into `run_dir`, or
/// resumes `run_dir`. `train_source` renders the scenes the preferences index.
pub fn train_dpo(
    run_dir: &Path,
    from: &Path,
    prefs_dir: &Path,
    train_source: Arc<dyn ExampleSource>,
    cfg: &DpoConfig,
    opts: &DpoOptions,
) -> Result<DpoReport, DpoError> {
    cfg.validate().map_err(DpoError::Config)?;
    let base = read_run_config(from)?;
    let base_ckpt =
        latest_checkpoint(from)?.ok_or_else(|| CheckpointError::NoCheckpoint(from.display().to_string()))?;
    let base_state = read_state(&base_ckpt)?;
    let base_sha = base_state.files.get(MODEL_FILE).cloned().unwrap_or_default();
    let (meta, records) = read_prefs(prefs_dir)?;
    if meta.reference.weights_sha256 != base_sha || meta.reference.config_hash != base.config_hash {
        return Err(DpoError::Config(format!(
            "{} was sampled from {} ({}, weights {}), not from {}'s latest checkpoint {} (weights {base_sha}): the reference policy must be the one that drew the candidates",
            prefs_dir.display(),
            meta.reference.run,
            meta.reference.checkpoint,
            meta.reference.weights_sha256,
            from.display(),
            base_ckpt.display()
        )));
    }
    if meta.data.scenes > train_source.len() {
        return Err(DpoError::Config(format!(
            "{} indexes {} scenes but the data has {}",
            prefs_dir.display(),
            meta.data.scenes,
            train_source.len()
        )));
    }
    let run = DpoRun {
        format_version: DPO_FORMAT_VERSION,
        from: from.display().to_string(),
        reference_checkpoint: base_ckpt.display().to_string(),
        reference_weights_sha256: base_sha,
        prefs: prefs_dir.display().to_string(),
        val_data: opts.val.as_ref().map(|(name, _)| name.clone()),
        config: cfg.clone(),
    };
    open_dpo_run(run_dir, &run, &base)?;

    let dt = base.model.horizon.dt;
    let (items, pairing) = preference_items(&records, &cfg.pairing, dt);
    if items.is_empty() {
        return Err(DpoError::Config(format!(
            "no scene of {} gives a {} preference (are the candidates all alike?)",
            prefs_dir.display(),
            cfg.pairing.name()
        )));
    }
    let device = Device::flex().autodiff();
    let hash = base.config_hash.clone();
    let (model, mut optimizer, mut state, resumed_from) = match latest_checkpoint(run_dir)? {
        Some(ckpt) => {
            let state = read_state(&ckpt)?;
            let model = checkpoint::load_weights(&ckpt, &base.model, &device)?;
            let optimizer = checkpoint::load_optimizer(&ckpt, &state, adamw(cfg))?;
            let step = state.step;
            (model, optimizer, state, Some(step))
        }
        None => {
            let steps_per_epoch = items.len() as f64 / cfg.batch_scenes as f64;
            let schedule = CosineSchedule::new(
                cfg.lr,
                cfg.lr_floor,
                cfg.steps,
                cfg.warmup_epochs,
                steps_per_epoch,
                cfg.max_warmup_fraction,
            );
            let state = TrainState {
                step: 0,
                schedule,
                data: DataPosition::default(),
                seed: cfg.seed,
                config_hash: hash.clone(),
                examples_seen: 0,
                filtered_skipped: 0,
                elapsed_s: 0.0,
                files: Default::default(),
            };
            let model = checkpoint::load_weights(&base_ckpt, &base.model, &device)?;
            (model, adamw(cfg), state, None)
        }
    };
    let mut model = if cfg.freeze_backbone {
        freeze_backbones(model)
    } else {
        model
    };
    let total = state.schedule.total_steps;
    let metrics_path = run_dir.join(DPO_METRICS_FILE);
    let mut metrics = MetricsWriter::<DpoRecord>::open(&metrics_path, state.step)?;
    let elapsed_before = state.elapsed_s;
    let started = Instant::now();
    let mut last_val = None;
    let validated_at_start = read_dpo_metrics(run_dir)?
        .iter()
        .any(|r| r.step == 0 && r.val.is_some());
    if state.step == 0 && !validated_at_start {
        if let Some((_, val)) = &opts.val {
            let summary = validate(&model, val.as_ref(), cfg, 0)?;
            last_val = Some(summary);
            metrics.write(&DpoRecord {
                step: 0,
                epoch: 0,
                lr: 0.0,
                loss: None,
                winner_nll: None,
                margin: None,
                accuracy: None,
                winner_log_ratio: None,
                loser_log_ratio: None,
                scenes_per_s: None,
                elapsed_s: elapsed_before,
                val: Some(summary),
            })?;
        }
    }
    let stream = StepStream {
        items: Arc::new(items),
        source: train_source,
        model: base.model.clone(),
        batch: cfg.batch_scenes,
        threads: cfg.threads,
        seed: state.seed,
        position: state.data,
        order: Vec::new(),
    };
    let loader = StepLoader::spawn(stream, 2);
    let bar = progress_bar(opts.progress, total, state.step, STEPS_TEMPLATE);
    let first_step = state.step;
    let mut window = StepStats::default();
    let mut window_steps = 0usize;
    let mut scenes_done = 0usize;
    let mut last_loss = f64::NAN;

    while state.step < total {
        if opts.stop_after.is_some_and(|n| state.step >= n) {
            break;
        }
        let loaded = loader.next()?;
        let lr = state.schedule.lr(state.step);
        let (grads, stats) = step_gradients(&model, &loaded, cfg, &device)?;
        if !stats.loss.is_finite() {
            return Err(DpoError::Diverged {
                step: state.step,
                loss: stats.loss,
            });
        }
        model = optimizer.step_multi(lr, model, grads);
        state.step += 1;
        state.data = loaded.next;
        state.examples_seen += loaded.scenes as u64;
        scenes_done += loaded.scenes;
        last_loss = stats.loss;
        window.add(&stats);
        window_steps += 1;
        let elapsed = started.elapsed().as_secs_f64();
        let rate = scenes_done as f64 / elapsed.max(1e-9);
        bar.set_position(state.step as u64);
        bar.set_message(format!("loss {:.4} lr {:.2e} {:.1} scenes/s", stats.loss, lr, rate));

        let log_now = state.step % cfg.log_every == 0 || state.step == total;
        let val_now = opts.val.is_some() && (state.step % cfg.val_every == 0 || state.step == total);
        if log_now || val_now {
            let val = match (&opts.val, val_now) {
                (Some((_, source)), true) => Some(validate(&model, source.as_ref(), cfg, state.step)?),
                _ => None,
            };
            if val.is_some() {
                last_val = val;
            }
            let w = window_steps.max(1) as f64;
            let has = window_steps > 0;
            metrics.write(&DpoRecord {
                step: state.step,
                epoch: state.data.epoch,
                lr,
                loss: has.then(|| window.loss / w),
                winner_nll: has.then(|| window.winner_nll / w),
                margin: has.then(|| window.margin_sum / window.scenes.max(1) as f64),
                accuracy: has.then(|| window.positive as f64 / window.scenes.max(1) as f64),
                winner_log_ratio: has.then(|| window.winner_ratio_sum / window.winners.max(1) as f64),
                loser_log_ratio: has.then(|| window.loser_ratio_sum / window.losers.max(1) as f64),
                scenes_per_s: Some(rate),
                elapsed_s: elapsed_before + started.elapsed().as_secs_f64(),
                val,
            })?;
            window = StepStats::default();
            window_steps = 0;
        }
        if state.step % cfg.checkpoint_every == 0 || state.step == total {
            state.elapsed_s = elapsed_before + started.elapsed().as_secs_f64();
            save_checkpoint(run_dir, &model, &optimizer, &state, 2)?;
            if let Err(e) = plot_dpo_run(run_dir) {
                bar.println(format!("warning: DPO curves not drawn: {e}"));
            }
        }
    }
    bar.finish_and_clear();
    let elapsed = started.elapsed().as_secs_f64();
    Ok(DpoReport {
        resumed_from,
        steps_done: state.step - first_step,
        total_steps: total,
        pairing,
        final_loss: last_loss,
        elapsed_s: elapsed,
        scenes_per_s: scenes_done as f64 / elapsed.max(1e-9),
        last_val,
    })
}

/// Creates the run directory, or checks that an existing one was started the same way.
fn open_dpo_run(run_dir: &Path, run: &DpoRun, base: &RunConfig) -> Result<(), DpoError> {
    let path = run_dir.join(DPO_FILE);
    let io = |source: std::io::Error| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    };
    if path.exists() {
        let text = std::fs::read_to_string(&path).map_err(io)?;
        let found: DpoRun = serde_json::from_str(&text).map_err(|e| CheckpointError::Corrupt {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        if &found != run {
            let show = |r: &DpoRun| serde_json::to_string(r).unwrap_or_default();
            return Err(CheckpointError::ConfigMismatch {
                path: path.display().to_string(),
                differences: vec![format!("started as {}, now asked {}", show(&found), show(run))],
            }
            .into());
        }
        return Ok(());
    }
    std::fs::create_dir_all(run_dir).map_err(io)?;
    write_run_config(
        run_dir,
        &RunConfig::new(base.model.clone(), base.train.clone(), run.prefs.clone()),
    )?;
    let text = serde_json::to_string_pretty(run).map_err(|e| DpoError::Config(e.to_string()))?;
    std::fs::write(&path, text).map_err(io)?;
    Ok(())
}

/// Reads a DPO run's metrics.
pub fn read_dpo_metrics(run_dir: &Path) -> Result<Vec<DpoRecord>, CheckpointError> {
    read_records(&run_dir.join(DPO_METRICS_FILE))
}

fn loss_series(name: &str, records: &[DpoRecord]) -> Series {
    Series {
        name: name.to_string(),
        points: records
            .iter()
            .filter_map(|r| r.loss.map(|l| (r.step as f64, l)))
            .collect(),
    }
}

fn val_series(name: &str, records: &[DpoRecord]) -> Series {
    Series {
        name: name.to_string(),
        points: records
            .iter()
            .filter_map(|r| r.val.map(|v| (r.step as f64, v.pdms)))
            .collect(),
    }
}

/// `dpo-loss.png` (and `dpo-val-pdms.png` when validated) of one run.
pub fn plot_dpo_run(run_dir: &Path) -> Result<(), PlotError> {
    let records = read_dpo_metrics(run_dir)?;
    curves::plot(
        &run_dir.join(DPO_LOSS_CURVE),
        "DPO loss",
        "iteration",
        "loss",
        &[loss_series("loss", &records)],
    )?;
    let val = val_series("val PDMS", &records);
    if !val.points.is_empty() {
        curves::plot(
            &run_dir.join(DPO_VAL_CURVE),
            "validation PDMS",
            "iteration",
            "PDMS",
            &[val],
        )?;
    }
    Ok(())
}

/// The paper's Fig. 3 for named runs: val PDMS vs iteration on one plot, DPO loss on another.
pub fn plot_comparison(runs: &[(String, std::path::PathBuf)], out_dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(out_dir).map_err(|e| PlotError::Draw {
        path: out_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let mut losses = Vec::new();
    let mut vals = Vec::new();
    for (name, dir) in runs {
        let records = read_dpo_metrics(dir)?;
        losses.push(loss_series(name, &records));
        vals.push(val_series(name, &records));
    }
    curves::plot(
        &out_dir.join(DPO_VAL_CURVE),
        "validation PDMS during DPO",
        "iteration",
        "PDMS",
        &vals,
    )?;
    curves::plot(&out_dir.join(DPO_LOSS_CURVE), "DPO loss", "iteration", "loss", &losses)
}

#[cfg(test)]
mod tests;
