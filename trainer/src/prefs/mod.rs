//! `trainer prefs`: the preference data of multi-objective post-training (paper §III-D).
//!
//! For each scene, `samples` candidate plans are drawn from the pre-trained policy in one batch
//! (the scene encoded once; candidate j from `sample_rng(scene_seed, j)`), each is scored with
//! every PDM sub-metric against the scene, and all of them are stored with the reference
//! policy's log-probability ([`store`]). The greedy plan and the expert's plan (its action
//! labels) may be stored beside them. Pairs are drawn from the stored candidates when a DPO
//! run starts ([`select`]), so the multi-objective and the naive runs share one file.

pub mod select;
pub mod store;

use crate::batch::HostBatch;
use crate::checkpoint::{self, latest_checkpoint, read_state, CheckpointError, MODEL_FILE};
use crate::data::{DataError, ExampleSource};
use crate::infer::{encoder_input, plan_greedy, plan_samples};
use crate::likelihood::scene_log_probs;
use crate::model::TisaPlanner;
use crate::watch::{Unit, Watcher};
use select::{select_multi, select_naive, CandidateScore, Objective, SelectConfig};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;
use store::{DataInfo, PrefsMeta, PrefsWriter, ReferenceInfo, SamplingInfo, SceneCandidates, StoreError};
use tisa_core::kinematics::{rollout, EgoState};
use tisa_core::sampling::Sampling;
use tisa_core::ActionBins;
use tisa_runtime::{Candidate, PlanError, PlanSpec};
use tisa_scenes::PdmScorer;

#[derive(Debug, thiserror::Error)]
pub enum PrefsError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("scoring scene {index}: {message}")]
    Score { index: usize, message: String },
    #[error("{0}")]
    Input(String),
    #[error("a worker thread failed: {0}")]
    Thread(String),
}

/// How the candidates are drawn.
#[derive(Debug, Clone)]
pub struct PrefsOptions {
    /// Candidates per scene (paper: 128).
    pub samples: usize,
    pub temperature: f32,
    /// 0: the whole distribution.
    pub top_k: usize,
    pub seed: u64,
    /// Use scenes 0..limit of the data (default: all).
    pub limit: Option<usize>,
    /// Scenes in flight at once, each on its own thread.
    pub threads: usize,
    /// Also store the greedy plan (first), the one the deployed policy would drive.
    pub include_greedy: bool,
    /// Also store the expert's plan (after the greedy one), with its teacher-forced log-prob.
    pub include_expert: bool,
    /// Who is told how far the mining is.
    pub watch: Watcher,
}

impl Default for PrefsOptions {
    fn default() -> Self {
        Self {
            samples: 128,
            temperature: 1.0,
            top_k: 0,
            seed: 0,
            limit: None,
            threads: 2,
            include_greedy: false,
            include_expert: false,
            watch: Watcher::default(),
        }
    }
}

