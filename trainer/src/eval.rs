//! `trainer eval`: greedy closed-form plans of a run's latest checkpoint on a scenes split,
//! compared with the GT future (L2 at each second, ADE, FDE), the imitation metrics
//! (teacher-forced CE and accuracy on the unfiltered examples), the PDM score of each plan with
//! every sub-metric (`tisa_scenes::score`, NAVSIM v1.1 rules), the detection head's AP when the
//! model has one (`detection_ap`), and timing.

use crate::batch::{Batch, HostBatch};
use crate::checkpoint::{self, latest_checkpoint, read_state, CheckpointError};
use crate::data::{DataError, ExampleSource};
use crate::detection_ap::{predictions, ApAccumulator, DetectionSummary, GroundBox, Truth};
use crate::infer::{encoder_input, plan_greedy};
use crate::loss::{AuxWeights, LossNorm};
use crate::model::TisaPlanner;
use crate::watch::{Unit, Watcher};
use serde::Serialize;
use std::path::Path;
use std::time::Instant;
use tisa_core::example::Example;
use tisa_core::Pose2;
use tisa_runtime::{Candidate, PlanError};
use tisa_scenes::{PdmResult, PdmScorer, PdmSummary, SceneTag};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Data(#[from] DataError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error("reading the detections: {0}")]
    Detections(String),
    #[error("{0}")]
    Input(String),
    #[error("scoring scene {index}: {message}")]
    Score { index: usize, message: String },
    #[error("writing {path}: {message}")]
    Picture { path: String, message: String },
}

#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub limit: Option<usize>,
    pub batch: usize,
    /// Who is told how far the evaluation is.
    pub watch: Watcher,
    /// Write plan-vs-GT pictures of the first `count` scenes into this directory.
    pub pictures: Option<(std::path::PathBuf, usize)>,
    /// Also the teacher-forced CE and token accuracy (one more forward pass per batch).
    pub imitation_metrics: bool,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            limit: None,
            batch: 32,
            watch: Watcher::default(),
            pictures: None,
            imitation_metrics: true,
        }
    }
}

/// Displacement of a plan from the GT future, per step (m).
pub fn displacements(plan: &Candidate, gt: &[Pose2]) -> Vec<f64> {
    plan.states
        .iter()
        .zip(gt)
        .map(|(s, g)| (s.x - g.x).hypot(s.y - g.y))
        .collect()
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct EvalReport {
    pub checkpoint: String,
    pub step: usize,
    pub scenes: usize,
    pub filtered: usize,
    /// Mean L2 (m) between plan and GT at 1, 2, 3, 4 s (the steps at those times).
    pub l2_at_s: Vec<(f64, f64)>,
    pub ade: f64,
    pub fde: f64,
    /// Greedy first action equal to the label's.
    pub first_action_accuracy: f64,
    /// Teacher-forced action CE and token accuracy on the unfiltered examples.
    pub ce: f64,
    pub token_accuracy: f64,
    /// PDM score of the greedy plans (means over the scenes, as NAVSIM averages them); `None`
    /// when the source holds no scenes to score against.
    pub pdm: Option<PdmSummary>,
    /// The same PDM means over the scenes of each scene tag (tags the split has; a scene with
    /// several tags counts in each), and over the untagged scenes: where a model fails.
    pub pdm_by_tag: Vec<(String, PdmSummary)>,
    /// The detection head's AP and box errors (`None` for a model without the head).
    pub detection: Option<DetectionSummary>,
    pub plans_per_s: f64,
}

impl EvalReport {
    pub fn table(&self) -> String {
        let mut s = format!(
            "checkpoint {} (step {}), {} scenes ({} with filtered labels)\n\n| metric | value |\n| --- | --- |\n",
            self.checkpoint, self.step, self.scenes, self.filtered
        );
        for (t, l2) in &self.l2_at_s {
            s.push_str(&format!("| L2 @ {t:.0} s (m) | {l2:.3} |\n"));
        }
        s.push_str(&format!(
            "| ADE (m) | {:.3} |\n| FDE (m) | {:.3} |\n",
            self.ade, self.fde
        ));
        s.push_str(&format!(
            "| first action = label | {:.3} |\n",
            self.first_action_accuracy
        ));
        s.push_str(&format!(
            "| teacher-forced CE | {:.3} |\n| token accuracy | {:.3} |\n",
            self.ce, self.token_accuracy
        ));
        if let Some(p) = &self.pdm {
            s.push_str(&format!(
                "| NC | {:.3} |\n| DAC | {:.3} |\n| TTC | {:.3} |\n| C | {:.3} |\n| EP | {:.3} |\n| PDMS | {:.3} |\n",
                p.nc, p.dac, p.ttc, p.c, p.ep, p.pdms
            ));
        }
        if !self.pdm_by_tag.is_empty() {
            s.push_str(
                "\n| scene tag | scenes | NC | DAC | TTC | EP | PDMS |\n| --- | --- | --- | --- | --- | --- | --- |\n",
            );
            for (tag, p) in &self.pdm_by_tag {
                s.push_str(&format!(
                    "| {tag} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                    p.scenes, p.nc, p.dac, p.ttc, p.ep, p.pdms
                ));
            }
            s.push('\n');
        }
        if let Some(d) = &self.detection {
            let ap: Vec<String> = d
                .ap_per_class
                .iter()
                .map(|a| a.map_or("–".into(), |v| format!("{v:.3}")))
                .collect();
            let or_dash = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.3}"));
            s.push_str(&format!(
                "| detection mAP (centre distance 0.5/1/2/4 m) | {:.3} |\n| AP vehicle / pedestrian / cyclist | {} |\n\
                 | translation error @ 2 m (m) | {} |\n| orientation error @ 2 m (rad) | {} |\n| size error @ 2 m (1 − IoU) | {} |\n",
                d.map,
                ap.join(" / "),
                or_dash(d.translation_error_m),
                or_dash(d.orientation_error_rad),
                or_dash(d.size_error),
            ));
        }
        s.push_str(&format!("| plans/s | {:.1} |\n", self.plans_per_s));
        s
    }
}

