//! Per-step latency of `step.onnx` in tract and ORT, and of burn's own cached step (the trainer's
//! model at the preset's initial weights), at batch 1, 16, 128 and past lengths 0…7, and the
//! encoder. `TISA_BENCH_MODEL=DIR cargo bench --workspace --bench step`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::time::Duration;
use tisa_bench::latency::{encode_batch, encoder, one_step};
use tisa_trainer::infer::BurnRuntime;

fn benches(c: &mut Criterion) {
    // A bench without its model fails rather than measuring nothing.
    let model = tisa_bench::load_model().unwrap_or_else(|e| panic!("{e}"));
    let (input, _) = tisa_bench::inputs::encoder_input(&model, 0);
    let steps = model.manifest.horizon.steps;
    for rt in tisa_bench::runtimes(&model) {
        let name = rt.name();
        let mut g = c.benchmark_group(format!("encoder/{name}"));
        g.sample_size(20)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(3));
        g.bench_function("batch1", |b| {
            b.iter_custom(|iters| (0..iters).map(|_| encoder(&*rt, &input).expect("encoder runs")).sum())
        });
        g.finish();
        step_group(
            c,
            &format!("step/{name}"),
            steps,
            |batch| encode_batch(&*rt, &input, batch).expect("encoder runs"),
            |encoded, past| one_step(&*rt, encoded, past).expect("step runs"),
        );
    }
    let burn_model = match tisa_bench::burn_model(&model.manifest.config) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            return;
        }
    };
    let burn = BurnRuntime::new(&burn_model);
    step_group(
        c,
        "step/burn",
        steps,
        |batch| encode_batch(&burn, &input, batch).expect("burn encodes"),
        |encoded, past| one_step(&burn, encoded, past).expect("burn step runs"),
    );
}

/// One step's latency at batch 1, 16, 128 and every past length, for one way of running it.
fn step_group<E>(
    c: &mut Criterion,
    group: &str,
    steps: usize,
    encode: impl Fn(usize) -> E,
    step: impl Fn(&E, usize) -> Duration,
) {
    let mut g = c.benchmark_group(group);
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(2));
    for batch in [1usize, 16, 128] {
        let encoded = encode(batch);
        for past in 0..steps {
            g.bench_with_input(
                BenchmarkId::new(format!("batch{batch}"), format!("past{past}")),
                &past,
                |b, &past| b.iter_custom(|iters| (0..iters).map(|_| step(&encoded, past)).sum()),
            );
        }
    }
    g.finish();
}

criterion_group!(step, benches);
criterion_main!(step);
