//! `trainer candidates`: what the policy considers in one scene — N sampled plans scored by the
//! PDM scorer and drawn over the BEV scene beneath the greedy plan.

use crate::batch::HostBatch;
use crate::data::{DataError, ExampleSource};
use crate::infer::{encoder_input, plan_greedy, plan_samples};
use crate::model::TisaPlanner;
use crate::pictures::candidates_picture;
use image::RgbImage;
use serde::Serialize;
use tisa_core::sampling::Sampling;
use tisa_runtime::{Candidate, PlanError, PlanSpec};
use tisa_scenes::PdmScorer;

#[derive(Debug, thiserror::Error)]
pub enum CandidatesError {
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error("scene {index}: {message}")]
    Scene { index: usize, message: String },
}

/// The scores of one scene's candidates.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateStats {
    pub scene: usize,
    pub samples: usize,
    pub greedy_pdms: f64,
    pub best_pdms: f64,
    pub mean_pdms: f64,
    /// Candidates with NC = DAC = 1.
    pub safe_fraction: f64,
}

/// Samples `samples` plans of scene `index` (temperature `temperature`, seed `seed`), scores them
/// and the greedy plan, and draws the picture (`view`: `size` px square over ±`range` m).
pub fn scene_candidates_figure(
    model: &TisaPlanner,
    source: &dyn ExampleSource,
    index: usize,
    samples: usize,
    temperature: f32,
    seed: u64,
    view: (usize, f64),
) -> Result<(RgbImage, CandidateStats), CandidatesError> {
    let (size, range) = view;
    let cfg = model.config();
    let scene_err = |message: String| CandidatesError::Scene { index, message };
    let example = source.example(index)?;
    let scene = source
        .scene(index)?
        .ok_or_else(|| scene_err("the data source holds no scenes".into()))?;
    let host = HostBatch::from_examples(&[&example], cfg).map_err(DataError::from)?;
    let input = encoder_input(&host)?;
    let speed = example.status.speed();
    let spec = PlanSpec {
        initial_speed: speed,
        samples,
        sampling: Sampling::Sample { temperature, top_k: 0 },
        seed,
    };
    let sampled = plan_samples(model, &input, &spec)?;
    let greedy: Candidate = plan_greedy(model, &input, &[speed])?
        .pop()
        .ok_or_else(|| scene_err("no greedy plan".into()))?;
    let scorer = PdmScorer::default()
        .prepare(&scene)
        .map_err(|e| scene_err(e.to_string()))?;
    let dt = cfg.horizon.dt;
    let mut scored = Vec::with_capacity(sampled.len());
    let mut safe = 0usize;
    for p in sampled {
        let r = scorer.score(&p.trajectory(dt)).map_err(|e| scene_err(e.to_string()))?;
        safe += usize::from(r.nc >= 1.0 && r.dac >= 1.0);
        scored.push((p, r.pdms));
    }
    let greedy_pdms = scorer
        .score(&greedy.trajectory(dt))
        .map_err(|e| scene_err(e.to_string()))?
        .pdms;
    let n = scored.len().max(1) as f64;
    let stats = CandidateStats {
        scene: index,
        samples: scored.len(),
        greedy_pdms,
        best_pdms: scored.iter().map(|s| s.1).fold(0.0, f64::max),
        mean_pdms: scored.iter().map(|s| s.1).sum::<f64>() / n,
        safe_fraction: safe as f64 / n,
    };
    Ok((candidates_picture(&scene, &scored, &greedy, dt, size, range), stats))
}
