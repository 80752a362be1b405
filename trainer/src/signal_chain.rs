//! `trainer probe --signal`: where a probe's thing is lost on its way to the plan. For each
//! comparable case the scene with the thing and the scene without it go through the encoder,
//! and each stage is compared: the BEV raster (pixels that differ), the sensor tokens Env_t at
//! the backbone cells the thing covers and elsewhere, the ego token Ego_t, and the segmentation
//! head's belief that a road user is in those cells. A thing the raster shows and the
//! segmentation head finds has reached the encoder; if the plan still does not move, the
//! decoder does not use it.

use crate::eval::EvalError;
use crate::host_tensor::to_burn;
use crate::model::TisaPlanner;
use crate::reaction_probes::inputs;
use burn::tensor::activation::softmax;
use serde::Serialize;
use tisa_core::example::{MOVING_SPEED, SEG_AGENT, SEG_CLASSES_WITH_MOTION};
use tisa_scenes::probe::{Family, Hazard, ProbeCase, ProbeReport};
use tisa_scenes::{ExampleConfig, Scene};

/// One case's comparison, stage by stage (`None` where the stage does not apply).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CaseSignal {
    pub family: Family,
    pub label: String,
    /// BEV pixels where any channel differs between the two scenes.
    pub raster_pixels: usize,
    /// Backbone cells the thing covers at t (from the segmentation target's road users): 0 when
    /// it is outside the raster.
    pub thing_cells: usize,
    /// Mean ‖Δ token‖ over the thing's cells, over the mean token norm of the scene without it.
    pub tokens_at_thing: Option<f64>,
    /// The same over every other BEV cell (how far the change spreads).
    pub tokens_elsewhere: Option<f64>,
    /// ‖Δ Ego_t‖ / ‖Ego_t‖ (without).
    pub ego_token: f64,
    /// The segmentation head's mean probability of a road user in the thing's cells, with the
    /// thing and without it (models with the head).
    pub seg_with: Option<f64>,
    pub seg_without: Option<f64>,
    /// Of that road-user probability with the thing, the share the head gives to a road user
    /// standing still (heads that tell moving from standing ones): a standing car read as a
    /// moving one is a lead to follow, not an obstacle to stop behind.
    pub seg_standing: Option<f64>,
    /// The thing's speed at t, m/s (a road user; `None` for the lane end): what the head's
    /// standing share is to be read against.
    pub thing_speed: Option<f64>,
}

/// The encoder-side comparison of every comparable case (non-comparable cases are left out).
pub fn signal_chain(
    model: &TisaPlanner,
    cases: &[ProbeCase],
    batch: usize,
) -> Result<Vec<(usize, CaseSignal)>, EvalError> {
    let picked: Vec<usize> = (0..cases.len()).filter(|&i| cases[i].comparable).collect();
    let mut out = Vec::with_capacity(picked.len());
    for chunk in picked.chunks(batch.max(1)) {
        let with: Vec<&Scene> = chunk.iter().map(|&i| &cases[i].with).collect();
        let without: Vec<&Scene> = chunk.iter().map(|&i| &cases[i].without).collect();
        let a = Encoded::of(model, &with)?;
        let b = Encoded::of(model, &without)?;
        for (j, &i) in chunk.iter().enumerate() {
            out.push((i, compare(model, &cases[i], &a, &b, j)));
        }
    }
    Ok(out)
}

/// What the encoder made of a batch of scenes, on the host.
struct Encoded {
    raster: Vec<f32>,
    /// [B, n_env, d]
    env: Vec<f32>,
    /// [B, d]
    ego: Vec<f32>,
    /// The road-user probability of each BEV cell, [B, h·w] (models with a segmentation head).
    road_user: Option<Vec<f32>>,
    /// The probability of a standing road user, [B, h·w] (heads with the moving class).
    standing: Option<Vec<f32>>,
}

