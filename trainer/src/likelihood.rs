//! The policy's log-probability of given action sequences under teacher forcing: the decoder
//! run once over each whole sequence (`decode_full`), its inputs the kinematic rollout of the
//! sequence's own actions. DPO computes its policy term this way, and preference mining uses it
//! for candidates the policy did not sample (the expert's own plan).

use crate::batch::HostBatch;
use crate::model::TisaPlanner;
use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor, TensorData};
use tisa_core::actions::ActionIndex;
use tisa_core::kinematics::{step as kinematic_step, EgoState};
use tisa_core::ActionBins;

/// Σ_k log softmax(logits[n, k])[actions[n, k]]: the sequence log-probabilities [N] of
/// teacher-forced logits [N, T, K] and their actions [N, T].
pub fn sequence_log_probs(logits: Tensor<3>, actions: Tensor<2, Int>) -> Tensor<1> {
    let [n, t, _] = logits.dims();
    log_softmax(logits, 2)
        .gather(2, actions.reshape([n, t, 1]))
        .reshape([n, t])
        .sum_dim(1)
        .reshape([n])
}

/// The teacher-forcing inputs s_0 … s_{T−1} (x, y, v, θ) of an action sequence from speed `v0`.
pub fn teacher_inputs(v0: f64, actions: &[ActionIndex], dt: f64) -> Vec<[f32; 4]> {
    let bins = ActionBins::default();
    let mut s = EgoState::initial(v0);
    let mut out = Vec::with_capacity(actions.len());
    for a in actions {
        out.push(s.to_input());
        s = kinematic_step(&s, bins.action(*a), dt);
    }
    out
}

/// log π(sequence | scene) for each of `sequences` (each of the model's T actions), the scene
/// being the single example of `host`, the ego starting at `speed`.
pub fn scene_log_probs(
    model: &TisaPlanner,
    host: &HostBatch,
    speed: f64,
    sequences: &[Vec<ActionIndex>],
) -> Result<Vec<f64>, String> {
    let cfg = model.config();
    let (n, t) = (sequences.len(), cfg.horizon.steps);
    if host.size != 1 {
        return Err(format!("one scene at a time (the batch holds {})", host.size));
    }
    if let Some(bad) = sequences.iter().find(|s| s.len() != t) {
        return Err(format!("a sequence of {} actions, the model plans {t}", bad.len()));
    }
    if n == 0 {
        return Ok(Vec::new());
    }
    let device = model.device();
    let batch = host.to_device(0..1, &device);
    let enc = model.encode(batch.bev, batch.status, batch.camera);
    let index = Tensor::<1, Int>::from_data(TensorData::new(vec![0i64; n], [n]), &device);
    let memory: Vec<_> = enc
        .memory
        .into_iter()
        .map(|(k, v)| (k.select(0, index.clone()), v.select(0, index.clone())))
        .collect();
    let states: Vec<f32> = sequences
        .iter()
        .flat_map(|s| teacher_inputs(speed, s, cfg.horizon.dt))
        .flatten()
        .collect();
    let actions: Vec<i64> = sequences.iter().flatten().map(|a| a.joint() as i64).collect();
    let logits = model.decode_full(
        enc.ego_token.select(0, index),
        Tensor::<3>::from_data(TensorData::new(states, [n, t, 4]), &device),
        &memory,
    );
    let lp = sequence_log_probs(
        logits,
        Tensor::<2, Int>::from_data(TensorData::new(actions, [n, t]), &device),
    );
    lp.into_data()
        .try_to_vec::<f32>()
        .map(|v| v.into_iter().map(f64::from).collect())
        .map_err(|e| format!("reading the log-probabilities: {e:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    #[test]
    fn sequence_log_probs_sum_the_steps() {
        let device = Device::flex();
        let logits = Tensor::<3>::from_floats([[[0.0, 0.0], [1.0, 0.0]]], &device);
        let actions = Tensor::<2, Int>::from_data(TensorData::new(vec![1i64, 0], [1, 2]), &device);
        let got: f32 = sequence_log_probs(logits, actions).into_scalar();
        let expected = 0.5f64.ln() + (1f64.exp() / (1f64.exp() + 1.0)).ln();
        assert!((got as f64 - expected).abs() < 1e-6);
    }

    #[test]
    fn teacher_inputs_start_at_rest_in_the_frame_of_t_and_follow_the_actions() {
        let bins = ActionBins::default();
        let actions = vec![ActionIndex::from_bins(bins.nearest_accel(1.0), bins.nearest_yaw(0.0)); 4];
        let inputs = teacher_inputs(5.0, &actions, 0.5);
        assert_eq!(inputs.len(), 4);
        assert_eq!(inputs[0], EgoState::initial(5.0).to_input());
        assert!(
            inputs.windows(2).all(|w| w[1][0] > w[0][0] && w[1][2] > w[0][2]),
            "{inputs:?}"
        );
    }
}
