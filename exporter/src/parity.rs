//! Parity validation: every graph in tract and in ONNX Runtime against the burn model, on fresh
//! random inputs (and on real scenes where given); the step graph with its cache against
//! `decoder_full`; and whole greedy plans, which must pick the same action indices everywhere.

use crate::error::ExportError;
use crate::plan::{greedy_plans, memory_of};
use crate::runtime::{find, Engine, Named, TensorF32};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tisa_core::manifest::{Parity, ParityRecord};
use tisa_core::ModelConfig;

/// The contract: max |Δ| of logits between any runtime and burn.
pub const LOGIT_TOLERANCE: f64 = 1e-4;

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

fn max_diff(a: &[(String, TensorF32)], b: &[(String, TensorF32)]) -> Result<f64, ExportError> {
    let mut m: f64 = 0.0;
    for (name, t) in a {
        m = m.max(t.max_abs_diff(find(b, name)?));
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

fn chain_vs_full(chain: &[TensorF32], full: &TensorF32) -> f64 {
    chain
        .iter()
        .enumerate()
        .map(|(k, l)| l.max_abs_diff(&logits_at(full, k)))
        .fold(0.0, f64::max)
}

fn chains_diff(a: &[TensorF32], b: &[TensorF32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.max_abs_diff(y)).fold(0.0, f64::max)
}

/// What a parity run measured.
#[derive(Debug, Clone, Default)]
pub struct ParityRun {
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
    let mut rec = |graph: &str, runtime: &str, d: f64| {
        run.parity.records.push(ParityRecord {
            graph: graph.into(),
            runtime: runtime.into(),
            inputs: kind.into(),
            cases: n,
            max_abs_diff: d,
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
        rec("decoder_full", name, full.max_abs_diff(&full_ref));
        rec("step-vs-decoder_full", name, chain_vs_full(&chain, &full));
    }
    if !plans {
        return Ok(());
    }
    let plan_ref = greedy_plans(burn, cfg, inputs)?;
    let mut agree = vec![true; n];
    for e in others.iter_mut() {
        let p = greedy_plans(e, cfg, inputs)?;
        let mut worst: f64 = 0.0;
        for (i, (a, b)) in plan_ref.actions.iter().zip(&p.actions).enumerate() {
            if a != b {
                agree[i] = false;
                run.disagreements
                    .push(format!("{kind} case {i}: burn {a:?} vs {} {b:?}", e.name()));
            }
        }
        for (a, b) in plan_ref.step_logits.iter().zip(&p.step_logits) {
            worst = worst.max(a.max_abs_diff(b));
        }
        run.parity.records.push(ParityRecord {
            graph: "plan(encoder+step)".into(),
            runtime: e.name().into(),
            inputs: kind.into(),
            cases: n,
            max_abs_diff: worst,
        });
    }
    run.parity.plans_compared += n;
    run.parity.plans_agreeing += agree.iter().filter(|&&a| a).count();
    Ok(())
}

/// Merges records of the same graph, runtime and inputs (cases add up, the max is kept).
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
    Ok(run)
}

/// Fails when a logits figure exceeds the tolerance or a plan differs.
pub fn enforce(run: &ParityRun) -> Result<(), ExportError> {
    for r in &run.parity.records {
        let logits = r.graph != "encoder";
        if logits && (r.max_abs_diff.is_nan() || r.max_abs_diff > LOGIT_TOLERANCE) {
            return Err(ExportError::Parity(format!(
                "{} in {} on {} inputs: max |Δ logits| {:.3e} exceeds {LOGIT_TOLERANCE:e}",
                r.graph, r.runtime, r.inputs, r.max_abs_diff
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