impl Encoded {
    fn of(model: &TisaPlanner, scenes: &[&Scene]) -> Result<Encoded, EvalError> {
        let input = inputs(model, scenes)?;
        let device = model.device();
        let err = |e: tisa_runtime::RuntimeError| EvalError::Input(e.to_string());
        let bev = to_burn::<4>(&input.lidar_bev, &device).map_err(err)?;
        let status = to_burn::<2>(&input.status, &device).map_err(err)?;
        let camera = input
            .camera
            .as_ref()
            .map(|c| to_burn::<4>(c, &device))
            .transpose()
            .map_err(err)?;
        let (enc, features) = model.encode_with_features(bev, status, camera);
        let (mut road_user, mut standing) = (None, None);
        if let Some(logits) = model.segmentation(features) {
            let [b, k, h, w] = logits.dims();
            let agent = (SEG_AGENT as usize).min(k);
            let p = softmax(logits, 1);
            road_user = Some(host(p.clone().slice([0..b, agent..k, 0..h, 0..w]).sum_dim(1))?);
            if k >= SEG_CLASSES_WITH_MOTION {
                standing = Some(host(p.slice([0..b, agent..agent + 1, 0..h, 0..w]))?);
            }
        }
        Ok(Encoded {
            raster: input.lidar_bev.data,
            env: host(enc.env)?,
            ego: host(enc.ego_token)?,
            road_user,
            standing,
        })
    }
}

fn host<const D: usize>(t: burn::tensor::Tensor<D>) -> Result<Vec<f32>, EvalError> {
    t.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| EvalError::Input(format!("reading the encoder's output: {e:?}")))
}

fn norm(v: &[f32]) -> f64 {
    v.iter().map(|&x| f64::from(x) * f64::from(x)).sum::<f64>().sqrt()
}

fn distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2))
        .sum::<f64>()
        .sqrt()
}

fn mean(values: impl Iterator<Item = f64>) -> Option<f64> {
    let (sum, n) = values.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    (n > 0).then(|| sum / n as f64)
}

/// The backbone cells (row-major over the BEV token grid) where a road user stands in `with`
/// and none in `without`: the thing.
fn thing_cells(case: &ProbeCase, cfg: &ExampleConfig, grid: usize) -> Vec<usize> {
    let size = cfg.bev.size;
    let with = tisa_scenes::example::seg_target(&case.with, &cfg.bev, false);
    let without = tisa_scenes::example::seg_target(&case.without, &cfg.bev, false);
    let stride = size / grid.max(1);
    let mut cells: Vec<usize> = (0..size * size)
        .filter(|&p| with[p] >= SEG_AGENT && without[p] < SEG_AGENT)
        .map(|p| (p / size / stride) * grid + (p % size) / stride)
        .collect();
    cells.sort_unstable();
    cells.dedup();
    cells
}

fn compare(model: &TisaPlanner, case: &ProbeCase, a: &Encoded, b: &Encoded, j: usize) -> CaseSignal {
    let config = model.config();
    let cfg = ExampleConfig::for_model(config);
    let d = config.d_model;
    let (n_env, grid) = (config.env_tokens(), config.bev.size / config.backbone.stride());
    let pixels = config.bev.size * config.bev.size;
    let channels = cfg.bev.channels();
    let raster = |e: &Encoded, c: usize, p: usize| e.raster[(j * channels + c) * pixels + p];
    let raster_pixels = (0..pixels)
        .filter(|&p| (0..channels).any(|c| raster(a, c, p) != raster(b, c, p)))
        .count();
    let token = |e: &'_ Encoded, i: usize| -> Vec<f32> { e.env[(j * n_env + i) * d..(j * n_env + i + 1) * d].to_vec() };
    let cells = if config.status_only {
        vec![]
    } else {
        thing_cells(case, &cfg, grid)
    };
    let scale = mean((0..n_env).map(|i| norm(&token(b, i)))).unwrap_or(1.0).max(1e-12);
    let change = |i: usize| distance(&token(a, i), &token(b, i)) / scale;
    let bev_cells = grid * grid;
    let tokens_at_thing = mean(cells.iter().map(|&i| change(i)));
    let tokens_elsewhere = (!cells.is_empty())
        .then(|| mean((0..bev_cells).filter(|i| !cells.contains(i)).map(change)))
        .flatten();
    let ego = |e: &'_ Encoded| -> Vec<f32> { e.ego[j * d..(j + 1) * d].to_vec() };
    let at_thing = |p: &Option<Vec<f32>>| {
        p.as_ref()
            .and_then(|p| mean(cells.iter().map(|&c| f64::from(p[j * bev_cells + c]))))
    };
    let seg_with = at_thing(&a.road_user);
    CaseSignal {
        family: case.family,
        label: case.label.clone(),
        raster_pixels,
        thing_cells: cells.len(),
        tokens_at_thing,
        tokens_elsewhere,
        ego_token: distance(&ego(a), &ego(b)) / norm(&ego(b)).max(1e-12),
        seg_with,
        seg_without: at_thing(&b.road_user),
        seg_standing: at_thing(&a.standing)
            .zip(seg_with)
            .map(|(standing, road_user)| standing / road_user.max(1e-12)),
        thing_speed: thing_speed(case),
    }
}