/// The seed of scene `index`'s candidates (SplitMix64 of the run seed and the index).
pub fn scene_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed.wrapping_add((index as u64).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Samples and scores the candidates of scene `index`.
pub fn scene_candidates(
    model: &TisaPlanner,
    source: &dyn ExampleSource,
    scorer: &PdmScorer,
    index: usize,
    sampling: &SamplingInfo,
) -> Result<SceneCandidates, PrefsError> {
    let cfg = model.config();
    let example = source.example(index)?;
    let scene = source.scene(index)?.ok_or_else(|| {
        PrefsError::Input("the data source has no scenes to score against (use a `scenes generate` directory)".into())
    })?;
    let host = HostBatch::from_examples(&[&example], cfg).map_err(DataError::from)?;
    let input = encoder_input(&host)?;
    let speed = example.status.speed();
    let seed = scene_seed(sampling.seed, index);
    let mut plans = if sampling.include_greedy {
        plan_greedy(model, &input, &[speed])?
    } else {
        Vec::new()
    };
    if sampling.include_expert {
        plans.push(expert_candidate(model, &host, &example.labels, speed, index)?);
    }
    let spec = PlanSpec {
        initial_speed: speed,
        samples: sampling.samples,
        sampling: Sampling::Sample {
            temperature: sampling.temperature,
            top_k: sampling.top_k,
        },
        seed,
        greedy_first: false,
    };
    plans.extend(plan_samples(model, &input, &spec)?);
    let scene_scorer = scorer.prepare(&scene).map_err(|e| PrefsError::Score {
        index,
        message: e.to_string(),
    })?;
    let dt = cfg.horizon.dt;
    let mut scores = Vec::with_capacity(plans.len());
    for plan in &plans {
        let r = scene_scorer
            .score(&plan.trajectory(dt))
            .map_err(|e| PrefsError::Score {
                index,
                message: e.to_string(),
            })?;
        scores.push(CandidateScore {
            nc: r.nc as f32,
            dac: r.dac as f32,
            ttc: r.ttc as f32,
            comfort: r.comfort as f32,
            ep: r.ep as f32,
            pdms: r.pdms as f32,
            log_prob: plan.log_prob,
        });
    }
    Ok(SceneCandidates {
        scene: index,
        seed,
        speed,
        actions: plans.into_iter().map(|p| p.action_indices).collect(),
        scores,
    })
}

/// The expert's plan as its action labels reproduce it, with the policy's teacher-forced
/// log-probability of those actions. A scene whose labels were filtered (the expert leaves the
/// bins' range) still gets the reconstruction: the scorer judges it like any candidate.
fn expert_candidate(
    model: &TisaPlanner,
    host: &HostBatch,
    labels: &tisa_core::labels::LabelResult,
    speed: f64,
    index: usize,
) -> Result<Candidate, PrefsError> {
    let steps = model.config().horizon.steps;
    let action_indices: Vec<_> = labels.actions.iter().take(steps).copied().collect();
    if action_indices.len() != steps {
        return Err(PrefsError::Input(format!(
            "scene {index}: the expert has {} action labels, the model plans {steps}",
            labels.actions.len()
        )));
    }
    let log_prob = scene_log_probs(model, host, speed, std::slice::from_ref(&action_indices))
        .map_err(|message| PrefsError::Input(format!("scene {index}: the expert's log-probability: {message}")))?[0];
    let bins = ActionBins::default();
    let initial = EgoState::initial(speed);
    let actions: Vec<_> = action_indices.iter().map(|a| bins.action(*a)).collect();
    Ok(Candidate {
        initial,
        states: rollout(&initial, &actions, model.config().horizon.dt),
        action_indices,
        actions,
        log_prob,
    })
}

/// What `trainer prefs` did.
#[derive(Debug, Clone, Serialize)]
pub struct PrefsReport {
    pub scenes: usize,
    pub resumed_at: usize,
    pub elapsed_s: f64,
    pub scenes_per_s: f64,
}

/// Generates (or finishes) the preference directory `out` from the latest checkpoint of `run_dir`.
pub fn generate_prefs(
    run_dir: &Path,
    source: &dyn ExampleSource,
    data: DataInfo,
    out: &Path,
    opts: &PrefsOptions,
) -> Result<PrefsReport, PrefsError> {
    if opts.samples == 0 || opts.samples > u16::MAX as usize || opts.temperature.is_nan() || opts.temperature <= 0.0 {
        return Err(PrefsError::Input(format!(
            "need 1 ≤ samples ≤ {} and temperature > 0 (got {} and {})",
            u16::MAX,
            opts.samples,
            opts.temperature
        )));
    }
    let (config, model) = checkpoint::load_model(run_dir)?;
    let ckpt =
        latest_checkpoint(run_dir)?.ok_or_else(|| CheckpointError::NoCheckpoint(run_dir.display().to_string()))?;
    let state = read_state(&ckpt)?;
    let scenes = opts.limit.unwrap_or(source.len()).min(source.len());
    if scenes == 0 {
        return Err(PrefsError::Input("no scenes (empty data or --limit 0)".into()));
    }
    let meta = PrefsMeta {
        format_version: store::PREFS_FORMAT_VERSION,
        reference: ReferenceInfo {
            run: run_dir.display().to_string(),
            checkpoint: ckpt
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            step: state.step,
            config_hash: state.config_hash.clone(),
            weights_sha256: state.files.get(MODEL_FILE).cloned().unwrap_or_default(),
        },
        data: DataInfo { scenes, ..data },
        sampling: SamplingInfo {
            samples: opts.samples,
            temperature: opts.temperature,
            top_k: opts.top_k,
            seed: opts.seed,
            include_greedy: opts.include_greedy,
            include_expert: opts.include_expert,
        },
        steps: config.horizon.steps,
    };
    let mut writer = PrefsWriter::open(out, &meta)?;
    let resumed_at = writer.done;
    opts.watch.start(scenes, resumed_at, Unit::Scenes);
    let scorer = PdmScorer::default();
    let started = Instant::now();
    let threads = opts.threads.max(1);
    while writer.done < scenes {
        let block: Vec<usize> = (writer.done..(writer.done + threads).min(scenes)).collect();
        let results: Vec<Result<SceneCandidates, PrefsError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = block
                .iter()
                .map(|&i| {
                    let (model, scorer, sampling) = (&model, &scorer, &meta.sampling);
                    scope.spawn(move || scene_candidates(model, source, scorer, i, sampling))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join()
                        .unwrap_or_else(|e| Err(PrefsError::Thread(format!("{:?}", e.downcast_ref::<String>()))))
                })
                .collect()
        });
        for r in results {
            writer.push(&r?)?;
        }
        let made = (writer.done - resumed_at) as f64;
        let rate = made / started.elapsed().as_secs_f64().max(1e-9);
        opts.watch.progress(writer.done, &format!("{rate:.2} scenes/s"));
    }
    opts.watch.finish();
    let elapsed = started.elapsed().as_secs_f64();
    Ok(PrefsReport {
        scenes,
        resumed_at,
        elapsed_s: elapsed,
        scenes_per_s: (scenes - resumed_at) as f64 / elapsed.max(1e-9),
    })
}

