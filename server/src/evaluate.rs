//! The server's planning run offline (`tisa-eval`): a scene rendered as a `scene` request is,
//! planned by the runtime and plan loop the server runs, its plan chosen by a selection rule
//! (greedy, the most likely of N, the best-scored of N as `"select": "score"` chooses), and the
//! chosen plan scored by the ground-truth PDM scorer against the scene's recorded future.

use crate::inputs::scene::render_scene;
use crate::planning::selection::ScoreSelect;
use serde::{Deserialize, Serialize};
use tisa_core::sampling::Sampling;
use tisa_core::Trajectory;
use tisa_runtime::{
    Candidate, EncoderInput, ModelFiles, MostLikely, PlanError, PlanSpec, Planner, Runtime, SceneTask, Select,
};
use tisa_scenes::forecast::SeenForecast;
use tisa_scenes::{PdmScorer, PdmScores, Scene};

/// How a plan is chosen among a scene's candidates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// One greedy plan.
    Greedy,
    /// The most likely of `samples` (the first greedy, the others sampled).
    Likelihood { samples: usize },
    /// The best of `samples` by the PDM score against the scene at t (`"select": "score"`).
    Score { samples: usize },
}

impl Rule {
    pub fn name(&self) -> String {
        match self {
            Rule::Greedy => "greedy".into(),
            Rule::Likelihood { samples } => format!("likelihood-best of {samples}"),
            Rule::Score { samples } => format!("score-best of {samples}"),
        }
    }
}

/// One N of a scene: the plan each rule chose among the same candidates, and the costs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampledRecord {
    pub samples: usize,
    pub likelihood: PdmScores,
    pub score: PdmScores,
    /// The candidate scoring chose (0: the greedy plan).
    pub chosen: usize,
    /// The plan loop (encoder, steps, sampling), ms.
    pub plan_ms: f64,
    /// Scoring the candidates against the present scene, ms.
    pub scoring_ms: f64,
}

/// One scene's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneRecord {
    /// The scene's index in its store.
    pub index: usize,
    pub greedy: PdmScores,
    pub sampled: Vec<SampledRecord>,
}

/// How candidates are sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampled {
    pub temperature: f32,
    pub seed: u64,
    /// How scoring forecasts the road users.
    pub forecast: SeenForecast,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("planning: {0}")]
    Plan(#[from] PlanError),
    #[error("scoring: {0}")]
    Score(String),
}

/// A model loaded into a runtime, planning scenes as the server does.
pub struct Evaluator<'a> {
    pub model: &'a ModelFiles,
    pub runtime: &'a dyn Runtime,
    pub planner: Planner,
    pub sampled: Sampled,
}

fn never() -> bool {
    false
}

impl<'a> Evaluator<'a> {
    pub fn new(model: &'a ModelFiles, runtime: &'a dyn Runtime, sampled: Sampled) -> Evaluator<'a> {
        Evaluator {
            model,
            runtime,
            planner: Planner::of(&model.manifest),
            sampled,
        }
    }

    fn dt(&self) -> f64 {
        self.planner.horizon.dt
    }

    /// The spec of `samples` candidates, the first greedy.
    fn spec(&self, initial_speed: f64, samples: usize) -> PlanSpec {
        PlanSpec {
            initial_speed,
            samples,
            sampling: Sampling::Sample {
                temperature: self.sampled.temperature,
                top_k: 0,
            },
            seed: self.sampled.seed,
            greedy_first: true,
        }
    }

    fn candidates(
        &self,
        input: &EncoderInput,
        spec: &PlanSpec,
        select: &dyn Select,
    ) -> Result<(Vec<Candidate>, usize, f64), PlanError> {
        let task = SceneTask {
            spec,
            select,
            cancelled: &never,
        };
        let out = self.planner.plan(self.runtime, input, task)?;
        Ok((out.candidates, out.best, out.timing.total_ms))
    }

    /// The plan `rule` chooses in `scene` (the scene's present only is scored; the future is
    /// never seen), as a trajectory from t.
    pub fn plan(&self, scene: &Scene, rule: Rule) -> Result<Trajectory, EvalError> {
        let (input, status) = render_scene(scene, self.model);
        let speed = status.speed();
        let (candidates, best) = match rule {
            Rule::Greedy => {
                let (c, b, _) = self.candidates(&input, &PlanSpec::greedy(speed), &MostLikely)?;
                (c, b)
            }
            Rule::Likelihood { samples } => {
                let (c, b, _) = self.candidates(&input, &self.spec(speed, samples), &MostLikely)?;
                (c, b)
            }
            Rule::Score { samples } => {
                let select = ScoreSelect::new(scene.clone(), self.sampled.forecast, self.dt());
                let (c, b, _) = self.candidates(&input, &self.spec(speed, samples), &select)?;
                (c, b)
            }
        };
        Ok(candidates[best].trajectory(self.dt()))
    }

    /// Plans `scene` greedily and with each N of `samples`, and scores every chosen plan against
    /// the recorded future.
    pub fn scene(&self, index: usize, scene: &Scene, samples: &[usize]) -> Result<SceneRecord, EvalError> {
        let gt = PdmScorer::default()
            .prepare(scene)
            .map_err(|e| EvalError::Score(e.to_string()))?;
        let truth = |c: &Candidate| {
            gt.score(&c.trajectory(self.dt()))
                .map(|r| PdmScores::from(&r))
                .map_err(|e| EvalError::Score(e.to_string()))
        };
        let (input, status) = render_scene(scene, self.model);
        let speed = status.speed();
        let (greedy, _, _) = self.candidates(&input, &PlanSpec::greedy(speed), &MostLikely)?;
        let mut sampled = Vec::with_capacity(samples.len());
        for &n in samples {
            let select = ScoreSelect::new(scene.clone(), self.sampled.forecast, self.dt());
            let (candidates, chosen, plan_ms) = self.candidates(&input, &self.spec(speed, n), &select)?;
            let likely = MostLikely.select(&candidates).map_err(EvalError::Score)?;
            sampled.push(SampledRecord {
                samples: n,
                likelihood: truth(&candidates[likely])?,
                score: truth(&candidates[chosen])?,
                chosen,
                plan_ms,
                scoring_ms: select.scored().map_or(0.0, |s| s.scoring_ms),
            });
        }
        Ok(SceneRecord {
            index,
            greedy: truth(&greedy[0])?,
            sampled,
        })
    }
}

