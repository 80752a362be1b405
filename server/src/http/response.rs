//! The `POST /v1/plan` reply. It deserialises too, for clients, the load generator and tests.

use serde::{Deserialize, Serialize};
use tisa_core::kinematics::EgoState;
use tisa_core::sampling::Sampling;
use tisa_core::trajectory::{Horizon, Trajectory};
use tisa_core::Pose2;
use tisa_runtime::{Candidate, PlanOutput};
use tisa_scenes::PdmScores;
use utoipa::ToSchema;

use crate::planning::selection::{Scored, SelectRule};

/// One trajectory: the T states after each step, in the ego frame at t (origin at the rear
/// axle, x forward, y left).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Trajectory)]
pub struct TrajectoryReply {
    /// [x, y, heading] of the rear axle after each step (m, m, rad), ego frame at t.
    pub poses: Vec<[f64; 3]>,
    /// m/s after each step.
    pub speeds: Vec<f64>,
    /// [acceleration m/s², yaw rate rad/s] of each step.
    pub actions: Vec<[f64; 2]>,
    /// Joint action indices (i_accel · 64 + i_yaw).
    pub action_indices: Vec<usize>,
    /// The policy's log-probability of the trajectory (temperature 1).
    pub log_prob: f64,
}

impl From<&Candidate> for TrajectoryReply {
    fn from(c: &Candidate) -> Self {
        TrajectoryReply {
            poses: c.states.iter().map(|s| [s.x, s.y, s.heading]).collect(),
            speeds: c.states.iter().map(|s| s.v).collect(),
            actions: c.actions.iter().map(|a| [a.accel, a.yaw_rate]).collect(),
            action_indices: c.action_indices.iter().map(|a| a.joint()).collect(),
            log_prob: c.log_prob,
        }
    }
}

impl TrajectoryReply {
    /// The plan as the PDM scorer reads it: the ego at t (at `speed_at_t`), then the T poses
    /// at `dt`, in the frame of t.
    pub fn trajectory(&self, dt: f64, speed_at_t: f64) -> Trajectory {
        let mut plan = Trajectory::from_states(&EgoState::initial(speed_at_t), &[], dt, Vec::new());
        for (k, (p, v)) in self.poses.iter().zip(&self.speeds).enumerate() {
            plan.timestamps.push((k + 1) as f64 * dt);
            plan.poses.push(Pose2::new(p[0], p[1], p[2]));
            plan.speeds.push(*v);
        }
        plan
    }
}

/// How the candidates were decoded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Sampling)]
pub struct SamplingReply {
    /// `greedy` or `sample`.
    pub mode: String,
    /// With `sample`: the softmax temperature.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub temperature: Option<f32>,
    /// With `sample`: the k most likely actions sampled among (0: all).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub top_k: Option<usize>,
    pub seed: u64,
    /// Candidates decoded.
    pub samples: usize,
}

impl SamplingReply {
    pub fn new(mode: Sampling, seed: u64, samples: usize) -> Self {
        match mode {
            Sampling::Greedy => SamplingReply {
                mode: "greedy".into(),
                temperature: None,
                top_k: None,
                seed,
                samples,
            },
            Sampling::Sample { temperature, top_k } => SamplingReply {
                mode: "sample".into(),
                temperature: Some(temperature),
                top_k: Some(top_k),
                seed,
                samples,
            },
        }
    }
}

/// How the plan was chosen among the candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Selection)]
pub struct SelectionReply {
    /// `likelihood` or `score`.
    pub rule: String,
    /// With `score`: each candidate's PDM score against the scene at t, in candidate order (the
    /// plan is `best`; candidate 0 is the greedy plan).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scores: Option<Vec<PdmScores>>,
}

impl SelectionReply {
    pub fn new(rule: SelectRule, scored: Option<&Scored>) -> SelectionReply {
        SelectionReply {
            rule: rule.name().to_string(),
            scores: scored.map(|s| s.scores.iter().map(PdmScores::from).collect()),
        }
    }
}

/// Milliseconds per stage.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Timing)]
pub struct TimingReply {
    /// Parsing and validating the request.
    pub decode: f64,
    /// Building the encoder inputs (BEV, camera, scene rendering).
    pub features: f64,
    /// Waiting for a planning worker.
    pub queue: f64,
    /// The encoder call (the batch's, when batched).
    pub encoder: f64,
    /// Each decoder step.
    pub steps: Vec<f64>,
    /// The sum of `steps`.
    pub steps_total: f64,
    /// Choosing actions and kinematics, all steps.
    pub sampling: f64,
    /// Encoder + steps + sampling.
    pub plan: f64,
    /// Scoring the candidates against the scene (`"select": "score"`; 0 otherwise).
    #[serde(default)]
    pub scoring: f64,
    /// From the body received to the reply built.
    pub total: f64,
}

/// How the plan shared its encoder call and step loop (present when the server batches).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[schema(as = Batch)]
pub struct BatchReply {
    /// Requests planned together (1: alone); `timing_ms.encoder` and `steps` are the batch's.
    pub requests: usize,
    /// Decoder rows of the batch: the samples of all its requests.
    pub rows: usize,
    /// Milliseconds this request waited for its batch to close.
    pub window_ms: f64,
}