/// What the candidates of a preference file look like and which pairs they give.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PrefsSummary {
    pub scenes: usize,
    pub candidates_per_scene: usize,
    /// Mean number of distinct action sequences among a scene's candidates.
    pub distinct_per_scene: f64,
    /// Means over all candidates.
    pub candidate_pdms: f64,
    pub candidate_nc_pass: f64,
    pub candidate_dac_pass: f64,
    pub candidate_ttc_pass: f64,
    /// Mean over scenes of the best candidate's PDMS (what a perfect selector would reach).
    pub best_of_n_pdms: f64,
    /// Scenes with at least one targeted loser, and how many have each loser.
    pub multi_scenes: usize,
    pub losers: BTreeMap<String, usize>,
    pub mean_winner_pdms: f64,
    pub mean_loser_pdms: f64,
    /// Scenes where best ≠ worst (the naive pairs).
    pub naive_scenes: usize,
    /// How the expert's plan fares among the candidates, where the file stores it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub expert: Option<ExpertShare>,
}

/// The expert's stored plan against the policy's candidates of the same scenes.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ExpertShare {
    /// Its mean PDMS (the action vocabulary's reproduction of the expert, scored like the rest).
    pub pdms: f64,
    /// Scenes that give a preference (a targeted loser exists) with it in the winner pool, by
    /// PDMS alone (`SelectConfig::anchor` left out).
    pub winner_scenes: usize,
    /// Scenes where no candidate scores above it.
    pub best_scenes: usize,
}

