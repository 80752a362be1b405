//! An Argoverse 2 motion-forecasting scenario folder (`scenario_<id>.parquet`, 11 s of tracks at
//! 10 Hz in the city frame, and `log_map_archive_<id>.json`) → a [`Recording`].
//!
//! The recording vehicle is the track `AV`; its positions are taken as its rear axle, where the
//! sensor dataset puts the ego frame. Tracks carry a centre, a heading and an object type but no
//! box size: each type gets its typical size (`categories::forecasting_type`).

use crate::categories::forecasting_type;
use crate::error::{ImportError, Result};
use crate::folder;
use crate::recording::{EgoTrack, RawTrack, Recording};
use crate::series::{Grid, PoseSeries};
use crate::table::Table;
use crate::vector_map::VectorMap;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tisa_core::Pose2;

/// The track id of the recording vehicle.
pub const EGO_TRACK: &str = "AV";

#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub dir: PathBuf,
    pub id: String,
    pub tracks: PathBuf,
    pub map: PathBuf,
}

/// What the import of a scenario saw besides the recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScenarioCounts {
    pub rows: usize,
    pub tracks: usize,
    /// Object types this importer does not know, with their track counts (left out).
    pub unknown_types: BTreeMap<String, usize>,
}

impl Scenario {
    pub fn open(dir: &Path) -> Result<Scenario> {
        let tracks = folder::exactly_one(dir, "scenario_", ".parquet")?;
        let map = folder::exactly_one(dir, "log_map_archive_", ".json")?;
        let id = tracks
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.strip_prefix("scenario_"))
            .unwrap_or("scenario")
            .to_string();
        Ok(Scenario {
            dir: dir.to_path_buf(),
            id,
            tracks,
            map,
        })
    }

    pub fn read(&self) -> Result<(Recording, ScenarioCounts)> {
        let path = &self.tracks;
        let t = Table::read_parquet(path)?;
        if t.is_empty() {
            return Err(ImportError::format(path, "holds no track states"));
        }
        let ids = t.strings("track_id")?;
        let types = t.strings("object_type")?;
        let steps = t.i64s("timestep")?;
        let (xs, ys, hs) = (t.f64s("position_x")?, t.f64s("position_y")?, t.f64s("heading")?);
        let (start, end, count) = (
            t.f64s("start_timestamp")?,
            t.f64s("end_timestamp")?,
            t.i64s("num_timestamps")?,
        );
        let n = count[0];
        if n < 2 || end[0].partial_cmp(&start[0]) != Some(std::cmp::Ordering::Greater) {
            return Err(ImportError::format(
                path,
                format!("{n} timestamps from {} to {} ns", start[0], end[0]),
            ));
        }
        let dt_ns = ((end[0] - start[0]) / (n - 1) as f64).round() as i64;
        if (dt_ns - 100_000_000).abs() > 1_000_000 {
            return Err(ImportError::format(
                path,
                format!("timesteps are {} ms apart, the scenes need 100 ms", dt_ns as f64 * 1e-6),
            ));
        }
        let grid = Grid {
            start_ns: start[0].round() as i64,
            dt_ns,
            steps: n as usize,
        };
        let mut by_track: BTreeMap<&str, Vec<usize>> = BTreeMap::new();
        for (i, id) in ids.iter().enumerate() {
            if !(0..n).contains(&steps[i]) {
                return Err(ImportError::format(
                    path,
                    format!("row {i}: timestep {} outside 0..{n}", steps[i]),
                ));
            }
            by_track.entry(id.as_str()).or_default().push(i);
        }
        let ego_rows = by_track
            .get(EGO_TRACK)
            .ok_or_else(|| ImportError::format(path, format!("has no `{EGO_TRACK}` track (the recording vehicle)")))?;
        let first = ego_rows.iter().min_by_key(|&&i| steps[i]).copied().unwrap_or(0);
        let origin = [xs[first].round(), ys[first].round()];
        let series = |rows: &[usize]| {
            PoseSeries::new(
                rows.iter()
                    .map(|&i| {
                        (
                            grid.time(steps[i] as usize),
                            Pose2::new(xs[i] - origin[0], ys[i] - origin[1], hs[i]),
                        )
                    })
                    .collect(),
            )
            .map_err(|e| ImportError::format(path, e))
        };
        let ego = EgoTrack::on_grid(&series(ego_rows)?, &grid)
            .map_err(|k| ImportError::format(path, format!("the `{EGO_TRACK}` track has no state at timestep {k}")))?;
        let mut counts = ScenarioCounts {
            rows: t.len(),
            tracks: by_track.len(),
            ..Default::default()
        };
        let mut tracks = Vec::new();
        for (id, rows) in &by_track {
            if *id == EGO_TRACK {
                continue;
            }
            let kind = &types[rows[0]];
            let Some((class, size)) = forecasting_type(kind) else {
                *counts.unknown_types.entry(kind.clone()).or_default() += 1;
                continue;
            };
            tracks.push(RawTrack {
                class,
                size,
                series: series(rows)?,
            });
        }
        let map = VectorMap::read(&self.map)?.shifted(origin);
        Ok((Recording::assemble(&self.id, grid, origin, ego, &tracks, map), counts))
    }
}
