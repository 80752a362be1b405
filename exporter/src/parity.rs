//! Parity validation: every graph in tract and in ONNX Runtime against the burn model, on fresh
//! random inputs (and on real scenes where given); the step graph with its cache against
//! `decoder_full`; and whole greedy plans, which must pick the same action indices everywhere.
//!
//! The runtimes checked are the ones the server runs (`tisa_runtime`'s tract plans specialised
//! per axis size, its pooled ORT sessions), and the plans come from the one plan loop
//! (`tisa_runtime::Planner`) that serves them, with burn behind the same trait.

use crate::error::ExportError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tisa_core::actions::JOINT_ACTIONS;
use tisa_core::manifest::{Parity, ParityCriteria, ParityRecord};
use tisa_core::{ActionBins, ModelConfig};
use tisa_runtime::ort::OrtRuntime;
use tisa_runtime::tract::TractRuntime;
use tisa_runtime::{
    Encoded, EncoderInput, GraphBytes, PlanSpec, Planner, RowSharing, Runtime, RuntimeKind, RuntimeOptions, SceneTask,
    Tensor,
};

/// The contract: max |Δ| of logits between any runtime and burn.
pub const LOGIT_TOLERANCE: f64 = 1e-4;

/// The encoder's outputs (`ego_token`, `memory.*`) are feature values whose size depends on the
/// weights (an untrained ResNet-34 without batch-norm statistics reaches thousands), so they are
/// held to a relative bound: max |Δ| / max |burn value|, per output tensor. f32 rounding in deep
/// convolutions gives 1e-6..3e-5 (docs/parity.md); a wrong weight or layout gives
/// order 1.
pub const ENCODER_REL_TOLERANCE: f64 = 1e-4;

/// What every parity figure means, written into the manifest beside the figures.
pub const MEASURES: &str = "max_abs_diff: the largest |runtime - reference| over every value of \
the graph's outputs and every case; max_abs_reference: the largest |reference| over the same \
values; max_rel_diff: max |Δ| / max |reference| of each output tensor, the largest over tensors \
and batches (a norm-wise relative error, not element-wise). The reference is the burn model \
(decoder_full for step-vs-decoder_full). Graphs are fed burn's own intermediate results \
(step and decoder_full take burn's encoder outputs); plan(encoder+step) runs each runtime on its \
own results, so it includes the encoder's rounding.";

/// A runtime under test and the name its records carry in the manifest.
#[derive(Clone, Copy)]
pub struct Checked<'a> {
    pub label: &'static str,
    pub runtime: &'a dyn Runtime,
}

/// The graphs in tract and ONNX Runtime, built as the server builds them.
pub struct ServedRuntimes {
    pub tract: TractRuntime,
    pub ort: OrtRuntime,
}

impl ServedRuntimes {
    /// `ort_lib`: the ONNX Runtime library (as the server's `--ort-lib`); `None` looks for it
    /// as the server does.
    pub fn load(graphs: &GraphBytes<'_>, ort_lib: Option<&std::path::Path>) -> Result<ServedRuntimes, ExportError> {
        let ort = RuntimeOptions {
            kind: RuntimeKind::Ort,
            ort_lib: ort_lib.map(std::path::Path::to_path_buf),
            ..RuntimeOptions::default()
        };
        Ok(ServedRuntimes {
            tract: TractRuntime::load(graphs, &RuntimeOptions::default())?,
            ort: OrtRuntime::load(graphs, &ort)?,
        })
    }

    /// Both, under the names of their parity records.
    pub fn checked(&self) -> [Checked<'_>; 2] {
        [
            Checked {
                label: "tract",
                runtime: &self.tract,
            },
            Checked {
                label: "onnxruntime",
                runtime: &self.ort,
            },
        ]
    }
}

/// max |Δ|, max |reference| and their ratio over some tensors (ratios per tensor, then the max).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Diff {
    pub abs: f64,
    pub reference: f64,
    pub rel: f64,
}

