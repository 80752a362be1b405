//! `trainer probe`: the world's reaction probes (`tisa_scenes::probe`) on a checkpoint — every
//! case planned greedily with and without the thing it controls, from the sensors rendered as
//! the model was trained.

use crate::eval::EvalError;
use crate::infer::{plan_greedy, SceneInputs};
use crate::model::TisaPlanner;
use crate::scenes_source::example_config;
use burn::tensor::{Tensor, TensorData};
use tisa_core::Trajectory;
use tisa_scenes::probe::{evaluate, ProbeCase, ProbeReport};
use tisa_scenes::Scene;

/// The model's inputs for `scenes` (sensors as the model was trained with, the status).
fn inputs(model: &TisaPlanner, scenes: &[&Scene]) -> SceneInputs {
    let cfg = example_config(model.config());
    let device = model.device();
    let b = scenes.len();
    let mut bev = vec![];
    let mut camera = vec![];
    let mut status = vec![];
    for scene in scenes {
        bev.extend(tisa_scenes::example::lidar_bev(scene, &cfg).data);
        if let Some(c) = &cfg.camera {
            camera.extend(tisa_scenes::camera::render(scene, c).data);
        }
        status.extend(tisa_scenes::example::status(scene).to_array());
    }
    let (c, size) = (cfg.bev.channels(), cfg.bev.size);
    SceneInputs {
        bev: Tensor::from_data(TensorData::new(bev, [b, c, size, size]), &device),
        status: Tensor::from_data(TensorData::new(status, [b, 8]), &device),
        camera: cfg
            .camera
            .as_ref()
            .map(|cam| Tensor::from_data(TensorData::new(camera, [b, 3, cam.height, cam.width]), &device)),
    }
}

/// Greedy plans of `scenes`, `batch` at a time, as trajectories from t = 0.
pub fn plan_scenes(model: &TisaPlanner, scenes: &[&Scene], batch: usize) -> Result<Vec<Trajectory>, EvalError> {
    let dt = model.config().horizon.dt;
    let mut out = Vec::with_capacity(scenes.len());
    for chunk in scenes.chunks(batch.max(1)) {
        let speeds: Vec<f64> = chunk.iter().map(|s| tisa_scenes::example::status(s).speed()).collect();
        let plans = plan_greedy(model, inputs(model, chunk), &speeds)?;
        out.extend(plans.iter().map(|p| p.trajectory(dt)));
    }
    Ok(out)
}

/// The probe report of `model` on `cases`.
pub fn probe_model(model: &TisaPlanner, cases: &[ProbeCase], batch: usize) -> Result<ProbeReport, EvalError> {
    let with: Vec<&Scene> = cases.iter().map(|c| &c.with).collect();
    let without: Vec<&Scene> = cases.iter().map(|c| &c.without).collect();
    let plans_with = plan_scenes(model, &with, batch)?;
    let plans_without = plan_scenes(model, &without, batch)?;
    evaluate(cases, &plans_with, &plans_without).map_err(EvalError::Input)
}
