//! End to end on the Argoverse 2 samples in `../shared/data/av2` (CI has them; the test is
//! skipped, saying why, only where the folder is absent): both sensor logs and the forecasting
//! scenario import, every scene validates and reads back from its shard, the recorded drives are
//! collision-free and on the drivable area by the PDM scorer (the human scores at least 0.90 PDMS
//! on the scenario; why the logs score less is in docs/real-data.md), the LiDAR sweep reads
//! whole, and damaged or missing files are errors that name the file.

use std::path::{Path, PathBuf};
use tisa_import::{import_log, import_scenario, SceneOptions};
use tisa_scenes::baselines;
use tisa_scenes::{Dataset, PdmScorer, PdmSummary, Scene};

const MIAMI: &str = "logs/3b3570b4-7b0b-3268-a571-b0889dbf40b6";
const PITTSBURGH: &str = "logs/adcf7d18-0510-35b0-a2fa-b4cea13a6d76";
const SCENARIO: &str = "forecasting/0a1e6f0a-1817-4a98-b02e-db8c9327d151";

fn av2() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/av2");
    if !dir.is_dir() {
        eprintln!("skipping: the Argoverse 2 samples are not at {}", dir.display());
        return None;
    }
    Some(dir)
}

fn read_back(dir: &Path) -> Vec<Scene> {
    Dataset::open(dir)
        .unwrap()
        .iter()
        .collect::<Result<Vec<_>, _>>()
        .unwrap()
}

fn human_score(scenes: &[Scene]) -> PdmSummary {
    let scorer = PdmScorer::default();
    let results: Vec<_> = scenes
        .iter()
        .map(|s| {
            let plan = baselines::expert(s, scorer.config.horizon).unwrap();
            scorer.score(s, &plan).unwrap()
        })
        .collect();
    PdmSummary::of(&results)
}

#[test]
fn both_logs_import_into_valid_scenes_that_the_human_drives_well() {
    let Some(av2) = av2() else { return };
    let out = tempfile::tempdir().unwrap();
    let mut all = Vec::new();
    for log in [MIAMI, PITTSBURGH] {
        let report = import_log(&av2.join(log), out.path(), &SceneOptions::default()).unwrap();
        // 15.5 s at 10 Hz: t = 1.5 s (the history) … 10.5 s (5 s of future left), every 0.5 s.
        assert_eq!(report.scenes.len(), 19, "{log}: {:?}", report.dropped);
        assert_eq!(report.scenes[0].time_s, 1.5);
        assert!(report
            .dropped
            .iter()
            .all(|d| d.reason.contains("future") || d.reason.contains("history")));
        assert!(out.path().join(format!("{}.import.json", report.source)).is_file());
    }
    let scenes = read_back(out.path());
    assert_eq!(scenes.len(), 38);
    for s in &scenes {
        s.validate().unwrap();
        assert_eq!(s.ego.history.len(), 15);
        assert_eq!(s.ego.future.len(), 50);
        assert!(!s.route.is_empty(), "scene {}: the ego drives on mapped lanes", s.id);
        assert!(!s.agents.is_empty() && !s.map.lanes.is_empty() && !s.map.drivable.is_empty());
        assert!(s.ego.velocity[0].is_finite() && s.ego.pose.x.abs() < 1000.0 && s.ego.pose.y.abs() < 1000.0);
        all.push(s.clone());
    }
    // Both logs' scene ids (timestamps) are distinct.
    let mut ids: Vec<u64> = all.iter().map(|s| s.id).collect();
    ids.dedup();
    assert_eq!(ids.len(), 38);
    // What the importer's geometry decides: the recorded drive never meets a recorded box and
    // stays on the mapped drivable area. (Its TTC, comfort and progress are the driver's: both
    // logs wait at a junction and pull away at up to 3 m/s², docs/real-data.md.)
    let human = human_score(&all);
    assert_eq!(
        human.nc, 1.0,
        "the recorded drive collides with a recorded box: {human:?}"
    );
    assert_eq!(
        human.dac, 1.0,
        "the recorded drive leaves the mapped drivable area: {human:?}"
    );
    assert!(human.pdms >= 0.80, "the human log scores {human:?}");
}

#[test]
fn the_forecasting_scenario_imports() {
    let Some(av2) = av2() else { return };
    let out = tempfile::tempdir().unwrap();
    let report = import_scenario(&av2.join(SCENARIO), out.path(), &SceneOptions::default()).unwrap();
    // 11 s at 10 Hz: t = 1.5 … 5.5 s.
    assert_eq!(report.scenes.len(), 9, "{:?}", report.dropped);
    let scenes = read_back(out.path());
    for s in &scenes {
        s.validate().unwrap();
        assert_eq!(s.ego.future.len(), 50);
        assert!(s.agents.iter().any(|a| a.class == tisa_scenes::AgentClass::Pedestrian));
    }
    let human = human_score(&scenes);
    assert!(human.pdms >= 0.90 && human.nc == 1.0 && human.dac == 1.0, "{human:?}");
    // 4 s of future is enough for the PDM score: more scenes.
    let short = tempfile::tempdir().unwrap();
    let opts = SceneOptions {
        min_future: 40,
        ..Default::default()
    };
    assert_eq!(
        import_scenario(&av2.join(SCENARIO), short.path(), &opts)
            .unwrap()
            .scenes
            .len(),
        11
    );
}

