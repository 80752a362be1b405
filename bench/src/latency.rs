//! The measurements: one decoder step at a given batch and past length, T steps with the cache
//! against recomputing the sequence with `decoder_full`, the encoder, a whole plan.

use std::time::{Duration, Instant};
use tisa_core::sampling::Sampling;
use tisa_runtime::{Encoded, EncoderInput, PlanSpec, Planner, RowSharing, Runtime, RuntimeError, SceneTask, Tensor};

/// The encoding of `input` (one scene), repeated to `batch` rows.
pub fn encode_batch(rt: &dyn Runtime, input: &EncoderInput, batch: usize) -> Result<Encoded, RuntimeError> {
    let e = rt.encode(input)?;
    if batch > 1 {
        e.select_rows(&vec![0; batch])
            .map_err(|m| RuntimeError::new(rt.name(), m))
    } else {
        Ok(e)
    }
}

/// A decoder over every row of `encoded`, in order.
fn decoder_over<'a>(
    rt: &'a dyn Runtime,
    encoded: &Encoded,
) -> Result<Box<dyn tisa_runtime::StepDecoder + 'a>, RuntimeError> {
    let rows: Vec<usize> = (0..encoded.batch()).collect();
    rt.decoder(encoded, &rows)
}

/// `samples` plans from `initial_speed`: greedy for one, sampled at temperature 1 otherwise.
pub fn samples_spec(samples: usize, initial_speed: f64) -> PlanSpec {
    let sampling = if samples == 1 {
        Sampling::Greedy
    } else {
        Sampling::Sample {
            temperature: 1.0,
            top_k: 0,
        }
    };
    PlanSpec {
        initial_speed,
        samples,
        sampling,
        seed: 0,
        greedy_first: false,
    }
}

/// The states of step `k` of a straight rollout at 8 m/s, for `batch` rows.
pub fn straight(batch: usize, k: usize) -> Vec<[f32; 4]> {
    vec![[4.0 * k as f32, 0.0, 8.0, 0.0]; batch]
}

/// The time of the step that sees a past of `past_len` (the cache built by real steps first).
pub fn one_step(rt: &dyn Runtime, encoded: &Encoded, past_len: usize) -> Result<Duration, RuntimeError> {
    let batch = encoded.batch();
    let mut dec = decoder_over(rt, encoded)?;
    for k in 0..past_len {
        dec.step(&straight(batch, k))?;
    }
    let t = Instant::now();
    let logits = dec.step(&straight(batch, past_len))?;
    let d = t.elapsed();
    std::hint::black_box(logits);
    Ok(d)
}

/// T steps with the KV cache (the decoder work of one plan, without the encoder).
pub fn cached_decode(rt: &dyn Runtime, encoded: &Encoded, steps: usize) -> Result<Duration, RuntimeError> {
    let batch = encoded.batch();
    let t = Instant::now();
    let mut dec = decoder_over(rt, encoded)?;
    for k in 0..steps {
        std::hint::black_box(dec.step(&straight(batch, k))?);
    }
    Ok(t.elapsed())
}

/// The same T steps without a cache: step k reruns `decoder_full` over the k+1 states so far.
pub fn recomputed_decode(rt: &dyn Runtime, encoded: &Encoded, steps: usize) -> Result<Duration, RuntimeError> {
    let batch = encoded.batch();
    let t = Instant::now();
    for k in 1..=steps {
        let mut data = Vec::with_capacity(batch * k * 4);
        for _ in 0..batch {
            for j in 0..k {
                data.extend(straight(1, j)[0]);
            }
        }
        let states = Tensor {
            shape: vec![batch, k, 4],
            data,
        };
        std::hint::black_box(rt.decode_full(encoded, &states)?);
    }
    Ok(t.elapsed())
}

pub fn encoder(rt: &dyn Runtime, input: &EncoderInput) -> Result<Duration, RuntimeError> {
    let t = Instant::now();
    std::hint::black_box(rt.encode(input)?);
    Ok(t.elapsed())
}

/// One whole plan (encoder + T steps + sampling + kinematics) of the scene `input`.
pub fn plan(rt: &dyn Runtime, planner: &Planner, input: &EncoderInput, spec: &PlanSpec) -> Result<Duration, String> {
    plan_sharing(rt, planner, input, spec, RowSharing::ByPrefix)
}

/// A whole plan with its samples' decoder rows shared as `sharing` says.
pub fn plan_sharing(
    rt: &dyn Runtime,
    planner: &Planner,
    input: &EncoderInput,
    spec: &PlanSpec,
    sharing: RowSharing,
) -> Result<Duration, String> {
    let t = Instant::now();
    let out = planner
        .plan_scenes_observed(rt, input, &[SceneTask::new(spec)], sharing, &mut |_, _| {})
        .map_err(|e| e.to_string())?;
    std::hint::black_box(out);
    Ok(t.elapsed())
}

/// The median of `n` runs of `f`, after one warm-up run.
pub fn median_of<E>(n: usize, mut f: impl FnMut() -> Result<Duration, E>) -> Result<Duration, E> {
    f()?;
    let mut v: Vec<Duration> = (0..n.max(1)).map(|_| f()).collect::<Result<_, _>>()?;
    v.sort();
    Ok(v[v.len() / 2])
}
