//! `trainer probe`: the world's reaction probes (`tisa_scenes::probe`) on a checkpoint — every
//! case planned greedily with and without the thing it controls, from the sensors rendered as
//! the model was trained.

use crate::eval::EvalError;
use crate::infer::plan_greedy;
use crate::model::TisaPlanner;
use tisa_core::Trajectory;
use tisa_runtime::{EncoderInput, Tensor};
use tisa_scenes::probe::{evaluate, ProbeCase, ProbeReport};
use tisa_scenes::{ExampleConfig, Scene};

/// The model's inputs for `scenes` (sensors as the model was trained with, the status).
pub(crate) fn inputs(model: &TisaPlanner, scenes: &[&Scene]) -> Result<EncoderInput, EvalError> {
    let cfg = ExampleConfig::for_model(model.config());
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
    Ok(EncoderInput {
        lidar_bev: Tensor::new(vec![b, c, size, size], bev).map_err(EvalError::Input)?,
        status: Tensor::new(vec![b, tisa_core::STATUS_DIM], status).map_err(EvalError::Input)?,
        camera: cfg
            .camera
            .as_ref()
            .map(|cam| Tensor::new(vec![b, 3, cam.height, cam.width], camera).map_err(EvalError::Input))
            .transpose()?,
    })
}

/// Greedy plans of `scenes`, `batch` at a time, as trajectories from t = 0.
pub fn plan_scenes(model: &TisaPlanner, scenes: &[&Scene], batch: usize) -> Result<Vec<Trajectory>, EvalError> {
    let dt = model.config().horizon.dt;
    let mut out = Vec::with_capacity(scenes.len());
    for chunk in scenes.chunks(batch.max(1)) {
        let speeds: Vec<f64> = chunk.iter().map(|s| tisa_scenes::example::status(s).speed()).collect();
        let plans = plan_greedy(model, &inputs(model, chunk)?, &speeds)?;
        out.extend(plans.iter().map(|p| p.trajectory(dt)));
    }
    Ok(out)
}

/// The probes' plans: with the thing and without, per case.
pub struct ProbePlans {
    pub with: Vec<Trajectory>,
    pub without: Vec<Trajectory>,
}

/// The probe report of `model` on `cases`, and the plans behind it.
pub fn probe_model(
    model: &TisaPlanner,
    cases: &[ProbeCase],
    batch: usize,
) -> Result<(ProbeReport, ProbePlans), EvalError> {
    let with: Vec<&Scene> = cases.iter().map(|c| &c.with).collect();
    let without: Vec<&Scene> = cases.iter().map(|c| &c.without).collect();
    let plans = ProbePlans {
        with: plan_scenes(model, &with, batch)?,
        without: plan_scenes(model, &without, batch)?,
    };
    let report = evaluate(cases, &plans.with, &plans.without).map_err(EvalError::Input)?;
    Ok((report, plans))
}

/// The plan with the thing (cyan) over the plan without it (magenta), on the scene with it.
pub fn case_picture(case: &ProbeCase, with: &Trajectory, without: &Trajectory) -> image::RgbImage {
    crate::pictures::trajectories_picture(
        &case.with,
        &[(without, [230, 60, 230], 0), (with, crate::pictures::PLAN_COLOUR, 1)],
        400,
        40.0,
    )
}

/// Pictures of up to `per_family` decisive cases of each family, the failures first, into `dir`
/// (`<family>-<n>-{pass,fail}.png`).
pub fn write_pictures(
    dir: &std::path::Path,
    cases: &[ProbeCase],
    report: &ProbeReport,
    plans: &ProbePlans,
    per_family: usize,
) -> Result<Vec<std::path::PathBuf>, EvalError> {
    std::fs::create_dir_all(dir).map_err(|e| EvalError::Picture {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    let mut written = vec![];
    for family in tisa_scenes::probe::Family::ALL {
        let mut picked: Vec<usize> = (0..cases.len())
            .filter(|&i| cases[i].family == family && cases[i].decisive)
            .collect();
        picked.sort_by_key(|&i| report.cases[i].safe);
        for (n, &i) in picked.iter().take(per_family).enumerate() {
            let verdict = if report.cases[i].safe { "pass" } else { "fail" };
            let path = dir.join(format!("{family:?}-{n}-{verdict}.png").to_lowercase());
            case_picture(&cases[i], &plans.with[i], &plans.without[i])
                .save(&path)
                .map_err(|e| EvalError::Picture {
                    path: path.display().to_string(),
                    message: e.to_string(),
                })?;
            written.push(path);
        }
    }
    Ok(written)
}
