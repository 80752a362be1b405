//! Label inference throughput: trajectories per second on one core, T = 8.
//! Goal (issue 2): ≥ 20,000 trajectories/s.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use tisa_core::kinematics::{rollout, Action, EgoState};
use tisa_core::labels::{infer_labels, LabelConfig};
use tisa_core::{ActionBins, Pose2};

/// A fixed set of realistic GT futures: smooth speed and curvature profiles, off the action
/// grid (continuous actions plus a little position noise), as the expert driver produces.
fn trajectories(n: usize) -> Vec<(f64, Vec<Pose2>)> {
    (0..n)
        .map(|i| {
            let f = i as f64 / n as f64;
            let v0 = 2.0 + 18.0 * f;
            let accel = -2.0 + 3.5 * ((i * 7919) % 97) as f64 / 97.0;
            let yaw = -0.4 + 0.8 * ((i * 104729) % 89) as f64 / 89.0;
            let actions: Vec<Action> = (0..8)
                .map(|k| Action {
                    accel: accel * (1.0 - 0.05 * k as f64),
                    yaw_rate: yaw * (0.6 + 0.05 * k as f64),
                })
                .collect();
            let states = rollout(&EgoState::initial(v0), &actions, 0.5);
            let noise = |k: usize| 0.03 * (((i + 3 * k) * 2654435761usize % 1000) as f64 / 1000.0 - 0.5);
            let poses = states
                .iter()
                .enumerate()
                .map(|(k, s)| Pose2::new(s.x + noise(k), s.y - noise(k + 1), s.heading))
                .collect();
            (v0, poses)
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let bins = ActionBins::default();
    let cfg = LabelConfig::default();
    let set = trajectories(1000);
    let mut group = c.benchmark_group("label_inference");
    group.throughput(Throughput::Elements(set.len() as u64));
    group.bench_with_input(BenchmarkId::new("T8_off_grid", set.len()), &set, |b, set| {
        b.iter(|| {
            for (v0, gt) in set {
                black_box(infer_labels(black_box(gt), *v0, &bins, &cfg));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
