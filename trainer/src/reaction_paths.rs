//! `trainer probe --paths`: which of the encoder's two outputs carries a probe's reaction into
//! the plan. The decoder sees a scene through Ego_t (the ego query's attention over Env_t and the
//! status; every aligned token Ego_{t+k} starts from it) and through its cross-attention to
//! Env_t (each layer's keys and values, `memory`). Each case is planned again with one of the two
//! taken from the scene with the thing and the other from the scene without it: a plan that
//! still stops with only Ego_t of the thing reacts through Ego_t; one that stops with only its
//! Env_t reacts through the cross-attention. A model without cross-attention has one path.

use crate::eval::EvalError;
use crate::infer::BurnRuntime;
use crate::model::TisaPlanner;
use crate::reaction_probes::inputs;
use tisa_core::Trajectory;
use tisa_runtime::{
    Encoded, EncoderInput, PlanError, PlanSpec, Runtime, RuntimeError, SceneTask, StepDecoder, Tensor as HostTensor,
};
use tisa_scenes::probe::{evaluate, Family, FamilyReport, ProbeCase, ProbeReport};
use tisa_scenes::Scene;

/// The probe reports of the mixed plans: each case's plan "with the thing" made from only one of
/// the encoder's outputs of the scene with it (the other from the scene without it), scored
/// against the plan of the scene without it as `trainer probe` scores the real one.
pub struct PathReports {
    /// Ego_t of the scene with the thing, Env_t of the scene without.
    pub ego_only: ProbeReport,
    /// Env_t of the scene with the thing, Ego_t of the scene without.
    pub env_only: ProbeReport,
}

/// The mixed plans of every case, `batch` cases at a time; `without` are the plans of the
/// scenes without the thing (as `probe_model` made them).
pub fn reaction_paths(
    model: &TisaPlanner,
    cases: &[ProbeCase],
    without: &[Trajectory],
    batch: usize,
) -> Result<PathReports, EvalError> {
    let rt = BurnRuntime::new(model);
    let (mut ego_only, mut env_only) = (Vec::with_capacity(cases.len()), Vec::with_capacity(cases.len()));
    for chunk in cases.chunks(batch.max(1)) {
        let with: Vec<&Scene> = chunk.iter().map(|c| &c.with).collect();
        let plain: Vec<&Scene> = chunk.iter().map(|c| &c.without).collect();
        let input = inputs(model, &plain)?;
        let a = rt.encode(&inputs(model, &with)?).map_err(PlanError::from)?;
        let b = rt.encode(&input).map_err(PlanError::from)?;
        let speeds: Vec<f64> = plain.iter().map(|s| tisa_scenes::example::status(s).speed()).collect();
        let mixed = |ego: &Encoded, env: &Encoded| Encoded {
            ego_token: ego.ego_token.clone(),
            memory: env.memory.clone(),
        };
        ego_only.extend(plan_encoded(&rt, mixed(&a, &b), &input, &speeds)?);
        env_only.extend(plan_encoded(&rt, mixed(&b, &a), &input, &speeds)?);
    }
    let report = |plans: &[Trajectory]| evaluate(cases, plans, without).map_err(EvalError::Input);
    Ok(PathReports {
        ego_only: report(&ego_only)?,
        env_only: report(&env_only)?,
    })
}

/// Greedy plans from a given encoding (`input` only sets the batch: the encoder does not run).
fn plan_encoded(
    rt: &BurnRuntime<'_>,
    encoded: Encoded,
    input: &EncoderInput,
    speeds: &[f64],
) -> Result<Vec<Trajectory>, EvalError> {
    let specs: Vec<PlanSpec> = speeds.iter().map(|&v| PlanSpec::greedy(v)).collect();
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    let given = Given { inner: rt, encoded };
    let planner = rt.planner();
    let dt = planner.horizon.dt;
    let mut plans = Vec::with_capacity(speeds.len());
    for scene in planner.plan_scenes(&given, input, &tasks)? {
        let candidate = scene?
            .candidates
            .into_iter()
            .next()
            .ok_or_else(|| PlanError::BadOutput("a greedy plan with no candidate".into()))?;
        plans.push(candidate.trajectory(dt));
    }
    Ok(plans)
}

/// The burn runtime with its encoder's answer given in advance.
struct Given<'r, 'm> {
    inner: &'r BurnRuntime<'m>,
    encoded: Encoded,
}

