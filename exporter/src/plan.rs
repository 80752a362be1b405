//! The greedy plan loop of docs/architecture.md, over any [`Engine`]: encoder once, then T
//! single steps with the KV cache; each step takes the argmax action, the kinematic model (f64)
//! gives the next state, fed back as f32.

use crate::runtime::{find, Engine, Named, RuntimeError, TensorF32};
use tisa_core::actions::{ActionBins, ActionIndex};
use tisa_core::kinematics::{step, EgoState};
use tisa_core::sampling::argmax;
use tisa_core::ModelConfig;

/// The plans of a batch: action indices [N][T] and the logits of every step [T] × [N, 8192].
#[derive(Debug, Clone)]
pub struct Plans {
    pub actions: Vec<Vec<usize>>,
    pub step_logits: Vec<TensorF32>,
    /// The states fed to each step, [N, T, 4] (for replaying them through `decoder_full`).
    pub states: TensorF32,
    /// What the encoder produced (ego token and memory).
    pub encoded: Named,
}

fn fail(m: String) -> RuntimeError {
    RuntimeError::Failed {
        runtime: "plan",
        message: m,
    }
}

/// The empty cache: `past_key_values.{i}.key/value` of shape [N, heads, 0, d_head].
pub fn empty_past(cfg: &ModelConfig, n: usize) -> Named {
    let mut v = Vec::new();
    for i in 0..cfg.decoder_layers {
        for kind in ["key", "value"] {
            v.push((
                format!("past_key_values.{i}.{kind}"),
                TensorF32::zeros(vec![n, cfg.n_heads, 0, cfg.d_head()]),
            ));
        }
    }
    v
}

/// The memory tensors out of the encoder's outputs.
pub fn memory_of(cfg: &ModelConfig, encoded: &[(String, TensorF32)]) -> Result<Named, RuntimeError> {
    let mut v = Vec::new();
    if cfg.cross_attention {
        for i in 0..cfg.decoder_layers {
            for kind in ["key", "value"] {
                let name = format!("memory.{i}.{kind}");
                v.push((name.clone(), find(encoded, &name)?.clone()));
            }
        }
    }
    Ok(v)
}

/// Greedy plans for a batch of encoder inputs (`lidar_bev`, `status`, maybe `camera`).
pub fn greedy_plans(
    engine: &mut Engine,
    cfg: &ModelConfig,
    inputs: &[(String, TensorF32)],
) -> Result<Plans, RuntimeError> {
    let bins = ActionBins::default();
    let status = find(inputs, "status")?;
    let n = status.shape.first().copied().unwrap_or(0);
    if status.shape != [n, 8] {
        return Err(fail(format!("status has shape {:?}, expected [N, 8]", status.shape)));
    }
    let encoded = engine.encode(inputs)?;
    let ego = find(&encoded, "ego_token")?.clone();
    let memory = memory_of(cfg, &encoded)?;
    let mut states: Vec<EgoState> = (0..n)
        .map(|i| EgoState::initial(status.data[i * 8 + 4] as f64))
        .collect();
    let mut past = empty_past(cfg, n);
    let t = cfg.horizon.steps;
    let mut actions = vec![Vec::with_capacity(t); n];
    let mut step_logits = Vec::with_capacity(t);
    let mut fed = vec![0.0f32; n * t * 4];
    for k in 0..t {
        let state_data: Vec<f32> = states.iter().flat_map(|s| s.to_input()).collect();
        for (i, s) in states.iter().enumerate() {
            fed[(i * t + k) * 4..(i * t + k) * 4 + 4].copy_from_slice(&s.to_input());
        }
        let state = TensorF32::new(vec![n, 4], state_data).map_err(fail)?;
        let mut given: Named = vec![("ego_token".into(), ego.clone()), ("state".into(), state)];
        given.extend(memory.iter().cloned());
        given.append(&mut past);
        let out = engine.step(&given)?;
        let logits = find(&out, "logits")?.clone();
        let width = logits.data.len() / n.max(1);
        for (i, s) in states.iter_mut().enumerate() {
            let row = &logits.data[i * width..(i + 1) * width];
            let a = argmax(row);
            let idx = ActionIndex::new(a).ok_or_else(|| fail(format!("action {a} outside the vocabulary")))?;
            actions[i].push(a);
            *s = step(s, bins.action(idx), cfg.horizon.dt);
        }
        step_logits.push(logits);
        past = out
            .into_iter()
            .filter(|(name, _)| name.starts_with("present."))
            .map(|(name, t)| (name.replacen("present.", "past_key_values.", 1), t))
            .collect();
    }
    let states = TensorF32::new(vec![n, t, 4], fed).map_err(fail)?;
    Ok(Plans {
        actions,
        step_logits,
        states,
        encoded,
    })
}
