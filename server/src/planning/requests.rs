//! Plan requests as the server plans them: each brings one scene's encoder inputs (batch 1) and
//! how to plan it; several are planned as one batch of the runtime's plan loop.

use std::sync::Arc;
use tisa_runtime::{EncoderInput, PlanError, PlanOutput, PlanSpec, Planner, Runtime, SceneTask, Select};

/// One scene to plan, as a request brings it.
#[derive(Clone)]
pub struct SceneRequest {
    /// Encoder inputs of batch 1.
    pub input: EncoderInput,
    pub spec: PlanSpec,
    /// Which candidate is the plan.
    pub select: Arc<dyn Select + Send>,
}

impl std::fmt::Debug for SceneRequest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneRequest")
            .field("input", &self.input)
            .field("spec", &self.spec)
            .finish_non_exhaustive()
    }
}

impl SceneRequest {
    /// The decoder rows this request takes: one per sample.
    pub fn rows(&self) -> usize {
        self.spec.rows()
    }
}

/// A request's plan, and how long it waited for it.
pub struct Planned {
    pub result: Result<PlanOutput, PlanError>,
    /// Waiting for the batch to close, ms (0 when planned alone).
    pub window_ms: f64,
    /// Then waiting for a planning worker, ms.
    pub queue_ms: f64,
}

/// One request of a batch, with its own cancellation (polled before every step).
#[derive(Clone, Copy)]
pub struct BatchItem<'a> {
    pub request: &'a SceneRequest,
    pub cancelled: &'a dyn Fn() -> bool,
}

impl<'a> BatchItem<'a> {
    fn task(&self) -> SceneTask<'a> {
        SceneTask {
            spec: &self.request.spec,
            select: &*self.request.select,
            cancelled: self.cancelled,
        }
    }
}

/// Plans several requests as one batch: one encoder call over their stacked scenes, one decoder
/// over all their rows, each row chosen with its own request's sampling and random stream, so
/// each answer is the one the request gets alone. A request whose rows go wrong fails alone; a
/// runtime failure fails them all. Requests whose inputs do not stack (cannot happen with
/// validated requests of one model) are planned one by one.
pub fn plan_requests(
    planner: &Planner,
    runtime: &dyn Runtime,
    items: &[BatchItem<'_>],
) -> Vec<Result<PlanOutput, PlanError>> {
    // A request alone is planned as it is: stacking a batch of one would copy its BEV for nothing.
    let one_scene_each = items.len() > 1 && items.iter().all(|it| it.request.input.batch() == 1);
    let stacked = one_scene_each
        .then(|| EncoderInput::stack(&items.iter().map(|it| &it.request.input).collect::<Vec<_>>()).ok())
        .flatten();
    let Some(input) = stacked else {
        return items
            .iter()
            .map(|it| planner.plan(runtime, &it.request.input, it.task()))
            .collect();
    };
    let tasks: Vec<SceneTask<'_>> = items.iter().map(BatchItem::task).collect();
    match planner.plan_scenes(runtime, &input, &tasks) {
        Ok(outs) => outs,
        Err(e) => items.iter().map(|_| Err(e.clone())).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tisa_runtime::{InputShapes, ModelFiles, MostLikely, RuntimeOptions, Tensor};

    fn never() -> bool {
        false
    }

    #[test]
    fn requests_that_do_not_stack_are_planned_one_by_one() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default");
        let model = ModelFiles::load(&dir).expect("the shipped model");
        let rt = tisa_runtime::load(&model.graphs(), &RuntimeOptions::default()).expect("tract");
        let planner = Planner::of(&model.manifest);
        let good = super::super::invariance::probe_requests(&InputShapes::of(&model.manifest.config)).swap_remove(0);
        let mut odd = good.clone();
        odd.input.lidar_bev = Tensor::new(vec![1, 2, 2, 2], vec![0.5; 8]).expect("tensor");
        odd.select = Arc::new(MostLikely);
        let items = [
            BatchItem {
                request: &good,
                cancelled: &never,
            },
            BatchItem {
                request: &odd,
                cancelled: &never,
            },
        ];
        let out = plan_requests(&planner, &*rt, &items);
        let first = out[0].as_ref().expect("the good request plans");
        assert_eq!(first.batch.requests, 1, "planned alone");
        let alone = plan_requests(&planner, &*rt, &items[..1]).remove(0).expect("alone");
        assert_eq!(first.candidates, alone.candidates);
        let e = out[1].as_ref().expect_err("a BEV of the wrong shape fails alone");
        assert!(e.to_string().contains("encoder.onnx"), "{e}");
    }
}
