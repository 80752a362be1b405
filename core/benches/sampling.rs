//! Choosing actions: one plan's worth of rows (128 samples × T = 8 = 1024 rows of 8192 logits),
//! greedy and sampled, with `Sampler::choose` (action and log-probability in one call, scratch
//! reused) against the pre-issue-9 way (`choose` sorting and allocating per row, then a separate
//! `log_prob`), kept here as the baseline.
//! `cargo bench -p tisa-core --bench sampling`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;
use std::time::Duration;
use tisa_core::actions::JOINT_ACTIONS;
use tisa_core::sampling::{log_prob, sample_rng, Sampler, Sampling};

const ROWS: usize = 1024;

/// Logits spread like a trained head's: a few strong actions over a broad low floor.
fn logits() -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    (0..ROWS * JOINT_ACTIONS)
        .map(|i| {
            let floor: f32 = rng.random_range(-6.0..2.0);
            if i % 97 == 0 {
                floor + 6.0
            } else {
                floor
            }
        })
        .collect()
}

/// The implementation before issue 9: a full index vector and weight vector per row, a full
/// sort for top-k, and the log-probability in separate passes.
fn legacy_choose(logits: &[f32], mode: Sampling, rng: &mut ChaCha8Rng) -> usize {
    match mode {
        Sampling::Greedy => tisa_core::sampling::argmax(logits),
        Sampling::Sample { temperature, top_k } => {
            let t = temperature.max(1e-6) as f64;
            let mut order: Vec<usize> = (0..logits.len()).collect();
            let k = if top_k == 0 || top_k > logits.len() {
                logits.len()
            } else {
                top_k
            };
            if k < logits.len() {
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

fn bench(c: &mut Criterion) {
    let data = logits();
    let modes = [
        ("greedy", Sampling::Greedy),
        (
            "t1",
            Sampling::Sample {
                temperature: 1.0,
                top_k: 0,
            },
        ),
        (
            "t0.7",
            Sampling::Sample {
                temperature: 0.7,
                top_k: 0,
            },
        ),
        (
            "t1-top50",
            Sampling::Sample {
                temperature: 1.0,
                top_k: 50,
            },
        ),
    ];
    let mut g = c.benchmark_group("sampling/1024x8192");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .throughput(Throughput::Elements(ROWS as u64));
    for (name, mode) in modes {
        g.bench_with_input(BenchmarkId::new("sampler", name), &mode, |b, &mode| {
            let mut sampler = Sampler::new();
            let mut rng = sample_rng(0, 0);
            b.iter(|| {
                let mut lp = 0.0;
                for row in data.chunks_exact(JOINT_ACTIONS) {
                    let c = sampler.choose(row, mode, &mut rng);
                    lp += c.log_prob + c.index as f64;
                }
                black_box(lp)
            })
        });
        g.bench_with_input(BenchmarkId::new("legacy", name), &mode, |b, &mode| {
            let mut rng = sample_rng(0, 0);
            b.iter(|| {
                let mut lp = 0.0;
                for row in data.chunks_exact(JOINT_ACTIONS) {
                    let index = legacy_choose(row, mode, &mut rng);
                    lp += log_prob(row, index) + index as f64;
                }
                black_box(lp)
            })
        });
    }
    g.finish();
}

criterion_group!(sampling_benches, bench);
criterion_main!(sampling_benches);
