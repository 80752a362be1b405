//! Autoregressive inference in burn: the encoder once, then T decoder steps with the KV cache.
//! Each step's logits go through `tisa_core::sampling::Sampler::choose` (greedy, or temperature and
//! top-k from `sample_rng(seed, i)` for sample i, one draw per step in step order), the chosen
//! action through `tisa_core::kinematics::step` in f64, and the new state, as f32, is the next
//! step's input. The server runs the same loop on the ONNX graphs, so a seed gives the same plan.

use crate::model::{EncoderOut, KvCache, TisaPlanner};
use burn::tensor::{Device, Tensor, TensorData};
use rand_chacha::ChaCha8Rng;
use tisa_core::actions::{ActionIndex, JOINT_ACTIONS};
use tisa_core::kinematics::{step, Action, EgoState};
#[cfg(test)]
use tisa_core::sampling::log_prob; // the reference that infer/tests.rs checks plans against
use tisa_core::sampling::{sample_rng, Sampler, Sampling};
use tisa_core::trajectory::Trajectory;
use tisa_core::ActionBins;

#[derive(Debug, thiserror::Error)]
pub enum InferError {
    #[error("{0}")]
    Input(String),
    #[error("reading logits: {0}")]
    Read(String),
}

/// One planned trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub actions: Vec<ActionIndex>,
    /// The bin values of `actions`.
    pub controls: Vec<Action>,
    /// The states after each action (T), in the frame of t.
    pub states: Vec<EgoState>,
    /// Σ_k log softmax(logits_k)[action_k] at temperature 1 (the policy's sequence log-prob).
    pub log_prob: f64,
    pub initial: EgoState,
}

impl Plan {
    /// The plan as a trajectory at 0, Δt, …, T·Δt.
    pub fn trajectory(&self, dt: f64) -> Trajectory {
        Trajectory::from_states(&self.initial, &self.states, dt, self.controls.clone())
    }
}

fn read_rows(logits: Tensor<2>) -> Result<Vec<f32>, InferError> {
    logits
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| InferError::Read(format!("{e:?}")))
}

/// Rolls out one plan per row of `enc` (B rows), from `initial_speeds[b]`, row b drawing from
/// `rngs[b]`.
pub fn rollout(
    model: &TisaPlanner,
    enc: &EncoderOut,
    initial_speeds: &[f64],
    sampling: Sampling,
    rngs: &mut [ChaCha8Rng],
) -> Result<Vec<Plan>, InferError> {
    let [b, _] = enc.ego_token.dims();
    if initial_speeds.len() != b || rngs.len() != b {
        return Err(InferError::Input(format!(
            "{b} rows, {} speeds, {} random streams",
            initial_speeds.len(),
            rngs.len()
        )));
    }
    let cfg = model.config();
    let dt = cfg.horizon.dt;
    let bins = ActionBins::default();
    let device = enc.ego_token.device();
    let mut plans: Vec<Plan> = initial_speeds
        .iter()
        .map(|&v| {
            let initial = EgoState::initial(v);
            Plan {
                actions: vec![],
                controls: vec![],
                states: vec![],
                log_prob: 0.0,
                initial,
            }
        })
        .collect();
    let mut current: Vec<EgoState> = plans.iter().map(|p| p.initial).collect();
    let mut cache = KvCache::new();
    let mut sampler = Sampler::new();
    for _ in 0..cfg.horizon.steps {
        let input: Vec<f32> = current.iter().flat_map(|s| s.to_input()).collect();
        let state = Tensor::<2>::from_data(TensorData::new(input, [b, 4]), &device);
        let (logits, present) = model.step(enc.ego_token.clone(), &enc.memory, state, &cache);
        cache = present;
        let rows = read_rows(logits)?;
        for (i, plan) in plans.iter_mut().enumerate() {
            let row = &rows[i * JOINT_ACTIONS..(i + 1) * JOINT_ACTIONS];
            let choice = sampler.choose(row, sampling, &mut rngs[i]);
            let index = choice.index;
            let action =
                ActionIndex::new(index).ok_or_else(|| InferError::Read(format!("action {index} out of range")))?;
            let control = bins.action(action);
            plan.log_prob += choice.log_prob;
            current[i] = step(&current[i], control, dt);
            plan.actions.push(action);
            plan.controls.push(control);
            plan.states.push(current[i]);
        }
    }
    Ok(plans)
}

/// The sensor inputs of a batch of scenes: `bev` [B, C, H, W], `status` [B, 8], `camera`.
#[derive(Debug, Clone)]
pub struct SceneInputs {
    pub bev: Tensor<4>,
    pub status: Tensor<2>,
    pub camera: Option<Tensor<4>>,
}

/// How many plans to draw for one scene, how, and from which seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleRequest {
    pub sampling: Sampling,
    pub samples: usize,
    pub seed: u64,
}

/// `samples` plans of one scene in one batch: the scene is encoded once and its encoding
/// broadcast; sample i draws from `sample_rng(seed, i)`.
pub fn plan_samples(
    model: &TisaPlanner,
    inputs: SceneInputs,
    speed: f64,
    req: SampleRequest,
) -> Result<Vec<Plan>, InferError> {
    if inputs.bev.dims()[0] != 1 || inputs.status.dims() != [1, 8] || req.samples == 0 {
        return Err(InferError::Input(
            "plan_samples takes one scene ([1, …] inputs) and samples ≥ 1".into(),
        ));
    }
    let enc = model.encode(inputs.bev, inputs.status, inputs.camera);
    let n = req.samples as i64;
    let wide = EncoderOut {
        ego_token: enc.ego_token.expand([n, -1]),
        env: enc.env.expand([n, -1, -1]),
        memory: enc
            .memory
            .into_iter()
            .map(|(k, v)| (k.expand([n, -1, -1, -1]), v.expand([n, -1, -1, -1])))
            .collect(),
    };
    let mut rngs: Vec<ChaCha8Rng> = (0..req.samples as u64).map(|i| sample_rng(req.seed, i)).collect();
    rollout(model, &wide, &vec![speed; req.samples], req.sampling, &mut rngs)
}

/// Greedy plans of a batch of scenes, one per row, from `speeds[b]`.
pub fn plan_greedy(model: &TisaPlanner, inputs: SceneInputs, speeds: &[f64]) -> Result<Vec<Plan>, InferError> {
    let enc = model.encode(inputs.bev, inputs.status, inputs.camera);
    let mut rngs: Vec<ChaCha8Rng> = (0..speeds.len() as u64).map(|i| sample_rng(0, i)).collect();
    rollout(model, &enc, speeds, Sampling::Greedy, &mut rngs)
}

/// The device inference runs on (no autodiff).
pub fn inference_device() -> Device {
    Device::flex()
}

#[cfg(test)]
mod tests;
