//! Per-step latency of `step.onnx` in tract and ORT, and of burn's own cached step (the trainer's
//! model at the preset's initial weights), at batch 1, 16, 128 and past lengths 0…7, and the
//! encoder. `TISA_BENCH_MODEL=DIR cargo bench -p tisa-bench --bench step`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::time::Duration;
use tisa_bench::burn_step::BurnStep;
use tisa_bench::latency::{encode_batch, encoder, one_step};

fn benches(c: &mut Criterion) {
    let model = match tisa_bench::load_model() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            return;
        }
    };
    let (input, _) = tisa_bench::inputs::encoder_input(&model, 0);
    let steps = model.manifest.horizon.steps;
    for rt in tisa_bench::runtimes(&model) {
        let name = rt.kind().name();
        let mut g = c.benchmark_group(format!("encoder/{name}"));
        g.sample_size(20)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(3));
        g.bench_function("batch1", |b| {
            b.iter_custom(|iters| (0..iters).map(|_| encoder(&*rt, &input).expect("encoder runs")).sum())
        });
        g.finish();
        let mut g = c.benchmark_group(format!("step/{name}"));
        g.sample_size(20)
            .warm_up_time(Duration::from_millis(300))
            .measurement_time(Duration::from_secs(2));
        for batch in [1usize, 16, 128] {
            let encoded = encode_batch(&*rt, &input, batch).expect("encoder runs");
            for past in 0..steps {
                g.bench_with_input(
                    BenchmarkId::new(format!("batch{batch}"), format!("past{past}")),
                    &past,
                    |b, &past| {
                        b.iter_custom(|iters| {
                            (0..iters)
                                .map(|_| one_step(&*rt, &encoded, past).expect("step runs"))
                                .sum()
                        })
                    },
                );
            }
        }
        g.finish();
    }
    let burn = match BurnStep::new(&model.manifest.config, &input) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("burn: {e}");
            return;
        }
    };
    let mut g = c.benchmark_group("step/burn");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for batch in [1usize, 16, 128] {
        let encoded = burn.encoding(batch);
        for past in 0..steps {
            g.bench_with_input(
                BenchmarkId::new(format!("batch{batch}"), format!("past{past}")),
                &past,
                |b, &past| {
                    b.iter_custom(|iters| {
                        (0..iters)
                            .map(|_| burn.one_step(&encoded, past).expect("burn step runs"))
                            .sum()
                    })
                },
            );
        }
    }
    g.finish();
}

criterion_group!(step, benches);
criterion_main!(step);
