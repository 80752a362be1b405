//! The score table of imported scenes: the human log (`expert`, the recorded future), the
//! baselines, and a served model planning each scene greedily and best-of-N by likelihood
//! (the server's `best` candidate), every plan scored by the project's PDM scorer.

use crate::error::Result;
use crate::served_model::{scene_request, ServedModel};
use tisa_scenes::baselines::{self, Planner};
use tisa_scenes::{PdmResult, PdmScorer, PdmSummary, Scene};

/// The planners of the table, in its row order.
pub const BASELINES: [Planner; 3] = [Planner::Expert, Planner::PdmClosed, Planner::ConstantVelocity];

/// How the model is asked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sampling {
    /// Candidates of the sampled request (temperature 1); 1 skips it.
    pub samples: usize,
    pub seed: u64,
}

/// Every plan's result for one scene, in the table's row order.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneScores {
    pub id: u64,
    pub results: Vec<PdmResult>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// Row names: the baselines', then the model's.
    pub rows: Vec<String>,
    pub scenes: Vec<SceneScores>,
}

/// Scores the baselines, and the model when one is served, on every scene.
pub fn evaluate(
    scenes: &[Scene],
    model: Option<&ServedModel>,
    sampling: Sampling,
    progress: &dyn Fn(usize),
) -> Result<Evaluation> {
    let scorer = PdmScorer::default();
    let mut rows: Vec<String> = BASELINES.iter().map(|p| p.name().to_string()).collect();
    if let Some(m) = model {
        rows.push(format!("{} greedy", m.model_id()));
        if sampling.samples > 1 {
            rows.push(format!("{} best of {} by likelihood", m.model_id(), sampling.samples));
        }
    }
    let mut out = Vec::with_capacity(scenes.len());
    for (i, scene) in scenes.iter().enumerate() {
        let prepared = scorer.prepare(scene)?;
        let mut results = Vec::with_capacity(rows.len());
        for p in BASELINES {
            let plan = baselines::plan(p, scene, &prepared, scorer.config.horizon)?;
            results.push(prepared.score(&plan)?);
        }
        if let Some(m) = model {
            let v0 = scene.ego.velocity[0];
            let greedy = m.plan(&scene_request(scene, 1, 0))?;
            results.push(prepared.score(&greedy.plan.trajectory(greedy.horizon.dt, v0))?);
            if sampling.samples > 1 {
                let sampled = m.plan(&scene_request(scene, sampling.samples, sampling.seed))?;
                results.push(prepared.score(&sampled.plan.trajectory(sampled.horizon.dt, v0))?);
            }
        }
        out.push(SceneScores { id: scene.id, results });
        progress(i + 1);
    }
    Ok(Evaluation { rows, scenes: out })
}

impl Evaluation {
    /// The mean of each row over the scenes.
    pub fn summaries(&self) -> Vec<PdmSummary> {
        (0..self.rows.len())
            .map(|r| PdmSummary::of(&self.scenes.iter().map(|s| s.results[r]).collect::<Vec<_>>()))
            .collect()
    }

    /// The markdown table: one row per planner, NAVSIM's sub-metrics and the PDMS.
    pub fn table(&self) -> String {
        let mut t =
            String::from("| planner | NC | DAC | TTC | C | EP | PDMS |\n| --- | --- | --- | --- | --- | --- | --- |\n");
        for (name, s) in self.rows.iter().zip(self.summaries()) {
            t += &format!(
                "| {name} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                s.nc, s.dac, s.ttc, s.c, s.ep, s.pdms
            );
        }
        t
    }

    /// Each scene's PDMS per planner, with what cost it points: EP below 1 (the plan's progress
    /// and PDM-Closed's), the first TTC infraction and collision (s after t), failed comfort limits.
    pub fn per_scene(&self) -> String {
        let mut t = format!(
            "| scene | {} |\n|{}\n",
            self.rows.join(" | "),
            " --- |".repeat(self.rows.len() + 1)
        );
        for s in &self.scenes {
            let cells: Vec<String> = s.results.iter().map(why).collect();
            t += &format!("| {} | {} |\n", s.id, cells.join(" | "));
        }
        t
    }
}

/// The comfort limits in `PdmResult::comfort_checks` order.
const COMFORT_CHECKS: [&str; 6] = ["lon accel", "lat accel", "jerk", "lon jerk", "yaw accel", "yaw rate"];

/// A result's PDMS and the sub-metrics that cost it.
fn why(r: &PdmResult) -> String {
    let mut costs = Vec::new();
    if r.nc < 1.0 {
        costs.push(format!("NC {} at {:.1} s", r.nc, r.collision_time.unwrap_or(0.0)));
    }
    if r.dac < 1.0 {
        costs.push("DAC 0".to_string());
    }
    if r.ttc < 1.0 {
        costs.push(format!("TTC 0 at {:.1} s", r.ttc_time.unwrap_or(0.0)));
    }
    let failed: Vec<&str> = COMFORT_CHECKS
        .iter()
        .zip(r.comfort_checks)
        .filter(|(_, ok)| !ok)
        .map(|(n, _)| *n)
        .collect();
    if !failed.is_empty() {
        costs.push(format!("C 0: {}", failed.join(", ")));
    }
    if r.ep < 0.995 && r.dac * r.nc > 0.0 {
        costs.push(format!(
            "EP {:.2}: {:.1} of {:.1} m",
            r.ep, r.progress, r.reference_progress
        ));
    }
    match costs.is_empty() {
        true => format!("{:.3}", r.pdms),
        false => format!("{:.3} ({})", r.pdms, costs.join("; ")),
    }
}