/// Mean ground-truth scores of one rule over the scenes.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuleSummary {
    pub rule: String,
    pub scenes: usize,
    pub mean: PdmScores,
    /// Median plan-loop and scoring times, ms (sampled rules only).
    pub plan_ms_p50: Option<f64>,
    pub scoring_ms_p50: Option<f64>,
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

/// Every rule's means over `records`: greedy, then for each N the likelihood-best and score-best.
pub fn summarise(records: &[SceneRecord]) -> Vec<RuleSummary> {
    let greedy: Vec<PdmScores> = records.iter().map(|r| r.greedy).collect();
    let mut rows = vec![RuleSummary {
        rule: Rule::Greedy.name(),
        scenes: records.len(),
        mean: PdmScores::mean(&greedy),
        plan_ms_p50: None,
        scoring_ms_p50: None,
    }];
    let ns: Vec<usize> = records
        .first()
        .map(|r| r.sampled.iter().map(|s| s.samples).collect())
        .unwrap_or_default();
    for n in ns {
        let of_n: Vec<&SampledRecord> = records
            .iter()
            .filter_map(|r| r.sampled.iter().find(|s| s.samples == n))
            .collect();
        let plan_ms = median(of_n.iter().map(|s| s.plan_ms).collect());
        let scoring_ms = median(of_n.iter().map(|s| s.scoring_ms).collect());
        for (rule, pick) in [
            (
                Rule::Likelihood { samples: n },
                (|s: &SampledRecord| s.likelihood) as fn(&SampledRecord) -> PdmScores,
            ),
            (Rule::Score { samples: n }, |s: &SampledRecord| s.score),
        ] {
            let scores: Vec<PdmScores> = of_n.iter().map(|s| pick(s)).collect();
            rows.push(RuleSummary {
                rule: rule.name(),
                scenes: scores.len(),
                mean: PdmScores::mean(&scores),
                plan_ms_p50: plan_ms,
                scoring_ms_p50: scoring_ms,
            });
        }
    }
    rows
}

/// The summary as a markdown table.
pub fn table(rows: &[RuleSummary]) -> String {
    let mut s = String::from(
        "| plan | scenes | PDMS | NC | DAC | TTC | EP | C | plan loop p50 (ms) | scoring p50 (ms) | scoring share |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let ms = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1}"));
    for r in rows {
        let m = &r.mean;
        let share = match (r.plan_ms_p50, r.scoring_ms_p50) {
            (Some(p), Some(c)) if p + c > 0.0 => format!("{:.0} %", 100.0 * c / (p + c)),
            _ => "–".to_string(),
        };
        s += &format!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} | {share} |\n",
            r.rule,
            r.scenes,
            m.pdms,
            m.nc,
            m.dac,
            m.ttc,
            m.ep,
            m.comfort,
            ms(r.plan_ms_p50),
            ms(r.scoring_ms_p50)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_runtime::RuntimeOptions;

    fn shipped() -> ModelFiles {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default");
        ModelFiles::load(&dir).expect("the shipped model")
    }

    #[test]
    fn score_selection_never_scores_below_the_greedy_plan_by_its_own_measure_and_summarises() {
        let model = shipped();
        let rt = tisa_runtime::load(&model.graphs(), &RuntimeOptions::default()).expect("tract");
        let eval = Evaluator::new(
            &model,
            &*rt,
            Sampled {
                temperature: 1.0,
                seed: 0,
                forecast: SeenForecast::ConstantVelocity,
            },
        );
        let scene = tisa_scenes::generate(3);
        let record = eval.scene(3, &scene, &[1, 4]).expect("the scene evaluates");
        // One sample with greedy_first is the greedy plan itself.
        assert_eq!(record.sampled[0].likelihood, record.greedy);
        assert_eq!(record.sampled[0].score, record.greedy);
        assert_eq!(record.sampled[0].chosen, 0);
        let rows = summarise(&[record.clone(), record]);
        let names: Vec<&str> = rows.iter().map(|r| r.rule.as_str()).collect();
        assert_eq!(
            names,
            [
                "greedy",
                "likelihood-best of 1",
                "score-best of 1",
                "likelihood-best of 4",
                "score-best of 4"
            ]
        );
        assert!(rows.iter().all(|r| r.scenes == 2));
        assert!(table(&rows).lines().count() == 7);
        let plan = eval.plan(&scene, Rule::Score { samples: 4 }).expect("a plan");
        assert_eq!(plan.poses.len(), model.manifest.horizon.steps + 1);
    }
}