impl Diff {
    /// `other` against the reference `reference`.
    pub fn of(reference: &Tensor, other: &Tensor) -> Diff {
        let abs = reference.max_abs_diff(other);
        let r = reference.max_abs();
        let rel = if abs == 0.0 {
            0.0
        } else if r > 0.0 {
            abs / r
        } else {
            f64::INFINITY
        };
        Diff { abs, reference: r, rel }
    }

    pub fn max(self, o: Diff) -> Diff {
        Diff {
            abs: self.abs.max(o.abs),
            reference: self.reference.max(o.reference),
            rel: self.rel.max(o.rel),
        }
    }
}

/// Encoder inputs for `n` random scenes: a sparse BEV raster of capped counts, a status vector
/// with a one-hot command and plausible motion.
pub fn random_encoder_inputs(cfg: &ModelConfig, n: usize, rng: &mut ChaCha8Rng) -> EncoderInput {
    let (c, s) = (cfg.bev.channels(), cfg.bev.size);
    let cap = cfg.bev.max_points_per_pixel.max(1);
    let bev: Vec<f32> = (0..n * c * s * s)
        .map(|_| {
            if rng.random::<f32>() < 0.8 {
                0.0
            } else {
                rng.random_range(1..=cap) as f32 / cap as f32
            }
        })
        .collect();
    let mut status = Vec::with_capacity(n * 8);
    for _ in 0..n {
        let cmd = rng.random_range(0..4usize);
        status.extend((0..4).map(|i| if i == cmd { 1.0 } else { 0.0 }));
        status.push(rng.random_range(0.0..15.0));
        status.push(rng.random_range(-0.5..0.5));
        status.push(rng.random_range(-3.0..3.0));
        status.push(rng.random_range(-1.0..1.0));
    }
    let camera = cfg.camera.as_ref().map(|cam| Tensor {
        shape: vec![n, 3, cam.height, cam.width],
        data: (0..n * 3 * cam.height * cam.width)
            .map(|_| rng.random::<f32>())
            .collect(),
    });
    EncoderInput {
        lidar_bev: Tensor {
            shape: vec![n, c, s, s],
            data: bev,
        },
        camera,
        status: Tensor {
            shape: vec![n, 8],
            data: status,
        },
    }
}

/// Plausible states (x, y, v, θ) for every step, [n, T, 4].
pub fn random_states(cfg: &ModelConfig, n: usize, rng: &mut ChaCha8Rng) -> Tensor {
    let t = cfg.horizon.steps;
    let mut data = Vec::with_capacity(n * t * 4);
    for _ in 0..n * t {
        data.push(rng.random_range(0.0..40.0));
        data.push(rng.random_range(-6.0..6.0));
        data.push(rng.random_range(0.0..15.0));
        data.push(rng.random_range(-0.6..0.6));
    }
    Tensor {
        shape: vec![n, t, 4],
        data,
    }
}

/// Per output tensor of the encoder, `other` against the reference; the largest of them.
fn encoding_diff(reference: &Encoded, other: &Encoded) -> Result<Diff, ExportError> {
    if reference.memory.len() != other.memory.len() {
        return Err(ExportError::Parity(format!(
            "the encoder gave {} memory layers, the reference {}",
            other.memory.len(),
            reference.memory.len()
        )));
    }
    Ok(reference
        .tensors()
        .zip(other.tensors())
        .map(|(r, o)| Diff::of(r, o))
        .fold(Diff::default(), Diff::max))
}

/// The rows of step `k` of `states` [n, T, 4].
fn states_at(states: &Tensor, k: usize) -> Vec<[f32; 4]> {
    let t = states.shape[1];
    (0..states.shape[0])
        .map(|i| {
            let at = (i * t + k) * 4;
            [
                states.data[at],
                states.data[at + 1],
                states.data[at + 2],
                states.data[at + 3],
            ]
        })
        .collect()
}

