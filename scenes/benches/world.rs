//! Sensor rendering time per scene and PDM scoring rate (plans per second on one core).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use tisa_core::kinematics::{rollout, Action, EgoState};
use tisa_core::Trajectory;
use tisa_scenes::{example, lidar, ExampleConfig, PdmScorer};

fn scenes() -> Vec<tisa_scenes::Scene> {
    (0..16).map(|i| tisa_scenes::generate(1000 + i)).collect()
}

fn sensors(c: &mut Criterion) {
    let scenes = scenes();
    let cfg = ExampleConfig::default();
    let mut i = 0;
    c.bench_function("lidar render + BEV (one scene)", |b| {
        b.iter(|| {
            i = (i + 1) % scenes.len();
            example::lidar_bev(&scenes[i], &cfg)
        })
    });
    c.bench_function("lidar sweep only", |b| {
        b.iter(|| {
            i = (i + 1) % scenes.len();
            lidar::render(&scenes[i], &cfg.lidar)
        })
    });
    c.bench_function("build_example (LiDAR BEV, labels, seg target)", |b| {
        b.iter(|| {
            i = (i + 1) % scenes.len();
            tisa_scenes::build_example(&scenes[i], &cfg)
        })
    });
    let cam = ExampleConfig {
        camera: Some(Default::default()),
        ..Default::default()
    };
    let mut g = c.benchmark_group("camera");
    g.sample_size(10);
    g.bench_function("camera 1024x256 (three views)", |b| {
        b.iter(|| {
            i = (i + 1) % scenes.len();
            tisa_scenes::camera::render(&scenes[i], cam.camera.as_ref().expect("camera config"))
        })
    });
    g.bench_function("all sensors: LiDAR + BEV + camera 1024x256", |b| {
        b.iter(|| {
            i = (i + 1) % scenes.len();
            let bev = example::lidar_bev(&scenes[i], &cam);
            let img = tisa_scenes::camera::render(&scenes[i], cam.camera.as_ref().expect("camera config"));
            (bev, img)
        })
    });
    g.finish();
    c.bench_function("generate one scene", |b| {
        let mut seed = 0;
        b.iter(|| {
            seed += 1;
            tisa_scenes::generate(seed)
        })
    });
}

/// 128 candidates per scene, as DPO samples: random kinematic rollouts around the ego speed.
fn candidates(scene: &tisa_scenes::Scene) -> Vec<Trajectory> {
    let v0 = scene.ego.velocity[0].max(0.0);
    (0..128)
        .map(|k| {
            let a = -3.0 + 6.0 * ((k * 37 % 128) as f64 / 127.0);
            let w = -0.3 + 0.6 * ((k * 11 % 128) as f64 / 127.0);
            let init = EgoState::initial(v0);
            let acts = vec![Action { accel: a, yaw_rate: w }; 8];
            Trajectory::from_states(&init, &rollout(&init, &acts, 0.5), 0.5, acts)
        })
        .collect()
}

fn scoring(c: &mut Criterion) {
    let scorer = PdmScorer::default();
    let prepared: Vec<_> = scenes()
        .iter()
        .map(|s| (scorer.prepare(s).expect("valid scene"), candidates(s)))
        .collect();
    let mut g = c.benchmark_group("pdm score");
    g.throughput(Throughput::Elements(128));
    let mut i = 0;
    g.bench_function("128 candidates of one prepared scene", |b| {
        b.iter(|| {
            i = (i + 1) % prepared.len();
            let (s, cands) = &prepared[i];
            s.score_batch(cands)
        })
    });
    g.finish();
    let scenes = scenes();
    let mut g = c.benchmark_group("pdm prepare");
    g.sample_size(20);
    g.bench_function("prepare a scene (incl. PDM-Closed)", |b| {
        b.iter_batched(
            || scenes[i % scenes.len()].clone(),
            |s| scorer.prepare(&s),
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

criterion_group!(benches, sensors, scoring);
criterion_main!(benches);
