//! `models/default` served in-process plans imported Argoverse 2 scenes — from the scene and
//! from the real LiDAR sweep — and the plans score (skipped, saying why, where the samples in
//! `../shared/data/av2` are absent).

use std::path::PathBuf;
use tisa_import::evaluate::{evaluate, Sampling};
use tisa_import::lidar_compare::{compare, plan_distance};
use tisa_import::served_model::{scene_request, ServedModel};
use tisa_import::{import_log, SceneOptions};
use tisa_runtime::RuntimeKind;

#[test]
fn the_default_model_plans_real_scenes_and_the_real_sweep() {
    let av2 = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/av2");
    if !av2.is_dir() {
        eprintln!("skipping: the Argoverse 2 samples are not at {}", av2.display());
        return;
    }
    let out = tempfile::tempdir().unwrap();
    let report = import_log(
        &av2.join("logs/adcf7d18-0510-35b0-a2fa-b4cea13a6d76"),
        out.path(),
        &SceneOptions::default(),
    )
    .unwrap();
    let ds = tisa_scenes::Dataset::open(out.path()).unwrap();
    let scenes: Vec<_> = (0..3).map(|i| ds.get(i).unwrap()).collect();
    let model = ServedModel::start(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default"),
        RuntimeKind::Tract,
    )
    .unwrap();

    let ev = evaluate(&scenes, Some(&model), Sampling { samples: 4, seed: 7 }, &|_| {}).unwrap();
    assert_eq!(ev.rows.len(), 5, "{:?}", ev.rows);
    assert!(ev.rows[4].contains("best of 4"));
    for s in &ev.scenes {
        assert_eq!(s.results.len(), 5);
        assert!(s.results.iter().all(|r| (0.0..=1.0).contains(&r.pdms)), "{s:?}");
    }
    let table = ev.table();
    assert_eq!(table.lines().count(), 7, "{table}");

    // The sweep as the `sensors` input, and the same scene rendered by the sensor model.
    let l = &report.lidar[0];
    let body: serde_json::Value = serde_json::from_slice(&std::fs::read(&l.request).unwrap()).unwrap();
    let scene = tisa_scenes::ShardReader::open(&l.shard).unwrap().get(0).unwrap();
    let cfg = tisa_server::inputs::scene::example_config(&model.app.model);
    let body = tisa_import::lidar_sweep::with_past_sweep(body, &scene, &cfg);
    let real = model.plan(&body).unwrap();
    assert_eq!((real.input.as_str(), real.plan.poses.len()), ("sensors", 8));
    let rendered = model.plan(&scene_request(&scene, 1, 0)).unwrap();
    assert_eq!(rendered.input, "scene");
    let (mean, last) = plan_distance(&real.plan.poses, &rendered.plan.poses);
    assert!(mean.is_finite() && last >= 0.0);
    let points = tisa_import::lidar_sweep::read_sweep(&l.request.with_file_name("missing")).err();
    assert!(points.is_some(), "a missing sweep is an error");
    let real_points = tisa_import::lidar_sweep::read_sweep(
        &av2.join("logs/adcf7d18-0510-35b0-a2fa-b4cea13a6d76/sensors/lidar/315973157959879000.feather"),
    )
    .unwrap()
    .points;
    let (cmp, _, _) = compare(&real_points, &tisa_scenes::lidar::render(&scene, &cfg.lidar), &cfg.bev);
    assert_eq!(cmp.real_points, 100_660);
    assert!(cmp.real_in_raster > 0 && cmp.synthetic_in_raster > 0);
    assert!(cmp.channels.iter().all(|c| (0.0..=1.0).contains(&c.iou)));
}
