//! How a model planner of the closed loop chooses its plan, and the seed of each call, shared
//! by the planner over HTTP and the one in process so that both drive the same episodes.

use tisa_scenes::closed_loop::PlanCall;

/// How the model's plan is chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sampling {
    /// The most likely action at each step.
    Greedy,
    /// `samples` trajectories drawn at `temperature` over the `top_k` most likely actions
    /// (all without it); the server answers the most likely of them, or with `scored` the one
    /// of the best PDM score against the scene at t (`"select": "score"`: the greedy plan and
    /// `samples` − 1 samples).
    Sampled {
        samples: usize,
        temperature: f64,
        top_k: Option<usize>,
        scored: bool,
    },
}

impl Sampling {
    /// What tables and run folders call the model with this sampling.
    pub fn name(&self) -> String {
        match *self {
            Sampling::Greedy => "model-greedy".into(),
            Sampling::Sampled {
                samples,
                temperature,
                scored: false,
                ..
            } => format!("model-sampled-{samples}x-t{temperature}"),
            Sampling::Sampled {
                samples,
                temperature,
                scored: true,
                ..
            } => format!("model-scored-{samples}x-t{temperature}"),
        }
    }
}

/// SplitMix64: the seed of each call from the run's seed, the episode and the call's index,
/// so that a sampled episode replays exactly and calls draw independently.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The sampling seed of `call`: from the run's seed, the episode and the call's index, so that
/// a sampled episode replays exactly and its calls draw independently.
pub fn call_seed(seed: u64, call: PlanCall) -> u64 {
    mix(seed ^ mix(call.episode ^ mix(call.index as u64)))
}
