//! Importing one source — a sensor log or a forecasting scenario — into a folder: its scenes in
//! one shard (`<id>.tshard`, split `test`), a report of which times became scenes and why the
//! others did not (`<id>.import.json`), and for each recorded LiDAR sweep the scene at the
//! sweep's time and a ready `sensors` request (`lidar/`).

use crate::error::{ImportError, Result};
use crate::lidar_sweep::{read_sweep, sensors_request};
use crate::recording::{Recording, SceneOptions};
use crate::scenario::Scenario;
use crate::sensor_log::SensorLog;
use serde::Serialize;
use std::path::{Path, PathBuf};
use tisa_scenes::shard::{ShardWriter, Split, EXTENSION};
use tisa_scenes::Scene;

/// A scene written.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SceneEntry {
    pub index: usize,
    /// Seconds since the recording's first step.
    pub time_s: f64,
    pub timestamp_ns: i64,
    pub command: String,
    /// The ego's speed (m/s) and acceleration [ax, ay] in its frame at t (m/s²).
    pub speed: f64,
    pub acceleration: [f64; 2],
    pub route: Vec<u32>,
    pub agents: usize,
}

/// A candidate time that made no scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Dropped {
    pub time_s: f64,
    pub reason: String,
}

/// A LiDAR sweep with its scene.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LidarEntry {
    pub timestamp_ns: i64,
    pub time_s: f64,
    pub points: usize,
    /// The ground's height in the sweep's ego frame (m), which the points' z are measured from.
    pub ground_height: f32,
    /// The shard holding the scene at the sweep's time (history as far as recorded).
    pub shard: PathBuf,
    /// The `POST /v1/plan` body with the sweep as the `sensors` input.
    pub request: PathBuf,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImportReport {
    pub source: String,
    /// `sensor_log` or `forecasting_scenario`.
    pub kind: String,
    /// City-frame position of the scenes' world origin.
    pub origin: [f64; 2],
    pub steps: usize,
    pub duration_s: f64,
    pub shard: Option<PathBuf>,
    pub scenes: Vec<SceneEntry>,
    pub dropped: Vec<Dropped>,
    pub lidar: Vec<LidarEntry>,
    /// What was read but left out (unknown categories, …).
    pub notes: Vec<String>,
}

/// The shard seed of a source: the first 24 bits of its id (AV2 ids are UUIDs), so that the
/// shards of several logs make one dataset folder without two claiming the same scenes.
pub fn source_seed(id: &str) -> u64 {
    let hex: String = id.chars().filter(|c| c.is_ascii_hexdigit()).take(6).collect();
    u64::from_str_radix(&hex, 16).unwrap_or(0)
}

fn write_shard(path: &Path, seed: u64, scenes: &[&Scene]) -> Result<PathBuf> {
    let mut w = ShardWriter::create(path, Split::Test, seed, 0)?;
    for s in scenes {
        w.push(s)?;
    }
    Ok(w.finish()?)
}

/// Seconds since the recording's first step, to the millisecond.
fn time_s(rec: &Recording, k: usize) -> f64 {
    ((rec.time(k) - rec.grid.start_ns) as f64 * 1e-6).round() / 1000.0
}

/// Cuts the recording's scenes and writes them, with the report, into `out`.
fn write_recording(
    rec: &Recording,
    kind: &str,
    out: &Path,
    opts: &SceneOptions,
    notes: Vec<String>,
) -> Result<ImportReport> {
    std::fs::create_dir_all(out).map_err(|e| ImportError::io(out, e))?;
    let mut scenes = Vec::new();
    let mut entries = Vec::new();
    let mut dropped = Vec::new();
    for (k, cut) in rec.scenes(opts) {
        match cut {
            Ok(scene) => {
                entries.push(SceneEntry {
                    index: scenes.len(),
                    time_s: time_s(rec, k),
                    timestamp_ns: rec.time(k),
                    command: scene.ego.command.name().to_string(),
                    speed: scene.ego.velocity[0].hypot(scene.ego.velocity[1]),
                    acceleration: scene.ego.acceleration,
                    route: scene.route.clone(),
                    agents: scene.agents.len(),
                });
                scenes.push(scene);
            }
            Err(reason) => dropped.push(Dropped {
                time_s: time_s(rec, k),
                reason,
            }),
        }
    }
    let seed = source_seed(&rec.source);
    let shard = if scenes.is_empty() {
        None
    } else {
        let refs: Vec<&Scene> = scenes.iter().collect();
        Some(write_shard(
            &out.join(format!("{}.{EXTENSION}", rec.source)),
            seed,
            &refs,
        )?)
    };
    Ok(ImportReport {
        source: rec.source.clone(),
        kind: kind.to_string(),
        origin: rec.origin,
        steps: rec.grid.steps,
        duration_s: time_s(rec, rec.grid.steps.saturating_sub(1)),
        shard,
        scenes: entries,
        dropped,
        lidar: Vec::new(),
        notes,
    })
}