/// Evaluates the latest checkpoint of `run_dir` on `source`.
pub fn evaluate(run_dir: &Path, source: &dyn ExampleSource, opts: &EvalOptions) -> Result<EvalReport, EvalError> {
    let (_, model) = checkpoint::load_model(run_dir)?;
    let ckpt =
        latest_checkpoint(run_dir)?.ok_or_else(|| CheckpointError::NoCheckpoint(run_dir.display().to_string()))?;
    let step = read_state(&ckpt)?.step;
    evaluate_model(&model, &run_dir.display().to_string(), step, source, opts)
}

/// Evaluates `model` (on an inference device), reported as `checkpoint` at `step`.
pub fn evaluate_model(
    model: &TisaPlanner,
    checkpoint: &str,
    step: usize,
    source: &dyn ExampleSource,
    opts: &EvalOptions,
) -> Result<EvalReport, EvalError> {
    let config = model.config().clone();
    let n = opts.limit.unwrap_or(source.len()).min(source.len());
    if n == 0 || opts.batch == 0 {
        return Err(EvalError::Input(
            "nothing to evaluate (empty data, --limit 0 or --batch 0)".into(),
        ));
    }
    let dt = config.horizon.dt;
    let seconds = whole_seconds(&config.horizon);
    opts.watch.start(n, 0, Unit::Scenes);
    let device = model.device();
    let mut sums = Sums {
        l2: vec![0.0; seconds.len()],
        ..Default::default()
    };
    let mut plan_time = 0.0;
    let scorer = PdmScorer::default();
    let mut pdm: Vec<PdmResult> = Vec::new();
    let mut pdm_tags: Vec<Vec<SceneTag>> = Vec::new();
    let mut detection = model.det_head.as_ref().map(|_| ApAccumulator::new());
    let mut start = 0;
    while start < n {
        let end = (start + opts.batch).min(n);
        let examples: Vec<Example> = (start..end).map(|i| source.example(i)).collect::<Result<_, _>>()?;
        let refs: Vec<&Example> = examples.iter().collect();
        let host = HostBatch::from_examples(&refs, &config).map_err(DataError::from)?;
        let batch = host.to_device(0..host.size, &device);
        let speeds: Vec<f64> = examples.iter().map(|e| e.status.speed()).collect();
        let t0 = Instant::now();
        let plans = plan_greedy(model, &encoder_input(&host)?, &speeds)?;
        plan_time += t0.elapsed().as_secs_f64();
        for (offset, (ex, plan)) in examples.iter().zip(&plans).enumerate() {
            let index = start + offset;
            if let Some(scene) = source.scene(index)? {
                if let Some((dir, count)) = &opts.pictures {
                    if index < *count {
                        write_picture(dir, index, &scene, plan, dt)?;
                    }
                }
                let result = scorer
                    .score(&scene, &plan.trajectory(dt))
                    .map_err(|e| EvalError::Score {
                        index,
                        message: e.to_string(),
                    })?;
                pdm.push(result);
                pdm_tags.push(scene.tags.clone());
            }
            sums.add_plan(ex, plan, &seconds);
        }
        if opts.imitation_metrics {
            teacher_forced(model, &examples, &config, &mut sums)?;
        }
        if let Some(acc) = detection.as_mut() {
            detect(model, &batch, config.bev.range(), acc)?;
        }
        opts.watch.advance(end - start);
        start = end;
    }
    opts.watch.finish();
    let scenes = sums.scenes.max(1) as f64;
    let usable = (sums.scenes - sums.filtered).max(1) as f64;
    Ok(EvalReport {
        checkpoint: checkpoint.to_string(),
        step,
        scenes: sums.scenes,
        filtered: sums.filtered,
        l2_at_s: seconds
            .iter()
            .zip(&sums.l2)
            .map(|(&(s, _), &v)| (s, v / scenes))
            .collect(),
        ade: sums.ade / scenes,
        fde: sums.fde / scenes,
        first_action_accuracy: sums.first_correct as f64 / usable,
        ce: sums.ce_sum / sums.tokens.max(1) as f64,
        token_accuracy: sums.correct as f64 / sums.tokens.max(1) as f64,
        pdm: (!pdm.is_empty()).then(|| PdmSummary::of(&pdm)),
        pdm_by_tag: by_tag(&pdm, &pdm_tags),
        detection: detection.map(|acc| acc.summary()),
        plans_per_s: sums.scenes as f64 / plan_time.max(1e-9),
    })
}