fn thing_speed(case: &ProbeCase) -> Option<f64> {
    let id = match case.hazard {
        Hazard::RoadUser { id, .. } | Hazard::Crossing { id, .. } => id,
        Hazard::Drivable => return None,
    };
    case.with.agents.iter().find(|a| a.id == id).map(|a| a.state.speed())
}

/// Of the decisive cases whose thing moves at t, those passed and all, split by whether the
/// head reads the thing as standing (more than half its road-user probability) or as moving:
/// "passed/all · passed/all", or "–" without such cases (or a head without the moving class).
fn moving_split<'a>(cases: impl Iterator<Item = (bool, &'a CaseSignal)>) -> String {
    let (mut standing, mut moving) = ((0, 0), (0, 0));
    for (passed, c) in cases {
        let (Some(share), Some(speed)) = (c.seg_standing, c.thing_speed) else {
            continue;
        };
        if speed > MOVING_SPEED {
            let n = if share > 0.5 { &mut standing } else { &mut moving };
            *n = (n.0 + usize::from(passed), n.1 + 1);
        }
    }
    if standing.1 + moving.1 == 0 {
        return "–".into();
    }
    format!("{}/{} · {}/{}", standing.0, standing.1, moving.0, moving.1)
}

/// Each family's means over its comparable cases whose thing is in the raster, and the
/// segmentation head's belief split by whether the decisive cases were passed (a Markdown table).
pub fn table(signals: &[(usize, CaseSignal)], report: &ProbeReport) -> String {
    let mut s = String::from(
        "| family | cases in the raster (of comparable) | raster pixels changed | Δ tokens at the thing · elsewhere | Δ Ego_t | seg head: road user at the thing, with · without | … in decisive cases passed · failed | … of it standing, passed · failed | moving at t, passed: read standing · read moving | plan moved (m) |\n\
         | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
    );
    let fmt = |v: Option<f64>, digits: usize| v.map_or("–".to_string(), |v| format!("{v:.digits$}"));
    for family in Family::ALL {
        let of: Vec<&(usize, CaseSignal)> = signals.iter().filter(|(_, c)| c.family == family).collect();
        if of.is_empty() {
            continue;
        }
        let seen: Vec<&(usize, CaseSignal)> = of.iter().copied().filter(|(_, c)| c.thing_cells > 0).collect();
        let over = |f: &dyn Fn(&CaseSignal) -> Option<f64>| mean(seen.iter().filter_map(|(_, c)| f(c)));
        let decisive = |passed: bool, f: &dyn Fn(&CaseSignal) -> Option<f64>| {
            mean(seen.iter().filter_map(|(i, c)| {
                let r = &report.cases[*i];
                (r.decisive && r.safe == passed).then(|| f(c)).flatten()
            }))
        };
        let moved = mean(seen.iter().filter_map(|(i, _)| report.cases[*i].moved));
        let split = moving_split(seen.iter().filter_map(|(i, c)| {
            let r = &report.cases[*i];
            r.decisive.then_some((r.safe, c))
        }));
        s.push_str(&format!(
            "| {} | {} of {} | {} | {} · {} | {} | {} · {} | {} · {} | {} · {} | {} | {} |\n",
            family.name(),
            seen.len(),
            of.len(),
            fmt(over(&|c| Some(c.raster_pixels as f64)), 0),
            fmt(over(&|c| c.tokens_at_thing), 3),
            fmt(over(&|c| c.tokens_elsewhere), 3),
            fmt(over(&|c| Some(c.ego_token)), 3),
            fmt(over(&|c| c.seg_with), 2),
            fmt(over(&|c| c.seg_without), 2),
            fmt(decisive(true, &|c| c.seg_with), 2),
            fmt(decisive(false, &|c| c.seg_with), 2),
            fmt(decisive(true, &|c| c.seg_standing), 2),
            fmt(decisive(false, &|c| c.seg_standing), 2),
            split,
            fmt(moved, 2),
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::reaction_probes::probe_model;
    use tisa_scenes::probe::{probe_set, Size};

    fn tiny() -> TisaPlanner {
        TisaPlanner::new(
            &Preset::builtin("tiny").unwrap().model,
            &crate::infer::inference_device(),
            3,
        )
        .unwrap()
    }

    #[test]
    fn a_stopped_car_changes_the_raster_and_the_tokens_where_it_stands_more_than_elsewhere() {
        let model = tiny();
        let cases: Vec<ProbeCase> = probe_set(Size::Small)
            .into_iter()
            .filter(|c| c.family == Family::StoppedVehicle && c.distance <= 12.0)
            .take(2)
            .collect();
        assert!(!cases.is_empty());
        let signals = signal_chain(&model, &cases, 4).unwrap();
        assert_eq!(signals.len(), cases.len());
        for (_, s) in &signals {
            assert!(s.thing_cells > 0, "{}: a car 12 m ahead is in the raster", s.label);
            assert!(s.raster_pixels > 0, "{}", s.label);
            let (at, elsewhere) = (s.tokens_at_thing.unwrap(), s.tokens_elsewhere.unwrap());
            assert!(at > elsewhere, "{}: {at} at the car vs {elsewhere} elsewhere", s.label);
            let (with, without) = (s.seg_with.unwrap(), s.seg_without.unwrap());
            assert!((0.0..=1.0).contains(&with) && (0.0..=1.0).contains(&without));
            assert_eq!(s.seg_standing, None, "tiny's head has no moving class");
            assert!(
                s.thing_speed.is_some_and(|v| v <= MOVING_SPEED),
                "{}: a stopped car",
                s.label
            );
        }
        let (report, _) = probe_model(&model, &cases, 4).unwrap();
        let table = table(&signals, &report);
        assert!(
            table.contains(&format!(
                "| {} | {} of {} |",
                Family::StoppedVehicle.name(),
                cases.len(),
                cases.len()
            )),
            "{table}"
        );
    }

    #[test]
    fn the_same_scene_twice_changes_nothing() {
        let model = tiny();
        let mut case = probe_set(Size::Small)
            .into_iter()
            .find(|c| c.family == Family::StoppedVehicle)
            .unwrap();
        case.without = case.with.clone();
        let signals = signal_chain(&model, std::slice::from_ref(&case), 1).unwrap();
        let s = &signals[0].1;
        assert_eq!((s.raster_pixels, s.thing_cells, s.tokens_at_thing), (0, 0, None));
        assert_eq!(s.ego_token, 0.0);
    }

    #[test]
    fn moving_things_are_split_by_how_the_head_reads_them() {
        let case = |standing: Option<f64>, speed: f64| CaseSignal {
            family: Family::BrakingLead,
            label: String::new(),
            raster_pixels: 1,
            thing_cells: 1,
            tokens_at_thing: None,
            tokens_elsewhere: None,
            ego_token: 0.0,
            seg_with: Some(0.9),
            seg_without: Some(0.0),
            seg_standing: standing,
            thing_speed: Some(speed),
        };
        let (a, b, c, d) = (
            case(Some(0.8), 5.0),
            case(Some(0.1), 5.0),
            case(Some(0.2), 3.0),
            case(Some(0.9), 0.0),
        );
        // d stands: it is not counted; c is read as moving and failed.
        let cases = [(true, &a), (true, &b), (false, &c), (true, &d)];
        assert_eq!(moving_split(cases.into_iter()), "1/1 · 1/2");
        assert_eq!(moving_split([(true, &d)].into_iter()), "–");
        let no_class = case(None, 5.0);
        assert_eq!(moving_split([(true, &no_class)].into_iter()), "–");
    }

    #[test]
    fn a_braking_lead_moves_at_t() {
        let case = probe_set(Size::Small)
            .into_iter()
            .find(|c| c.family == Family::BrakingLead && c.ego_speed >= 8.0)
            .unwrap();
        // From the ego's speed, braking at 6 m/s² for a second: 2 m/s left at 8 m/s.
        let speed = thing_speed(&case).unwrap();
        assert!(
            speed > MOVING_SPEED && speed < case.ego_speed,
            "{}: {speed}",
            case.label
        );
    }
}
