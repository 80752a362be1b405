//! Which candidate becomes the plan. By default the most likely (`tisa_runtime::MostLikely`);
//! with `"select": "score"` the best by the PDM scorer against the scene as its caller sees it
//! at t (`tisa_scenes::select`: the agents forecast from their state and recent history —
//! the server uses the cautious forecast, each candidate's lower score at constant velocity and
//! at constant acceleration, which measured best in `docs/results.md` — the map, the route),
//! the greedy plan always among the candidates (`PlanSpec::greedy_first`) and winning ties.

use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;
use tisa_core::Trajectory;
use tisa_runtime::{Candidate, MostLikely, Select};
use tisa_scenes::forecast::SeenForecast;
use tisa_scenes::score::PdmResult;
use tisa_scenes::select::{best_index, score_candidates_with};
use tisa_scenes::Scene;

/// How a request's plan is chosen among its candidates. `likelihood`: the most likely.
/// `score`: candidate 0 is decoded greedily, and the plan is the candidate of the best PDM score
/// (NAVSIM's sub-metrics and aggregation) against the scene at t: each candidate's lower score
/// with the agents forecast at constant velocity and at constant acceleration (measured over
/// their last 0.5 s of history), the drivable area, lanes and route; ties go to the greedy plan.
/// `score` needs a scene (the input, or beside `features` or `sensors`, in the same ego frame).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum SelectRule {
    /// The highest log-probability.
    #[default]
    Likelihood,
    /// The highest PDM score against the present scene.
    Score,
}

impl SelectRule {
    pub const ALL: [SelectRule; 2] = [SelectRule::Likelihood, SelectRule::Score];

    pub fn name(self) -> &'static str {
        match self {
            SelectRule::Likelihood => "likelihood",
            SelectRule::Score => "score",
        }
    }

    pub fn parse(name: &str) -> Option<SelectRule> {
        SelectRule::ALL.into_iter().find(|r| r.name() == name)
    }
}

/// What scoring found: every candidate's score, the one chosen, and how long it took.
#[derive(Debug, Clone, PartialEq)]
pub struct Scored {
    pub scores: Vec<PdmResult>,
    pub chosen: usize,
    pub scoring_ms: f64,
}

/// Chooses the candidate of the highest PDM score against `scene` (the first on ties), and
/// keeps what it found for the reply.
pub struct ScoreSelect {
    scene: Scene,
    forecast: SeenForecast,
    /// The plan's step, s: candidates are trajectories at 0, dt, …, T·dt.
    dt: f64,
    scored: Mutex<Option<Scored>>,
}

impl ScoreSelect {
    pub fn new(scene: Scene, forecast: SeenForecast, dt: f64) -> ScoreSelect {
        ScoreSelect {
            scene,
            forecast,
            dt,
            scored: Mutex::new(None),
        }
    }

    /// What the last selection found (`None` before it ran).
    pub fn scored(&self) -> Option<Scored> {
        self.scored.lock().unwrap_or_else(PoisonError::into_inner).clone()
    }
}

impl Select for ScoreSelect {
    fn select(&self, candidates: &[Candidate]) -> Result<usize, String> {
        let start = Instant::now();
        let trajectories: Vec<Trajectory> = candidates.iter().map(|c| c.trajectory(self.dt)).collect();
        let scores = score_candidates_with(&self.scene, &trajectories, self.forecast)
            .map_err(|e| format!("scoring the candidates against the scene: {e}"))?;
        let chosen = best_index(&scores).ok_or_else(|| "no candidates to choose from".to_string())?;
        let scored = Scored {
            scores,
            chosen,
            scoring_ms: start.elapsed().as_secs_f64() * 1e3,
        };
        *self.scored.lock().unwrap_or_else(PoisonError::into_inner) = Some(scored);
        Ok(chosen)
    }
}

/// A request's selection: the rule's [`Select`], and the scorer to read back when it scores.
pub enum Selection {
    Likelihood,
    Score(Arc<ScoreSelect>),
}

impl Selection {
    pub fn rule(&self) -> SelectRule {
        match self {
            Selection::Likelihood => SelectRule::Likelihood,
            Selection::Score(_) => SelectRule::Score,
        }
    }

    pub fn select(&self) -> Arc<dyn Select + Send> {
        match self {
            Selection::Likelihood => Arc::new(MostLikely),
            Selection::Score(s) => s.clone(),
        }
    }

    /// What scoring found, once the plan is made (`None` for the likelihood rule).
    pub fn scored(&self) -> Option<Scored> {
        match self {
            Selection::Likelihood => None,
            Selection::Score(s) => s.scored(),
        }
    }
}
