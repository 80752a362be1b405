//! The decoder work of a plan with the KV cache against recomputing with `decoder_full`, the
//! whole plan (encoder + T steps + sampling + kinematics), in tract and ORT, and the server's
//! preparation of the largest `scene` request its limits allow.
//! `TISA_BENCH_MODEL=DIR cargo bench --workspace --bench plan`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use std::time::Duration;
use tisa_bench::inputs::largest_scene_request;
use tisa_bench::latency::{cached_decode, encode_batch, plan, recomputed_decode, samples_spec};
use tisa_runtime::{InputShapes, ModelFiles, Planner};
use tisa_server::config::ServerConfig;
use tisa_server::http::request::parse;
use tisa_server::inputs::scene::render_scene;
use tisa_server::limits::RequestLimits;

fn benches(c: &mut Criterion) {
    // A bench without its model fails rather than measuring nothing.
    let model = tisa_bench::load_model().unwrap_or_else(|e| panic!("{e}"));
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
    scene_at_the_limits(c, &model);
}

/// Parsing and checking the largest `scene` body the limits allow, then rendering its scene
/// into the model's inputs: the work a request does before the model runs. It must take under a
/// quarter of the default request deadline, or the bench fails.
fn scene_at_the_limits(c: &mut Criterion, model: &ModelFiles) {
    let limits = RequestLimits::default();
    let body = serde_json::to_vec(&largest_scene_request(&limits)).expect("a JSON body");
    let shapes = InputShapes::of(&model.manifest.config);
    let prepare = || {
        let request = parse(&body, &shapes, &limits).unwrap_or_else(|e| panic!("the largest scene is refused: {e:?}"));
        let scene = request.scoring_scene().expect("a scene request carries its scene");
        render_scene(scene, model)
    };
    let deadline = ServerConfig::default().request_timeout;
    let t = std::time::Instant::now();
    prepare();
    let took = t.elapsed();
    assert!(
        took < deadline / 4,
        "the largest scene ({} bytes) took {took:?} to parse and render, over a quarter of the {deadline:?} deadline",
        body.len()
    );
    let mut g = c.benchmark_group("scene_at_the_limits");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(5));
    g.bench_function("parse_and_render", |b| b.iter(&prepare));
    g.finish();
}

criterion_group!(plan_benches, benches);
criterion_main!(plan_benches);