fn save_report(report: &ImportReport, out: &Path) -> Result<()> {
    let path = out.join(format!("{}.import.json", report.source));
    let text = serde_json::to_string_pretty(report).map_err(|e| ImportError::format(&path, e.to_string()))?;
    std::fs::write(&path, text + "\n").map_err(|e| ImportError::io(&path, e))
}

/// Imports a sensor-dataset log folder into `out`.
pub fn import_log(dir: &Path, out: &Path, opts: &SceneOptions) -> Result<ImportReport> {
    let log = SensorLog::open(dir)?;
    let (rec, counts) = log.read()?;
    let mut notes = vec![format!(
        "{} annotation rows, {} sweeps annotated, {} tracks",
        counts.annotation_rows, counts.frames, counts.tracks
    )];
    notes.extend(
        counts
            .unknown_categories
            .iter()
            .map(|(c, n)| format!("unknown category {c}: {n} rows left out")),
    );
    let mut report = write_recording(&rec, "sensor_log", out, opts, notes)?;
    let lidar_dir = out.join("lidar");
    for (t, path) in &log.sweeps {
        let Some(k) = rec.step_at(*t) else {
            report.notes.push(format!(
                "LiDAR sweep {} lies outside the annotated span",
                path.display()
            ));
            continue;
        };
        // The sweep's own moment, with as much history as the log has before it.
        let sweep_opts = SceneOptions {
            min_history: 0,
            ..opts.clone()
        };
        let scene = match rec.scene_at(k, &sweep_opts) {
            Ok(s) => s,
            Err(reason) => {
                report
                    .notes
                    .push(format!("LiDAR sweep {}: no scene ({reason})", path.display()));
                continue;
            }
        };
        let sweep = read_sweep(path)?;
        std::fs::create_dir_all(&lidar_dir).map_err(|e| ImportError::io(&lidar_dir, e))?;
        let name = format!("{}-{t}", rec.source);
        let shard = write_shard(
            &lidar_dir.join(format!("{name}.{EXTENSION}")),
            source_seed(&rec.source),
            &[&scene],
        )?;
        let request_path = lidar_dir.join(format!("{name}.sensors.json"));
        let body = sensors_request(&sweep.points, &tisa_scenes::example::status(&scene));
        std::fs::write(&request_path, body.to_string()).map_err(|e| ImportError::io(&request_path, e))?;
        report.lidar.push(LidarEntry {
            timestamp_ns: *t,
            time_s: time_s(&rec, k),
            points: sweep.points.len(),
            ground_height: sweep.ground_height,
            shard,
            request: request_path,
        });
    }
    save_report(&report, out)?;
    Ok(report)
}

/// Imports a motion-forecasting scenario folder into `out`.
pub fn import_scenario(dir: &Path, out: &Path, opts: &SceneOptions) -> Result<ImportReport> {
    let scenario = Scenario::open(dir)?;
    let (rec, counts) = scenario.read()?;
    let mut notes = vec![format!("{} track states, {} tracks", counts.rows, counts.tracks)];
    notes.extend(
        counts
            .unknown_types
            .iter()
            .map(|(c, n)| format!("unknown object type {c}: {n} tracks left out")),
    );
    let report = write_recording(&rec, "forecasting_scenario", out, opts, notes)?;
    save_report(&report, out)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_come_from_the_id_and_fit_the_shard_seed() {
        assert_eq!(source_seed("3b3570b4-7b0b-3268-a571-b0889dbf40b6"), 0x3b3570);
        assert_eq!(source_seed("adcf7d18-0510"), 0xadcf7d);
        assert!(source_seed("ffffffffff") <= tisa_scenes::shard::MAX_SEED);
        assert_eq!(source_seed("zz-top"), 0);
    }
}