/// The plan, with the candidates it was chosen among and how long each stage took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PlanReply {
    /// The model's id (its manifest's `model_id`).
    pub model_id: String,
    /// `tract` or `ort` (ONNX Runtime).
    pub runtime: String,
    /// `features`, `sensors` or `scene`.
    pub input: String,
    /// The plan's steps and their spacing.
    pub horizon: Horizon,
    /// The plan: the candidate `selection` chose.
    #[serde(flatten)]
    pub plan: TrajectoryReply,
    /// Every sampled trajectory, when `samples` > 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub candidates: Option<Vec<TrajectoryReply>>,
    /// Index of the plan among the candidates.
    pub best: usize,
    /// How the candidates were decoded.
    pub sampling: SamplingReply,
    pub selection: SelectionReply,
    pub timing_ms: TimingReply,
    /// With dynamic batching on: the requests and rows planned together.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub batch: Option<BatchReply>,
}

/// What the handler knows besides the plan.
pub struct ReplyContext<'a> {
    pub model_id: &'a str,
    pub runtime: &'a str,
    pub input: &'a str,
    pub horizon: Horizon,
    pub sampling: SamplingReply,
    pub selection: SelectionReply,
    pub timing: TimingReply,
    /// With batching on: how long the request waited for its batch to close, ms.
    pub batch_window_ms: Option<f64>,
}

impl PlanReply {
    pub fn new(out: &PlanOutput, ctx: ReplyContext<'_>) -> PlanReply {
        let mut timing = ctx.timing;
        timing.encoder = out.timing.encoder_ms;
        timing.steps = out.timing.steps_ms.clone();
        timing.steps_total = out.timing.steps_ms.iter().sum();
        timing.sampling = out.timing.sampling_ms;
        timing.plan = out.timing.total_ms;
        let candidates = (out.candidates.len() > 1).then(|| out.candidates.iter().map(TrajectoryReply::from).collect());
        let plan = out
            .candidates
            .get(out.best)
            .map(TrajectoryReply::from)
            .unwrap_or(TrajectoryReply {
                poses: vec![],
                speeds: vec![],
                actions: vec![],
                action_indices: vec![],
                log_prob: 0.0,
            });
        PlanReply {
            model_id: ctx.model_id.to_string(),
            runtime: ctx.runtime.to_string(),
            input: ctx.input.to_string(),
            horizon: ctx.horizon,
            plan,
            candidates,
            best: out.best,
            sampling: ctx.sampling,
            selection: ctx.selection,
            timing_ms: timing,
            batch: ctx.batch_window_ms.map(|window_ms| BatchReply {
                requests: out.batch.requests,
                rows: out.batch.rows,
                window_ms,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_core::actions::ActionIndex;
    use tisa_core::kinematics::{Action, EgoState};
    use tisa_runtime::{BatchShare, PlanTiming};

    #[test]
    fn reply_shape_round_trips() {
        let c = Candidate {
            initial: EgoState::initial(2.0),
            states: vec![EgoState {
                x: 1.0,
                y: 0.5,
                v: 2.0,
                heading: 0.1,
            }],
            actions: vec![Action {
                accel: 1.0,
                yaw_rate: 0.2,
            }],
            action_indices: vec![ActionIndex(4100)],
            log_prob: -3.5,
        };
        let out = PlanOutput {
            candidates: vec![c.clone(), c],
            best: 1,
            timing: PlanTiming {
                steps_ms: vec![1.0, 2.0],
                ..Default::default()
            },
            batch: BatchShare { requests: 3, rows: 5 },
        };
        let r = PlanReply::new(
            &out,
            ReplyContext {
                model_id: "m",
                runtime: "tract",
                input: "features",
                horizon: Horizon { steps: 1, dt: 0.5 },
                sampling: SamplingReply::new(
                    Sampling::Sample {
                        temperature: 1.0,
                        top_k: 0,
                    },
                    3,
                    2,
                ),
                selection: SelectionReply::new(SelectRule::Likelihood, None),
                timing: TimingReply::default(),
                batch_window_ms: Some(0.25),
            },
        );
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["poses"], serde_json::json!([[1.0, 0.5, 0.1]]));
        assert_eq!(v["actions"], serde_json::json!([[1.0, 0.2]]));
        assert_eq!(v["speeds"], serde_json::json!([2.0]));
        assert_eq!(v["action_indices"], serde_json::json!([4100]));
        assert_eq!(v["candidates"].as_array().unwrap().len(), 2);
        assert_eq!(v["timing_ms"]["steps_total"], 3.0);
        assert_eq!(v["sampling"]["mode"], "sample");
        assert_eq!(v["selection"], serde_json::json!({"rule": "likelihood"}));
        assert_eq!(
            v["batch"],
            serde_json::json!({"requests": 3, "rows": 5, "window_ms": 0.25})
        );
        let back: PlanReply = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
    }
}
