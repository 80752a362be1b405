//! The model driving in process: the scene rendered as `tisa-server` renders its `scene` input,
//! planned by `tisa-runtime`'s plan loop in tract or ONNX Runtime, greedy, sampled or with the
//! server's scored selection — the serving path without HTTP, so that an episode driven here
//! is the one the same model drives over HTTP.

use crate::http_planner::trajectory;
use crate::model_sampling::{call_seed, Sampling};
use std::sync::Arc;
use tisa_core::Trajectory;
use tisa_runtime::{ModelFiles, MostLikely, PlanSpec, Runtime, SceneTask, Select};
use tisa_scenes::closed_loop::{PlanCall, PlanError, Planner};
use tisa_scenes::forecast::SeenForecast;
use tisa_scenes::Scene;
use tisa_server::http::request::sampling_mode;
use tisa_server::http::response::TrajectoryReply;
use tisa_server::inputs::scene::render_scene;
use tisa_server::planning::selection::ScoreSelect;

/// A model loaded into a runtime, planning each call in process.
#[derive(Clone)]
pub struct RuntimePlanner {
    model: Arc<ModelFiles>,
    runtime: Arc<dyn Runtime>,
    planner: tisa_runtime::Planner,
    sampling: Sampling,
    seed: u64,
}

fn never() -> bool {
    false
}

impl RuntimePlanner {
    pub fn new(model: Arc<ModelFiles>, runtime: Arc<dyn Runtime>, sampling: Sampling, seed: u64) -> RuntimePlanner {
        RuntimePlanner {
            planner: tisa_runtime::Planner::of(&model.manifest),
            model,
            runtime,
            sampling,
            seed,
        }
    }

    /// The model's id and the runtime's name.
    pub fn model(&self) -> (&str, &str) {
        (self.model.model_id(), self.runtime.name())
    }

    /// The plan spec of a call, as the server makes it from the request the HTTP planner sends.
    fn spec(&self, initial_speed: f64, call: PlanCall) -> PlanSpec {
        match self.sampling {
            Sampling::Greedy => PlanSpec::greedy(initial_speed),
            Sampling::Sampled {
                samples,
                temperature,
                top_k,
                scored,
            } => PlanSpec {
                initial_speed,
                samples,
                sampling: sampling_mode(samples, Some(temperature), top_k.map(|k| k as u64)),
                seed: call_seed(self.seed, call),
                greedy_first: scored,
            },
        }
    }
}

impl Planner for RuntimePlanner {
    fn name(&self) -> String {
        format!("{}-in-process-{}", self.sampling.name(), self.runtime.name())
    }

    fn plan(&mut self, scene: &Scene, call: PlanCall) -> Result<Trajectory, PlanError> {
        let (input, status) = render_scene(scene, &self.model);
        let spec = self.spec(status.speed(), call);
        let dt = self.planner.horizon.dt;
        let scored = matches!(self.sampling, Sampling::Sampled { scored: true, .. })
            .then(|| ScoreSelect::new(scene.clone(), SeenForecast::Cautious, dt));
        let select: &dyn Select = match &scored {
            Some(s) => s,
            None => &MostLikely,
        };
        let task = SceneTask {
            spec: &spec,
            select,
            cancelled: &never,
        };
        let out = self.planner.plan(&*self.runtime, &input, task)?;
        let plan = out
            .candidates
            .get(out.best)
            .ok_or_else(|| format!("candidate {} chosen among {}", out.best, out.candidates.len()))?;
        // The plan as the server's reply carries it, read back as the HTTP planner reads it.
        Ok(trajectory(&TrajectoryReply::from(plan), dt, scene.ego.velocity[0])?)
    }
}