/// Logits [n, 8192] of step `k` out of decoder_full's [n, T, 8192].
fn logits_at(full: &Tensor, k: usize) -> Tensor {
    let (n, t, v) = (full.shape[0], full.shape[1], full.shape[2]);
    let data = (0..n)
        .flat_map(|i| full.data[(i * t + k) * v..(i * t + k + 1) * v].iter().copied())
        .collect();
    Tensor {
        shape: vec![n, v],
        data,
    }
}

/// The steps of `states` through the runtime's decoder with its cache: the logits of each step.
fn step_chain(runtime: &dyn Runtime, encoded: &Encoded, states: &Tensor) -> Result<Vec<Tensor>, ExportError> {
    let n = states.shape[0];
    let rows: Vec<usize> = (0..n).collect();
    let mut decoder = runtime.decoder(encoded, &rows)?;
    (0..states.shape[1])
        .map(|k| {
            let logits = decoder.step(&states_at(states, k))?;
            Ok(Tensor {
                shape: vec![n, JOINT_ACTIONS],
                data: logits.to_vec(),
            })
        })
        .collect()
}

/// The step chain against decoder_full (the reference).
fn chain_vs_full(chain: &[Tensor], full: &Tensor) -> Diff {
    chain
        .iter()
        .enumerate()
        .map(|(k, l)| Diff::of(&logits_at(full, k), l))
        .fold(Diff::default(), Diff::max)
}

/// `b` against the reference chain `a`.
fn chains_diff(a: &[Tensor], b: &[Tensor]) -> Diff {
    a.iter()
        .zip(b)
        .map(|(x, y)| Diff::of(x, y))
        .fold(Diff::default(), Diff::max)
}

/// Greedy plans of the scenes of `inputs` through the plan loop: each scene's action indices,
/// and the logits of every step.
pub(crate) struct GreedyPlans {
    pub actions: Vec<Vec<usize>>,
    pub step_logits: Vec<Tensor>,
}

pub(crate) fn greedy_plans(
    runtime: &dyn Runtime,
    cfg: &ModelConfig,
    inputs: &EncoderInput,
) -> Result<GreedyPlans, ExportError> {
    let planner = Planner {
        bins: ActionBins::default(),
        horizon: cfg.horizon,
    };
    let n = inputs.batch();
    let specs: Vec<PlanSpec> = (0..n)
        .map(|i| PlanSpec::greedy(inputs.status.data[i * tisa_core::STATUS_DIM + 4] as f64))
        .collect();
    let tasks: Vec<SceneTask<'_>> = specs.iter().map(SceneTask::new).collect();
    let mut step_logits = Vec::with_capacity(cfg.horizon.steps);
    let outputs = planner.plan_scenes_observed(runtime, inputs, &tasks, RowSharing::ByPrefix, &mut |_, logits| {
        step_logits.push(Tensor {
            // One row per scene still planned (each scene's greedy plan is one decoder row).
            shape: vec![logits.len() / JOINT_ACTIONS, JOINT_ACTIONS],
            data: logits.to_vec(),
        })
    })?;
    let actions = outputs
        .into_iter()
        .map(|r| {
            let out = r?;
            Ok(out.candidates[out.best]
                .action_indices
                .iter()
                .map(|a| a.joint())
                .collect())
        })
        .collect::<Result<_, tisa_runtime::PlanError>>()?;
    Ok(GreedyPlans { actions, step_logits })
}

/// What a parity run measured.
#[derive(Debug, Clone, Default)]
pub struct ParityRun {
    /// The manifest's records, plan counts and criteria.
    pub parity: Parity,
    /// Greedy plans that differed: (inputs kind, case index, runtime).
    pub disagreements: Vec<String>,
}

