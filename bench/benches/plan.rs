//! The decoder work of a plan with the KV cache against recomputing with `decoder_full`, and the
//! whole plan (encoder + T steps + sampling + kinematics), in tract and ORT.
//! `TISA_BENCH_MODEL=DIR cargo bench -p tisa-bench --bench plan`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::time::Duration;
use tisa_bench::latency::{cached_decode, encode_batch, plan, recomputed_decode, samples_spec};
use tisa_runtime::Planner;

fn benches(c: &mut Criterion) {
    let model = match tisa_bench::load_model() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            return;
        }
    };
    let (input, status) = tisa_bench::inputs::encoder_input(&model, 0);
    let steps = model.manifest.horizon.steps;
    let planner = Planner::of(&model.manifest);
    for rt in tisa_bench::runtimes(&model) {
        let name = rt.name();
        let mut g = c.benchmark_group(format!("decode/{name}"));
        g.sample_size(15)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_secs(3));
        for batch in [1usize, 16] {
            let encoded = encode_batch(&*rt, &input, batch).expect("encoder runs");
            g.bench_with_input(BenchmarkId::new("cache", format!("batch{batch}")), &batch, |b, _| {
                b.iter_custom(|iters| {
                    (0..iters)
                        .map(|_| cached_decode(&*rt, &encoded, steps).expect("steps run"))
                        .sum()
                })
            });
            g.bench_with_input(
                BenchmarkId::new("recompute", format!("batch{batch}")),
                &batch,
                |b, _| {
                    b.iter_custom(|iters| {
                        (0..iters)
                            .map(|_| recomputed_decode(&*rt, &encoded, steps).expect("decoder_full runs"))
                            .sum()
                    })
                },
            );
        }
        g.finish();
        let mut g = c.benchmark_group(format!("plan/{name}"));
        g.sample_size(15)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_secs(3));
        for samples in [1usize, 16, 128] {
            let spec = samples_spec(samples, status.speed());
            g.bench_with_input(BenchmarkId::new("samples", samples), &samples, |b, _| {
                b.iter_custom(|iters| {
                    (0..iters)
                        .map(|_| plan(&*rt, &planner, &input, &spec).expect("plan runs"))
                        .sum()
                })
            });
        }
        g.finish();
    }
}

criterion_group!(plan_benches, benches);
criterion_main!(plan_benches);