/// The whole seconds 1–4 within the horizon, each with the index of its plan step (the L2
/// errors are reported at them).
fn whole_seconds(horizon: &tisa_core::Horizon) -> Vec<(f64, usize)> {
    (1..=4)
        .map(|s| s as f64)
        .filter_map(|s| {
            let k = (s / horizon.dt).round() as usize;
            (k >= 1 && k <= horizon.steps).then_some((s, k - 1))
        })
        .collect()
}

/// [`PdmSummary`] of the results of each tag present, then of the untagged ones.
fn by_tag(results: &[PdmResult], tags: &[Vec<SceneTag>]) -> Vec<(String, PdmSummary)> {
    let of = |keep: &dyn Fn(&[SceneTag]) -> bool| -> Vec<PdmResult> {
        results
            .iter()
            .zip(tags)
            .filter(|(_, t)| keep(t))
            .map(|(r, _)| *r)
            .collect()
    };
    let mut out: Vec<(String, PdmSummary)> = SceneTag::ALL
        .iter()
        .map(|&tag| (tag.name().to_string(), of(&|t| t.contains(&tag))))
        .chain(std::iter::once(("(untagged)".to_string(), of(&|t| t.is_empty()))))
        .filter(|(_, r)| !r.is_empty())
        .map(|(name, r)| (name, PdmSummary::of(&r)))
        .collect();
    // A split without tags (a v3 store, or scenes from elsewhere) has only the untagged row,
    // which is the whole table again.
    if out.len() == 1 {
        out.clear();
    }
    out
}

