//! Choosing an action from logits: greedy, or sampled with temperature and top-k from a seeded
//! stream. The trainer's burn inference and the server both call this, so a seed gives the same
//! plan in either.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Sampling {
    Greedy,
    /// Softmax of logits / temperature over the `top_k` largest (all when 0).
    Sample {
        temperature: f32,
        top_k: usize,
    },
}

/// The random stream of sample `index` of a request with `seed`: independent per sample, and the
/// same whatever the batch size.
pub fn sample_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// log softmax(logits)[index] at temperature 1: the policy's log-probability of the action.
pub fn log_prob(logits: &[f32], index: usize) -> f64 {
    let max = logits.iter().cloned().fold(f32::NEG_INFINITY, f32::max) as f64;
    let sum: f64 = logits.iter().map(|&l| (l as f64 - max).exp()).sum();
    logits[index] as f64 - max - sum.ln()
}

/// The index of the largest logit (the first one on ties).
pub fn argmax(logits: &[f32]) -> usize {
    let mut best = 0;
    for (i, &l) in logits.iter().enumerate() {
        if l > logits[best] {
            best = i;
        }
    }
    best
}

/// Chooses an action index from `logits`.
pub fn choose(logits: &[f32], mode: Sampling, rng: &mut ChaCha8Rng) -> usize {
    match mode {
        Sampling::Greedy => argmax(logits),
        Sampling::Sample { temperature, top_k } => {
            let t = temperature.max(1e-6) as f64;
            let mut order: Vec<usize> = (0..logits.len()).collect();
            let k = if top_k == 0 || top_k > logits.len() {
                logits.len()
            } else {
                top_k
            };
            if k < logits.len() {
                // Stable: equal logits keep index order, so the choice is reproducible.
                order.sort_by(|&a, &b| logits[b].total_cmp(&logits[a]).then(a.cmp(&b)));
                order.truncate(k);
            }
            let max = order
                .iter()
                .map(|&i| logits[i] as f64)
                .fold(f64::NEG_INFINITY, f64::max);
            let weights: Vec<f64> = order.iter().map(|&i| ((logits[i] as f64 - max) / t).exp()).collect();
            let total: f64 = weights.iter().sum();
            let mut u = rng.random::<f64>() * total;
            for (w, &i) in weights.iter().zip(&order) {
                if u < *w {
                    return i;
                }
                u -= w;
            }
            *order.last().unwrap_or(&0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_takes_first_max() {
        let mut rng = sample_rng(0, 0);
        assert_eq!(choose(&[1.0, 3.0, 3.0, 0.0], Sampling::Greedy, &mut rng), 1);
    }

    #[test]
    fn top_1_is_greedy_and_seeds_reproduce() {
        let logits: Vec<f32> = (0..100).map(|i| ((i * 37) % 17) as f32 * 0.1).collect();
        let mut rng = sample_rng(7, 0);
        assert_eq!(
            choose(
                &logits,
                Sampling::Sample {
                    temperature: 1.0,
                    top_k: 1
                },
                &mut rng
            ),
            argmax(&logits)
        );
        let draw = |seed, idx| {
            let mut r = sample_rng(seed, idx);
            (0..20)
                .map(|_| {
                    choose(
                        &logits,
                        Sampling::Sample {
                            temperature: 1.0,
                            top_k: 10,
                        },
                        &mut r,
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(draw(3, 1), draw(3, 1));
        assert_ne!(draw(3, 1), draw(3, 2));
    }

    #[test]
    fn log_prob_normalises() {
        let logits = [0.5f32, -1.0, 2.0];
        let total: f64 = (0..3).map(|i| log_prob(&logits, i).exp()).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }
}