/// One batch of parity cases: encoder inputs, the states fed to the decoders, and their kind.
struct Cases<'a> {
    inputs: &'a EncoderInput,
    states: &'a Tensor,
    kind: &'a str,
    plans: bool,
}

/// Compares one batch of encoder inputs: graphs one by one (fed burn's intermediate results),
/// then whole plans (each runtime on its own results).
fn compare_batch(
    reference: &dyn Runtime,
    checked: &[Checked<'_>],
    cfg: &ModelConfig,
    cases: Cases<'_>,
    run: &mut ParityRun,
) -> Result<(), ExportError> {
    let (inputs, states, kind) = (cases.inputs, cases.states, cases.kind);
    let n = states.shape[0];
    let enc_ref = reference.encode(inputs)?;
    let chain_ref = step_chain(reference, &enc_ref, states)?;
    let full_ref = reference.decode_full(&enc_ref, states)?;
    let mut rec = |graph: &str, runtime: &str, d: Diff| {
        run.parity.records.push(ParityRecord {
            graph: graph.into(),
            runtime: runtime.into(),
            inputs: kind.into(),
            cases: n,
            max_abs_diff: d.abs,
            max_abs_reference: d.reference,
            max_rel_diff: d.rel,
        });
    };
    rec(
        "step-vs-decoder_full",
        reference.name(),
        chain_vs_full(&chain_ref, &full_ref),
    );
    for c in checked {
        let enc = c.runtime.encode(inputs)?;
        rec("encoder", c.label, encoding_diff(&enc_ref, &enc)?);
        let chain = step_chain(c.runtime, &enc_ref, states)?;
        rec("step", c.label, chains_diff(&chain_ref, &chain));
        let full = c.runtime.decode_full(&enc_ref, states)?;
        rec("decoder_full", c.label, Diff::of(&full_ref, &full));
        rec("step-vs-decoder_full", c.label, chain_vs_full(&chain, &full));
    }
    if !cases.plans {
        return Ok(());
    }
    let plan_ref = greedy_plans(reference, cfg, inputs)?;
    let mut agree = vec![true; n];
    for c in checked {
        let p = greedy_plans(c.runtime, cfg, inputs)?;
        for (i, (a, b)) in plan_ref.actions.iter().zip(&p.actions).enumerate() {
            if a != b {
                agree[i] = false;
                run.disagreements.push(format!(
                    "{kind} case {i}: {} {a:?} vs {} {b:?}",
                    reference.name(),
                    c.label
                ));
            }
        }
        let worst = chains_diff(&plan_ref.step_logits, &p.step_logits);
        run.parity.records.push(ParityRecord {
            graph: "plan(encoder+step)".into(),
            runtime: c.label.into(),
            inputs: kind.into(),
            cases: n,
            max_abs_diff: worst.abs,
            max_abs_reference: worst.reference,
            max_rel_diff: worst.rel,
        });
    }
    run.parity.plans_compared += n;
    run.parity.plans_agreeing += agree.iter().filter(|&&a| a).count();
    Ok(())
}

/// Merges records of the same graph, runtime and inputs (cases add up, each max is kept).
fn merge(records: Vec<ParityRecord>) -> Vec<ParityRecord> {
    let mut out: Vec<ParityRecord> = Vec::new();
    for r in records {
        match out
            .iter_mut()
            .find(|o| o.graph == r.graph && o.runtime == r.runtime && o.inputs == r.inputs)
        {
            Some(o) => {
                o.cases += r.cases;
                o.max_abs_diff = o.max_abs_diff.max(r.max_abs_diff);
                o.max_abs_reference = o.max_abs_reference.max(r.max_abs_reference);
                o.max_rel_diff = o.max_rel_diff.max(r.max_rel_diff);
            }
            None => out.push(r),
        }
    }
    out
}

/// How much parity to check.
#[derive(Debug, Clone)]
pub struct ParityOptions {
    /// Random cases for the graph-by-graph comparison.
    pub random_cases: usize,
    /// Random scenes for the greedy-plan comparison.
    pub plan_cases: usize,
    /// Cases per runtime call.
    pub batch: usize,
    pub seed: u64,
}

impl Default for ParityOptions {
    fn default() -> Self {
        ParityOptions {
            random_cases: 16,
            plan_cases: 100,
            batch: 25,
            seed: 0x0007_153a,
        }
    }
}

/// Runs the whole check of `checked` against `reference` (burn); `scenes` are real encoder
/// inputs in batches, where available.
pub fn check(
    reference: &dyn Runtime,
    checked: &[Checked<'_>],
    cfg: &ModelConfig,
    opts: &ParityOptions,
    scenes: &[EncoderInput],
) -> Result<ParityRun, ExportError> {
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let mut run = ParityRun::default();
    let batch = opts.batch.max(1);
    let mut left = opts.random_cases.max(opts.plan_cases);
    let mut graph_cases_left = opts.random_cases;
    while left > 0 {
        let n = left.min(batch);
        let inputs = random_encoder_inputs(cfg, n, &mut rng);
        let states = random_states(cfg, n, &mut rng);
        let plans = opts.plan_cases > run.parity.plans_compared;
        if graph_cases_left > 0 || plans {
            let cases = Cases {
                inputs: &inputs,
                states: &states,
                kind: "random",
                plans,
            };
            compare_batch(reference, checked, cfg, cases, &mut run)?;
        }
        graph_cases_left = graph_cases_left.saturating_sub(n);
        left -= n;
    }
    for inputs in scenes {
        let states = random_states(cfg, inputs.batch(), &mut rng);
        let cases = Cases {
            inputs,
            states: &states,
            kind: "scenes",
            plans: true,
        };
        compare_batch(reference, checked, cfg, cases, &mut run)?;
    }
    run.parity.records = merge(std::mem::take(&mut run.parity.records));
    run.parity.criteria = ParityCriteria {
        encoder_max_rel_diff: ENCODER_REL_TOLERANCE,
        greedy_plans: "identical action indices in every runtime".into(),
        logits_max_abs_diff: LOGIT_TOLERANCE,
    };
    run.parity.measures = MEASURES.into();
    Ok(run)
}

/// `value <= bound`, false for NaN.
fn within(value: f64, bound: f64) -> bool {
    value.is_finite() && value <= bound
}

/// Fails when a logits figure exceeds [`LOGIT_TOLERANCE`] (absolute), an encoder figure exceeds
/// [`ENCODER_REL_TOLERANCE`] (relative), or a plan differs.
pub fn enforce(run: &ParityRun) -> Result<(), ExportError> {
    // burn against itself (cached steps vs the whole sequence) first: when the reference cannot
    // agree with itself to the tolerance, the model is ill-conditioned, whatever the export does.
    if let Some(r) = run
        .parity
        .records
        .iter()
        .find(|r| r.runtime == "burn" && !within(r.max_abs_diff, LOGIT_TOLERANCE))
    {
        return Err(ExportError::Parity(format!(
            "burn's own cached steps and decoder_full differ by max |Δ logits| {:.3e} (relative {:.3e}) on {} \
             inputs, more than the {LOGIT_TOLERANCE:e} tolerance before any export is involved: the model \
             amplifies f32 rounding (an untrained model without batch-norm statistics does; see \
             tisa_exporter::calibrate and docs/parity.md)",
            r.max_abs_diff, r.max_rel_diff, r.inputs
        )));
    }
    for r in &run.parity.records {
        let how = format!(
            "max |Δ| {:.3e}, max |reference| {:.3e}, relative {:.3e}",
            r.max_abs_diff, r.max_abs_reference, r.max_rel_diff
        );
        if r.is_logits() && !within(r.max_abs_diff, LOGIT_TOLERANCE) {
            return Err(ExportError::Parity(format!(
                "{} in {} on {} inputs: logits {how}: |Δ| exceeds {LOGIT_TOLERANCE:e}",
                r.graph, r.runtime, r.inputs
            )));
        }
        if !r.is_logits() && !within(r.max_rel_diff, ENCODER_REL_TOLERANCE) {
            return Err(ExportError::Parity(format!(
                "{} in {} on {} inputs: {how}: the relative difference exceeds {ENCODER_REL_TOLERANCE:e}",
                r.graph, r.runtime, r.inputs
            )));
        }
    }
    if !run.disagreements.is_empty() {
        return Err(ExportError::Parity(format!(
            "{} of {} greedy plans differ between runtimes: {}",
            run.parity.plans_compared - run.parity.plans_agreeing,
            run.parity.plans_compared,
            run.disagreements.join("; ")
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(data: &[f32]) -> Tensor {
        Tensor::new(vec![data.len()], data.to_vec()).unwrap()
    }

    fn fig(graph: &str, runtime: &str, abs: f64, reference: f64) -> ParityRecord {
        ParityRecord {
            graph: graph.into(),
            runtime: runtime.into(),
            inputs: "random".into(),
            cases: 1,
            max_abs_diff: abs,
            max_abs_reference: reference,
            max_rel_diff: abs / reference,
        }
    }

    fn run_of(records: Vec<ParityRecord>) -> ParityRun {
        ParityRun {
            parity: Parity {
                records,
                ..Parity::default()
            },
            disagreements: Vec::new(),
        }
    }

    #[test]
    fn diffs_are_absolute_and_relative_to_the_reference_magnitude() {
        let d = Diff::of(&t(&[1000.0, -2000.0]), &t(&[1000.5, -2000.0]));
        assert_eq!((d.abs, d.reference, d.rel), (0.5, 2000.0, 0.5 / 2000.0));
        assert_eq!(Diff::of(&t(&[0.0]), &t(&[0.0])).rel, 0.0);
        assert_eq!(Diff::of(&t(&[0.0]), &t(&[1.0])).rel, f64::INFINITY);
        // Per-tensor ratios: a small tensor's error is not hidden by a large tensor's magnitude.
        let m = Diff::of(&t(&[1000.0]), &t(&[1000.0])).max(Diff::of(&t(&[1.0]), &t(&[1.5])));
        assert_eq!((m.abs, m.reference, m.rel), (0.5, 1000.0, 0.5));
    }

    #[test]
    fn enforce_holds_logits_absolutely_and_the_encoder_relatively() {
        // Encoder features in the thousands: 5e-3 absolute is 2.5e-6 relative, accepted.
        let ok = run_of(vec![
            fig("encoder", "tract", 5e-3, 2e3),
            fig("step", "tract", 5e-5, 2.0),
            fig("step-vs-decoder_full", "burn", 2e-6, 2.0),
        ]);
        enforce(&ok).expect("within the criteria");
        let e = enforce(&run_of(vec![fig("encoder", "onnxruntime", 0.5, 2.0)]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("encoder") && e.contains("relative"), "{e}");
        let e = enforce(&run_of(vec![fig("plan(encoder+step)", "tract", 2e-4, 1e3)]))
            .unwrap_err()
            .to_string();
        assert!(e.contains("plan(encoder+step)") && e.contains("exceeds 1e-4"), "{e}");
        let mut nan = fig("decoder_full", "tract", f64::NAN, 1.0);
        nan.max_rel_diff = f64::NAN;
        assert!(enforce(&run_of(vec![nan])).is_err());
        // The reference disagreeing with itself is named as such, before any runtime's figure.
        let e = enforce(&run_of(vec![
            fig("step", "tract", 1e-3, 2.0),
            fig("step-vs-decoder_full", "burn", 2e-3, 2.0),
        ]))
        .unwrap_err()
        .to_string();
        assert!(e.contains("burn's own") && e.contains("calibrate"), "{e}");
    }
}
