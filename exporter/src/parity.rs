//! Parity validation: every graph in tract and in ONNX Runtime against the burn model, on fresh
//! random inputs (and on real scenes where given); the step graph with its cache against
//! `decoder_full`; and whole greedy plans, which must pick the same action indices everywhere.

use crate::error::ExportError;
use crate::plan::{greedy_plans, memory_of};
use crate::runtime::{find, Engine, Named, TensorF32};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tisa_core::manifest::{Parity, ParityCriteria, ParityRecord};
use tisa_core::ModelConfig;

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

/// max |Δ|, max |reference| and their ratio over some tensors (ratios per tensor, then the max).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Diff {
    pub abs: f64,
    pub reference: f64,
    pub rel: f64,
}

impl Diff {
    /// `other` against the reference `reference`.
    pub fn of(reference: &TensorF32, other: &TensorF32) -> Diff {
        let abs = reference.max_abs_diff(other);
        let r = reference.data.iter().fold(0.0f64, |m, &v| m.max((v as f64).abs()));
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
pub fn random_encoder_inputs(cfg: &ModelConfig, n: usize, rng: &mut ChaCha8Rng) -> Named {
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
    let mut v: Named = vec![(
        "lidar_bev".into(),
        TensorF32 {
            shape: vec![n, c, s, s],
            data: bev,
        },
    )];
    if let Some(cam) = &cfg.camera {
        let data = (0..n * 3 * cam.height * cam.width)
            .map(|_| rng.random::<f32>())
            .collect();
        v.push((
            "camera".into(),
            TensorF32 {
                shape: vec![n, 3, cam.height, cam.width],
                data,
            },
        ));
    }
    v.push((
        "status".into(),
        TensorF32 {
            shape: vec![n, 8],
            data: status,
        },
    ));
    v
}

/// Plausible states (x, y, v, θ) for every step, [n, T, 4].
pub fn random_states(cfg: &ModelConfig, n: usize, rng: &mut ChaCha8Rng) -> TensorF32 {
    let t = cfg.horizon.steps;
    let mut data = Vec::with_capacity(n * t * 4);
    for _ in 0..n * t {
        data.push(rng.random_range(0.0..40.0));
        data.push(rng.random_range(-6.0..6.0));
        data.push(rng.random_range(0.0..15.0));
        data.push(rng.random_range(-0.6..0.6));
    }
    TensorF32 {
        shape: vec![n, t, 4],
        data,
    }
}

fn max_diff(a: &[(String, TensorF32)], b: &[(String, TensorF32)]) -> Result<Diff, ExportError> {
    let mut m = Diff::default();
    for (name, t) in a {
        m = m.max(Diff::of(t, find(b, name)?));
    }
    Ok(m)
}

/// Step `k` of `states` [n, T, 4] as [n, 4].
fn state_at(states: &TensorF32, k: usize) -> TensorF32 {
    let (n, t) = (states.shape[0], states.shape[1]);
    let data = (0..n)
        .flat_map(|i| states.data[(i * t + k) * 4..(i * t + k) * 4 + 4].iter().copied())
        .collect();
    TensorF32 {
        shape: vec![n, 4],
        data,
    }
}

/// Logits [n, 8192] of step `k` out of decoder_full's [n, T, 8192].
fn logits_at(full: &TensorF32, k: usize) -> TensorF32 {
    let (n, t, v) = (full.shape[0], full.shape[1], full.shape[2]);
    let data = (0..n)
        .flat_map(|i| full.data[(i * t + k) * v..(i * t + k + 1) * v].iter().copied())
        .collect();
    TensorF32 {
        shape: vec![n, v],
        data,
    }
}

/// The steps of `states` through the step graph with the cache: the logits of each step.
fn step_chain(
    engine: &mut Engine,
    cfg: &ModelConfig,
    encoded: &[(String, TensorF32)],
    states: &TensorF32,
) -> Result<Vec<TensorF32>, ExportError> {
    let n = states.shape[0];
    let ego = find(encoded, "ego_token")?.clone();
    let memory = memory_of(cfg, encoded)?;
    let mut past = crate::plan::empty_past(cfg, n);
    let mut out_logits = Vec::new();
    for k in 0..cfg.horizon.steps {
        let mut given: Named = vec![("ego_token".into(), ego.clone()), ("state".into(), state_at(states, k))];
        given.extend(memory.iter().cloned());
        given.append(&mut past);
        let out = engine.step(&given)?;
        out_logits.push(find(&out, "logits")?.clone());
        past = out
            .into_iter()
            .filter(|(name, _)| name.starts_with("present."))
            .map(|(name, t)| (name.replacen("present.", "past_key_values.", 1), t))
            .collect();
    }
    Ok(out_logits)
}

fn full_logits(
    engine: &mut Engine,
    cfg: &ModelConfig,
    encoded: &[(String, TensorF32)],
    states: &TensorF32,
) -> Result<TensorF32, ExportError> {
    let mut given: Named = vec![
        ("ego_token".into(), find(encoded, "ego_token")?.clone()),
        ("states".into(), states.clone()),
    ];
    given.extend(memory_of(cfg, encoded)?);
    Ok(find(&engine.decode_full(&given)?, "logits")?.clone())
}

/// The step chain against decoder_full (the reference).
fn chain_vs_full(chain: &[TensorF32], full: &TensorF32) -> Diff {
    chain
        .iter()
        .enumerate()
        .map(|(k, l)| Diff::of(&logits_at(full, k), l))
        .fold(Diff::default(), Diff::max)
}

/// `b` against the reference chain `a`.
fn chains_diff(a: &[TensorF32], b: &[TensorF32]) -> Diff {
    a.iter()
        .zip(b)
        .map(|(x, y)| Diff::of(x, y))
        .fold(Diff::default(), Diff::max)
}

/// What a parity run measured.
#[derive(Debug, Clone, Default)]
pub struct ParityRun {
    /// The manifest's records, plan counts and criteria.
    pub parity: Parity,
    /// Greedy plans that differed: (inputs kind, case index, runtime).
    pub disagreements: Vec<String>,
}

/// Compares one batch of encoder inputs: graphs one by one (fed burn's intermediate results),
/// then whole plans (each runtime on its own results).
fn compare_batch(
    engines: &mut [Engine],
    cfg: &ModelConfig,
    inputs: &Named,
    states: &TensorF32,
    kind: &str,
    run: &mut ParityRun,
    plans: bool,
) -> Result<(), ExportError> {
    let n = states.shape[0];
    let (burn, others) = engines
        .split_first_mut()
        .ok_or_else(|| ExportError::Parity("no reference engine".into()))?;
    let enc_ref = burn.encode(inputs)?;
    let chain_ref = step_chain(burn, cfg, &enc_ref, states)?;
    let full_ref = full_logits(burn, cfg, &enc_ref, states)?;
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
    rec("step-vs-decoder_full", "burn", chain_vs_full(&chain_ref, &full_ref));
    for e in others.iter_mut() {
        let name = e.name();
        let enc = e.encode(inputs)?;
        rec("encoder", name, max_diff(&enc_ref, &enc)?);
        let chain = step_chain(e, cfg, &enc_ref, states)?;
        rec("step", name, chains_diff(&chain_ref, &chain));
        let full = full_logits(e, cfg, &enc_ref, states)?;
        rec("decoder_full", name, Diff::of(&full_ref, &full));
        rec("step-vs-decoder_full", name, chain_vs_full(&chain, &full));
    }
    if !plans {
        return Ok(());
    }
    let plan_ref = greedy_plans(burn, cfg, inputs)?;
    let mut agree = vec![true; n];
    for e in others.iter_mut() {
        let p = greedy_plans(e, cfg, inputs)?;
        let mut worst = Diff::default();
        for (i, (a, b)) in plan_ref.actions.iter().zip(&p.actions).enumerate() {
            if a != b {
                agree[i] = false;
                run.disagreements
                    .push(format!("{kind} case {i}: burn {a:?} vs {} {b:?}", e.name()));
            }
        }
        for (a, b) in plan_ref.step_logits.iter().zip(&p.step_logits) {
            worst = worst.max(Diff::of(a, b));
        }
        run.parity.records.push(ParityRecord {
            graph: "plan(encoder+step)".into(),
            runtime: e.name().into(),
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

/// Runs the whole check. `engines[0]` is the reference (burn); `scenes` are real encoder inputs
/// in batches, where available.
pub fn check(
    engines: &mut [Engine],
    cfg: &ModelConfig,
    opts: &ParityOptions,
    scenes: &[Named],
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
            compare_batch(engines, cfg, &inputs, &states, "random", &mut run, plans)?;
        }
        graph_cases_left = graph_cases_left.saturating_sub(n);
        left -= n;
    }
    for inputs in scenes {
        let n = find(inputs, "status")?.shape[0];
        let states = random_states(cfg, n, &mut rng);
        compare_batch(engines, cfg, inputs, &states, "scenes", &mut run, true)?;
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

    fn t(data: &[f32]) -> TensorF32 {
        TensorF32::new(vec![data.len()], data.to_vec()).unwrap()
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