impl PrefsSummary {
    /// `expert`: the index of the expert's plan among each scene's candidates, where stored
    /// (`SamplingInfo::expert_index`).
    pub fn of(records: &[SceneCandidates], cfg: &SelectConfig, expert: Option<usize>) -> PrefsSummary {
        let mut s = PrefsSummary {
            scenes: records.len(),
            candidates_per_scene: records.first().map(|r| r.scores.len()).unwrap_or(0),
            distinct_per_scene: 0.0,
            candidate_pdms: 0.0,
            candidate_nc_pass: 0.0,
            candidate_dac_pass: 0.0,
            candidate_ttc_pass: 0.0,
            best_of_n_pdms: 0.0,
            multi_scenes: 0,
            losers: Objective::ALL.iter().map(|o| (o.name().to_string(), 0)).collect(),
            mean_winner_pdms: 0.0,
            mean_loser_pdms: 0.0,
            naive_scenes: 0,
            expert: None,
        };
        let mut n_cands = 0usize;
        let mut share = ExpertShare {
            pdms: 0.0,
            winner_scenes: 0,
            best_scenes: 0,
        };
        let unanchored = SelectConfig { anchor: None, ..*cfg };
        let (mut w_sum, mut w_n, mut l_sum, mut l_n) = (0.0, 0usize, 0.0, 0usize);
        for r in records {
            let mut distinct: Vec<&Vec<tisa_core::actions::ActionIndex>> = r.actions.iter().collect();
            distinct.sort_by_key(|a| a.iter().map(|x| x.joint()).collect::<Vec<_>>());
            distinct.dedup();
            s.distinct_per_scene += distinct.len() as f64;
            let mut best = f64::NEG_INFINITY;
            for c in &r.scores {
                n_cands += 1;
                s.candidate_pdms += c.pdms as f64;
                s.candidate_nc_pass += f64::from(u8::from(c.nc >= 1.0));
                s.candidate_dac_pass += f64::from(u8::from(c.dac >= 1.0));
                s.candidate_ttc_pass += f64::from(u8::from(c.ttc >= 1.0));
                best = best.max(c.pdms as f64);
            }
            if best.is_finite() {
                s.best_of_n_pdms += best;
            }
            if let Some(p) = select_multi(&r.scores, cfg) {
                s.multi_scenes += 1;
                for &w in &p.winners {
                    w_sum += r.scores[w].pdms as f64;
                    w_n += 1;
                }
                for &(o, l) in &p.losers {
                    *s.losers.entry(o.name().to_string()).or_default() += 1;
                    l_sum += r.scores[l].pdms as f64;
                    l_n += 1;
                }
            }
            s.naive_scenes += usize::from(select_naive(&r.scores).is_some());
            if let Some(e) = expert.and_then(|e| r.scores.get(e).map(|c| (e, c.pdms as f64))) {
                share.pdms += e.1;
                share.best_scenes += usize::from(e.1 >= best);
                let pool = select_multi(&r.scores, &unanchored).map(|p| p.winners);
                share.winner_scenes += usize::from(pool.is_some_and(|w| w.contains(&e.0)));
            }
        }
        let scenes = records.len().max(1) as f64;
        let cands = n_cands.max(1) as f64;
        s.distinct_per_scene /= scenes;
        s.best_of_n_pdms /= scenes;
        s.candidate_pdms /= cands;
        s.candidate_nc_pass /= cands;
        s.candidate_dac_pass /= cands;
        s.candidate_ttc_pass /= cands;
        s.mean_winner_pdms = w_sum / w_n.max(1) as f64;
        s.mean_loser_pdms = l_sum / l_n.max(1) as f64;
        if expert.is_some() {
            share.pdms /= scenes;
            s.expert = Some(share);
        }
        s
    }

    pub fn table(&self) -> String {
        let mut t = format!(
            "{} scenes × {} candidates ({:.1} distinct per scene)\n\n| quantity | value |\n| --- | --- |\n",
            self.scenes, self.candidates_per_scene, self.distinct_per_scene
        );
        t.push_str(&format!("| mean candidate PDMS | {:.3} |\n", self.candidate_pdms));
        t.push_str(&format!(
            "| candidates passing NC / DAC / TTC | {:.3} / {:.3} / {:.3} |\n",
            self.candidate_nc_pass, self.candidate_dac_pass, self.candidate_ttc_pass
        ));
        t.push_str(&format!("| best-of-N PDMS | {:.3} |\n", self.best_of_n_pdms));
        t.push_str(&format!("| scenes with a targeted loser | {} |\n", self.multi_scenes));
        for (name, n) in &self.losers {
            t.push_str(&format!("| {name} losers | {n} |\n"));
        }
        t.push_str(&format!(
            "| mean winner / loser PDMS | {:.3} / {:.3} |\n",
            self.mean_winner_pdms, self.mean_loser_pdms
        ));
        t.push_str(&format!("| naive pairs | {} |\n", self.naive_scenes));
        if let Some(e) = &self.expert {
            t.push_str(&format!("| the expert's PDMS | {:.3} |\n", e.pdms));
            t.push_str(&format!(
                "| scenes where the expert is a winner by PDMS / scores best | {} / {} of {} |\n",
                e.winner_scenes, e.best_scenes, self.scenes
            ));
        }
        t
    }
}

#[cfg(test)]
mod tests;