impl Runtime for Given<'_, '_> {
    fn name(&self) -> &'static str {
        "burn (given encoding)"
    }

    fn encode(&self, _input: &EncoderInput) -> Result<Encoded, RuntimeError> {
        Ok(self.encoded.clone())
    }

    fn decoder<'a>(&'a self, encoded: &Encoded, rows: &[usize]) -> Result<Box<dyn StepDecoder + 'a>, RuntimeError> {
        self.inner.decoder(encoded, rows)
    }

    fn decode_full(&self, encoded: &Encoded, states: &HostTensor) -> Result<HostTensor, RuntimeError> {
        self.inner.decode_full(encoded, states)
    }
}

/// Per family: the decisive cases passed and how far the plan moves, with the whole encoding of
/// the scene with the thing (`full`, the probe's own report), with only its Ego_t and with only
/// its Env_t (a Markdown table).
pub fn table(full: &ProbeReport, paths: &PathReports) -> String {
    let mut s = String::from(
        "| family | decisive | passed: whole encoding · Ego_t only · Env_t only | plan moved (m): whole · Ego_t only · Env_t only |\n\
         | --- | --- | --- | --- |\n",
    );
    let reports = [full, &paths.ego_only, &paths.env_only];
    for family in Family::ALL {
        let Some(whole) = family_of(full, family) else { continue };
        let passed: Vec<String> = reports
            .iter()
            .map(|r| family_of(r, family).map_or("–".into(), |f| f.reacted.to_string()))
            .collect();
        let moved: Vec<String> = reports
            .iter()
            .map(|r| {
                family_of(r, family)
                    .and_then(|f| f.mean_moved)
                    .map_or("–".into(), |m| format!("{m:.2}"))
            })
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} |\n",
            family.name(),
            whole.decisive,
            passed.join(" · "),
            moved.join(" · ")
        ));
    }
    s
}

fn family_of(report: &ProbeReport, family: Family) -> Option<&FamilyReport> {
    report.families.iter().find(|f| f.family == family)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Preset;
    use crate::reaction_probes::probe_model;
    use tisa_scenes::probe::{probe_set, Size};

    fn cases() -> Vec<ProbeCase> {
        probe_set(Size::Small)
            .into_iter()
            .filter(|c| c.family == Family::StoppedVehicle && c.comparable)
            .take(3)
            .collect()
    }

    fn model(cross_attention: bool) -> TisaPlanner {
        let mut config = Preset::builtin("tiny").unwrap().model;
        config.cross_attention = cross_attention;
        TisaPlanner::new(&config, &crate::infer::inference_device(), 5).unwrap()
    }

    fn ends(report: &ProbeReport) -> Vec<Option<f64>> {
        report.cases.iter().map(|c| c.moved).collect()
    }

    #[test]
    fn without_cross_attention_the_whole_reaction_goes_through_ego_t() {
        let (model, cases) = (model(false), cases());
        let (full, plans) = probe_model(&model, &cases, 2).unwrap();
        let paths = reaction_paths(&model, &cases, &plans.without, 2).unwrap();
        assert_eq!(ends(&paths.ego_only), ends(&full), "Ego_t is all the decoder sees");
        for c in &paths.env_only.cases {
            assert_eq!(c.moved, Some(0.0), "{}: no path from Env_t to the plan", c.label);
        }
    }

    #[test]
    fn a_given_encoding_of_the_scene_itself_plans_as_the_model_does() {
        let (model, cases) = (model(true), cases());
        let (full, plans) = probe_model(&model, &cases, 2).unwrap();
        let with: Vec<&Scene> = cases.iter().map(|c| &c.with).collect();
        let input = inputs(&model, &with).unwrap();
        let rt = BurnRuntime::new(&model);
        let speeds: Vec<f64> = with.iter().map(|s| tisa_scenes::example::status(s).speed()).collect();
        let given = plan_encoded(&rt, rt.encode(&input).unwrap(), &input, &speeds).unwrap();
        assert_eq!(
            given, plans.with,
            "the wrapper changes nothing but where the encoding comes from"
        );
        let paths = reaction_paths(&model, &cases, &plans.without, 3).unwrap();
        for report in [&paths.ego_only, &paths.env_only] {
            assert_eq!(report.cases.len(), cases.len());
        }
        let table = table(&full, &paths);
        assert!(
            table.contains(&format!("| {} | ", Family::StoppedVehicle.name())),
            "{table}"
        );
    }
}