fn write_picture(
    dir: &Path,
    index: usize,
    scene: &tisa_scenes::Scene,
    plan: &Candidate,
    dt: f64,
) -> Result<(), EvalError> {
    let path = dir.join(format!("plan-{index:05}.png"));
    let err = |message: String| EvalError::Picture {
        path: path.display().to_string(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    crate::pictures::plan_picture(scene, plan, dt, 512, 40.0)
        .save(&path)
        .map_err(|e| err(e.to_string()))
}

/// The head's predictions on `batch` against its targets, into `acc`.
fn detect(model: &TisaPlanner, batch: &Batch, range: f64, acc: &mut ApAccumulator) -> Result<(), EvalError> {
    let Some(targets) = &batch.det else {
        return Ok(());
    };
    let enc = model.encode(batch.bev.clone(), batch.status.clone(), batch.camera.clone());
    let Some(det) = model.detections(enc.env) else {
        return Ok(());
    };
    let predicted = predictions(&det, range).map_err(EvalError::Detections)?;
    for (p, t) in predicted.iter().zip(targets) {
        let truth: Vec<Truth> = t
            .iter()
            .map(|t| Truth {
                class: t.class,
                bbox: GroundBox::from_params(&t.params, range),
            })
            .collect();
        acc.add_scene(p, &truth);
    }
    Ok(())
}

#[derive(Default)]
struct Sums {
    scenes: usize,
    filtered: usize,
    first_correct: usize,
    ade: f64,
    fde: f64,
    l2: Vec<f64>,
    ce_sum: f64,
    correct: i64,
    tokens: usize,
}

impl Sums {
    /// Adds a plan's displacement errors against the example's ground truth (at `seconds`),
    /// and whether its first action is the label's.
    fn add_plan(&mut self, ex: &Example, plan: &Candidate, seconds: &[(f64, usize)]) {
        let d = displacements(plan, &ex.gt_future);
        self.scenes += 1;
        self.ade += d.iter().sum::<f64>() / d.len().max(1) as f64;
        self.fde += d.last().copied().unwrap_or(0.0);
        for (j, &(_, k)) in seconds.iter().enumerate() {
            self.l2[j] += d.get(k).copied().unwrap_or(0.0);
        }
        if ex.labels.is_filtered() {
            self.filtered += 1;
        } else if plan.action_indices.first() == ex.labels.actions.first() {
            self.first_correct += 1;
        }
    }
}

fn teacher_forced(
    model: &TisaPlanner,
    examples: &[Example],
    config: &tisa_core::ModelConfig,
    sums: &mut Sums,
) -> Result<(), EvalError> {
    let usable: Vec<&Example> = examples.iter().filter(|e| !e.labels.is_filtered()).collect();
    if usable.is_empty() {
        return Ok(());
    }
    let host = HostBatch::from_examples(&usable, config).map_err(DataError::from)?;
    let batch = host.to_device(0..host.size, &model.device());
    // Normalised by 1: the sums come back and are averaged over all tokens at the end.
    let losses = model.forward_train(
        &batch,
        LossNorm {
            tokens: 1.0,
            seg_cells: 1.0,
            det: Default::default(),
        },
        AuxWeights::default(),
    );
    sums.ce_sum += losses.ce.into_scalar::<f32>() as f64;
    sums.correct += losses.correct.into_scalar::<i64>();
    sums.tokens += host.size * host.steps;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(pdms: f64) -> PdmResult {
        PdmResult {
            nc: 1.0,
            dac: 1.0,
            ttc: 1.0,
            ep: pdms,
            comfort: 1.0,
            pdms,
            progress: 0.0,
            reference_progress: 0.0,
            collision_time: None,
            ttc_time: None,
            comfort_checks: [true; 6],
        }
    }

    #[test]
    fn each_tag_averages_its_own_scenes_and_the_untagged_come_last() {
        let results = [result(1.0), result(0.5), result(0.0)];
        let tags = [
            vec![SceneTag::StoppedLead, SceneTag::Cyclist],
            vec![SceneTag::StoppedLead],
            vec![],
        ];
        let table = by_tag(&results, &tags);
        let names: Vec<&str> = table.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["cyclist", "stopped_lead", "(untagged)"]);
        assert_eq!(table[0].1.scenes, 1);
        assert_eq!(table[1].1.scenes, 2);
        assert!((table[1].1.pdms - 0.75).abs() < 1e-12);
        assert_eq!(table[2].1.pdms, 0.0);
        // Without any tag the breakdown would only repeat the whole table.
        assert!(by_tag(&results, &[vec![], vec![], vec![]]).is_empty());
    }
}
