//! The model with candidate selection: each call asks the server for its greedy plan and for
//! sampled ones, scores them all with what a caller has at t (`tisa_scenes::select`: the PDM
//! scorer's rules against the present, the road users forecast at constant velocity) and
//! drives the best. Ties keep the greedy plan, so selection only departs from it for a
//! candidate that scores better.

use crate::http_planner::{trajectory, HttpPlanner, Sampling};
use tisa_core::Trajectory;
use tisa_scenes::closed_loop::{PlanCall, PlanError, Planner};
use tisa_scenes::select::{best_index, score_candidates};
use tisa_scenes::Scene;

#[derive(Debug, Clone)]
pub struct SelectingPlanner {
    greedy: HttpPlanner,
    sampled: HttpPlanner,
    name: String,
}

impl SelectingPlanner {
    /// Selection among the greedy plan of `server` and `samples` drawn at `temperature` over
    /// the `top_k` most likely actions.
    pub fn new(server: &HttpPlanner, samples: usize, temperature: f64, top_k: Option<usize>) -> SelectingPlanner {
        SelectingPlanner {
            greedy: server.with_sampling(Sampling::Greedy),
            sampled: server.with_sampling(Sampling::Sampled {
                samples,
                temperature,
                top_k,
            }),
            name: format!("model-selected-1+{samples}x-t{temperature}"),
        }
    }

    /// The server it asks (greedy).
    pub fn server(&self) -> &HttpPlanner {
        &self.greedy
    }

    /// The candidates of a call: the greedy plan first, then every sample.
    pub fn candidates(&self, scene: &Scene, call: PlanCall) -> Result<Vec<Trajectory>, String> {
        let v = scene.ego.velocity[0];
        let greedy = self.greedy.reply(scene, call)?;
        let sampled = self.sampled.reply(scene, call)?;
        let dt = sampled.horizon.dt;
        let samples = sampled.candidates.unwrap_or_else(|| vec![sampled.plan]);
        std::iter::once(trajectory(&greedy.plan, greedy.horizon.dt, v))
            .chain(samples.iter().map(|c| trajectory(c, dt, v)))
            .collect()
    }
}

impl Planner for SelectingPlanner {
    fn name(&self) -> String {
        self.name.clone()
    }

    fn plan(&mut self, scene: &Scene, call: PlanCall) -> Result<Trajectory, PlanError> {
        let mut candidates = self.candidates(scene, call)?;
        let scores = score_candidates(scene, &candidates)?;
        let best = best_index(&scores).ok_or("the server gave no candidate")?;
        Ok(candidates.swap_remove(best))
    }
}
