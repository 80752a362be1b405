use super::*;
use crate::checkpoint::load_model;
use crate::data::InMemory;
use crate::metrics::read_metrics;
use crate::synthetic;
use crate::test_scenes::weights;

fn tiny(steps: usize, checkpoint_every: usize, threads: usize) -> Preset {
    let mut p = Preset::builtin("tiny").unwrap();
    p.train.steps = steps;
    p.train.checkpoint_every = checkpoint_every;
    p.train.log_every = 1;
    p.train.batch_size = 8;
    p.train.threads = threads;
    p
}

fn source(p: &Preset, n: usize) -> Arc<dyn ExampleSource> {
    Arc::new(InMemory(synthetic::examples(&p.model, 11, n)))
}

#[test]
fn tiny_trains_and_its_loss_falls() {
    let dir = std::env::temp_dir().join(format!("tisa-train-falls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut p = tiny(60, 60, 2);
    p.train.lr = 3e-3;
    let watch = Arc::new(crate::watch::Recorded::default());
    let opts = TrainOptions {
        watch: crate::watch::Watcher(watch.clone()),
        ..TrainOptions::default()
    };
    let report = train(&dir, &p, "synthetic", source(&p, 64), &opts).unwrap();
    assert_eq!(report.steps_done, 60);
    // The watcher heard of the job and of its one checkpoint (every 60 steps), after which the
    // metrics it would draw curves from are on disk.
    assert_eq!(*watch.starts.lock().unwrap(), [(60, 0, crate::watch::Unit::Steps)]);
    assert_eq!(
        *watch.checkpoints.lock().unwrap(),
        [(dir.clone(), crate::watch::RunKind::Imitation)]
    );
    assert_eq!(*watch.finishes.lock().unwrap(), 1);
    let m = read_metrics(&dir.join(checkpoint::METRICS_FILE)).unwrap();
    assert_eq!(m.len(), 60);
    let first: f64 = m[..5].iter().map(|r| r.ce).sum::<f64>() / 5.0;
    let last: f64 = m[55..].iter().map(|r| r.ce).sum::<f64>() / 5.0;
    assert!(last < 0.6 * first, "action CE went from {first} to {last}");
    assert!(
        first > 7.0,
        "an untrained 8192-way head starts near ln 8192 = 9.0, got {first}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn killed_and_resumed_equals_uninterrupted() {
    let base = std::env::temp_dir().join(format!("tisa-train-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let p = tiny(12, 4, 2);
    let (a, b) = (base.join("a"), base.join("b"));
    train(&a, &p, "synthetic", source(&p, 20), &TrainOptions::default()).unwrap();
    // Killed after step 6: the last checkpoint is step 4, steps 5 and 6 are lost.
    let killed = train(
        &b,
        &p,
        "synthetic",
        source(&p, 20),
        &TrainOptions {
            stop_after: Some(6),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(killed.steps_done, 6);
    let resumed = train(&b, &p, "synthetic", source(&p, 20), &TrainOptions::default()).unwrap();
    assert_eq!(resumed.resumed_from, Some(4));
    assert_eq!(resumed.steps_done, 8);
    let (wa, wb) = (weights(&a), weights(&b));
    assert_eq!(wa.len(), wb.len());
    for ((na, va), (nb, vb)) in wa.iter().zip(&wb) {
        assert_eq!(na, nb);
        assert!(va == vb, "{na} differs after resume");
    }
    let steps: Vec<usize> = read_metrics(&b.join(checkpoint::METRICS_FILE))
        .unwrap()
        .iter()
        .map(|r| r.step)
        .collect();
    assert_eq!(steps, (1..=12).collect::<Vec<_>>(), "metrics hold each step once");
    // A different config is refused with what differs.
    let mut other = p.clone();
    other.model.d_model = 64;
    let err = train(&b, &other, "synthetic", source(&p, 20), &TrainOptions::default())
        .unwrap_err()
        .to_string();
    assert!(err.contains("d_model: 32 ≠ 64"), "{err}");
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn tiny_with_detection_trains_and_its_detection_loss_falls() {
    let dir = std::env::temp_dir().join(format!("tisa-train-detection-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut p = tiny(40, 40, 2);
    p.model.detection = true;
    p.model.detection_queries = 8;
    p.train.lr = 3e-3;
    p.train.det_weight = 1.0;
    let report = train(&dir, &p, "synthetic", source(&p, 64), &TrainOptions::default()).unwrap();
    assert_eq!(report.steps_done, 40);
    let m = read_metrics(&dir.join(checkpoint::METRICS_FILE)).unwrap();
    let det: Vec<f64> = m.iter().map(|r| r.det.expect("detection loss logged")).collect();
    let first: f64 = det[..5].iter().sum::<f64>() / 5.0;
    let last: f64 = det[35..].iter().sum::<f64>() / 5.0;
    assert!(last < 0.7 * first, "detection loss went from {first} to {last}");
    assert!(m.iter().all(|r| r.det_class.is_some() && r.det_box.is_some()));
    // The total counts it at its weight.
    let r = &m[39];
    let det = r.det.unwrap_or_default();
    assert!(
        (r.loss - (r.ce + p.train.seg_weight * r.seg + det)).abs() < 1e-3 * r.loss,
        "{r:?}"
    );
    // The checkpoint holds the head and loads back.
    let (config, model) = load_model(&dir).unwrap();
    assert!(config.detection && model.det_head.is_some());
    // `trainer eval` scores the head: every object of the examples is a ground-truth box and
    // every query a prediction.
    let data = source(&p, 64);
    let opts = crate::eval::EvalOptions {
        limit: Some(16),
        batch: 8,
        ..Default::default()
    };
    let r = crate::eval::evaluate_model(&model, "tiny-detection", 40, &*data, &opts).unwrap();
    let d = r
        .detection
        .as_ref()
        .expect("a model with the head gets detection figures");
    let objects: usize = (0..16).map(|i| data.example(i).unwrap().objects.len()).sum();
    assert!(objects > 0);
    assert_eq!((d.ground_truth, d.predictions), (objects, 16 * 8));
    assert!((0.0..=1.0).contains(&d.map), "{d:?}");
    assert!(r.table().contains("detection mAP"));
    let _ = std::fs::remove_dir_all(&dir);
}