#[test]
fn the_pittsburgh_sweep_becomes_a_sensors_request_with_every_point() {
    let Some(av2) = av2() else { return };
    let out = tempfile::tempdir().unwrap();
    let report = import_log(&av2.join(PITTSBURGH), out.path(), &SceneOptions::default()).unwrap();
    assert_eq!(report.lidar.len(), 1);
    let l = &report.lidar[0];
    assert_eq!((l.timestamp_ns, l.points), (315973157959879000, 100_660));
    let sweep = av2.join(PITTSBURGH).join("sensors/lidar/315973157959879000.feather");
    let read = tisa_import::lidar_sweep::read_sweep(&sweep).unwrap();
    let points = &read.points;
    assert_eq!(points.len(), 100_660);
    // The ego frame is the rear axle, a wheel radius above the road.
    assert!((-0.45..-0.25).contains(&read.ground_height), "{}", read.ground_height);
    assert_eq!(l.ground_height, read.ground_height);
    // Heights are above the road: the near ring's median is the ground.
    let near: Vec<f32> = points
        .iter()
        .filter(|p| p.x.hypot(p.y) < 6.0 && p.x.hypot(p.y) > 2.5)
        .map(|p| p.z)
        .collect();
    let mut sorted = near.clone();
    sorted.sort_by(f32::total_cmp);
    assert_eq!(sorted[sorted.len() / 2], 0.0);
    assert!(points.iter().all(|p| (0.0..=1.0).contains(&p.intensity)));
    let body: serde_json::Value = serde_json::from_slice(&std::fs::read(&l.request).unwrap()).unwrap();
    assert_eq!(body["sensors"]["lidar"]["shape"], serde_json::json!([100_660, 4]));
    // The sweep's scene is the log's first moment: no history, 5 s of future.
    let scene = tisa_scenes::ShardReader::open(&l.shard).unwrap().get(0).unwrap();
    assert_eq!((scene.ego.history.len(), scene.ego.future.len()), (0, 50));
    assert_eq!(scene.id, 315973157959879000);
    assert_eq!(body["ego"]["command"], scene.ego.command.name());
    // The Miami log has no sweep.
    let miami = import_log(
        &av2.join(MIAMI),
        tempfile::tempdir().unwrap().path(),
        &SceneOptions::default(),
    )
    .unwrap();
    assert!(miami.lidar.is_empty());
}

/// A copy of `src` (files only, recursively) under `dst`, writable.
fn copy_tree(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).unwrap();
    for e in std::fs::read_dir(src).unwrap() {
        let p = e.unwrap().path();
        let to = dst.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_tree(&p, &to);
        } else {
            std::fs::copy(&p, &to).unwrap();
            let mut perm = std::fs::metadata(&to).unwrap().permissions();
            #[allow(clippy::permissions_set_readonly_false)]
            perm.set_readonly(false);
            std::fs::set_permissions(&to, perm).unwrap();
        }
    }
}

fn flip(path: &Path, at_from_end: usize) {
    let mut b = std::fs::read(path).unwrap();
    let at = b.len() - at_from_end;
    b[at] ^= 0x5a;
    std::fs::write(path, b).unwrap();
}

fn log_error(dir: &Path) -> String {
    let out = tempfile::tempdir().unwrap();
    import_log(dir, out.path(), &SceneOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn damaged_and_missing_files_are_errors_that_name_the_file() {
    let Some(av2) = av2() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let fresh = |name: &str| {
        let d = tmp.path().join(name);
        copy_tree(&av2.join(PITTSBURGH), &d);
        d
    };
    // A byte flipped in each Arrow file's footer, a key renamed in the map JSON, the Parquet
    // file's closing magic flipped.
    for (file, from_end) in [
        ("annotations.feather", 40),
        ("city_SE3_egovehicle.feather", 40),
        ("sensors/lidar/315973157959879000.feather", 40),
    ] {
        let dir = fresh(&format!("flip-{}", file.replace('/', "-")));
        let path = dir.join(file);
        flip(&path, from_end);
        let e = log_error(&dir);
        assert!(e.contains(&path.display().to_string()), "{file}: {e}");
    }
    let dir = fresh("flip-map");
    let map = tisa_import::folder::exactly_one(&dir.join("map"), "log_map_archive_", ".json").unwrap();
    let text = std::fs::read_to_string(&map).unwrap();
    std::fs::write(&map, text.replacen("\"lane_segments\"", "\"lane_segmentz\"", 1)).unwrap();
    let e = log_error(&dir);
    assert!(
        e.contains(&map.display().to_string()) && e.contains("lane_segments"),
        "{e}"
    );
    // Truncated: half a file.
    let dir = fresh("truncated");
    let path = dir.join("annotations.feather");
    let b = std::fs::read(&path).unwrap();
    std::fs::write(&path, &b[..b.len() / 2]).unwrap();
    let e = log_error(&dir);
    assert!(e.contains(&path.display().to_string()), "{e}");
    // Missing: the poses, the map, the whole folder.
    let dir = fresh("no-poses");
    std::fs::remove_file(dir.join("city_SE3_egovehicle.feather")).unwrap();
    let e = log_error(&dir);
    assert!(
        e.contains("city_SE3_egovehicle.feather") && e.contains(&dir.display().to_string()),
        "{e}"
    );
    let dir = fresh("no-map");
    std::fs::remove_dir_all(dir.join("map")).unwrap();
    assert!(log_error(&dir).contains("map"));
    assert!(log_error(&tmp.path().join("nowhere")).contains("nowhere"));
    // The scenario's Parquet file, flipped and missing.
    let dir = tmp.path().join("scenario");
    copy_tree(&av2.join(SCENARIO), &dir);
    let parquet = tisa_import::folder::exactly_one(&dir, "scenario_", ".parquet").unwrap();
    flip(&parquet, 2);
    let out = tempfile::tempdir().unwrap();
    let e = import_scenario(&dir, out.path(), &SceneOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains(&parquet.display().to_string()), "{e}");
    std::fs::remove_file(&parquet).unwrap();
    let e = import_scenario(&dir, out.path(), &SceneOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("scenario_*.parquet"), "{e}");
}
