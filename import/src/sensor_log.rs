//! An Argoverse 2 sensor-dataset log folder → a [`Recording`].
//!
//! `city_SE3_egovehicle.feather` holds the ego (rear-axle frame) poses in the city frame;
//! `annotations.feather` (or `annotations_with_ego.feather`) every tracked object's 3-D box in
//! the ego frame of each 10 Hz sweep; `map/log_map_archive_*.json` the vector map;
//! `sensors/lidar/<timestamp>.feather` the LiDAR sweeps, where the log has them. Boxes go to the
//! city frame through the ego pose at their sweep's timestamp, in 3-D, then onto the ground.

use crate::categories::{sensor_category, Role};
use crate::error::{ImportError, Result};
use crate::folder;
use crate::recording::{EgoTrack, RawTrack, Recording};
use crate::rigid::Rigid3;
use crate::series::{Grid, PoseSeries};
use crate::table::Table;
use crate::vector_map::VectorMap;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use tisa_core::Pose2;

/// The annotation files a log may have (the second adds the ego's own box).
pub const ANNOTATION_FILES: [&str; 2] = ["annotations.feather", "annotations_with_ego.feather"];
pub const POSES_FILE: &str = "city_SE3_egovehicle.feather";
/// Ego poses farther than this from an annotation timestamp do not locate its boxes.
const POSE_LOOKUP_GAP_NS: i64 = 50_000_000;

/// The files of one log.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorLog {
    pub dir: PathBuf,
    pub id: String,
    pub annotations: PathBuf,
    pub poses: PathBuf,
    pub map: PathBuf,
    /// LiDAR sweeps: (timestamp ns, file), by time.
    pub sweeps: Vec<(i64, PathBuf)>,
}

/// What the import of a log saw besides the recording.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogCounts {
    pub annotation_rows: usize,
    pub frames: usize,
    pub tracks: usize,
    /// Categories this importer does not know, with their row counts (left out).
    pub unknown_categories: BTreeMap<String, usize>,
}

impl SensorLog {
    /// Locates the files; a missing one is an error naming the folder.
    pub fn open(dir: &Path) -> Result<SensorLog> {
        let annotations = folder::first_of(dir, &ANNOTATION_FILES)?;
        let poses = folder::first_of(dir, &[POSES_FILE])?;
        let map = folder::exactly_one(&dir.join("map"), "log_map_archive_", ".json")?;
        let lidar_dir = dir.join("sensors").join("lidar");
        let mut sweeps = Vec::new();
        if lidar_dir.is_dir() {
            for p in folder::matching(&lidar_dir, "", ".feather")? {
                let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
                let t = stem
                    .parse::<i64>()
                    .map_err(|_| ImportError::format(&p, "a LiDAR sweep's name must be its timestamp in ns"))?;
                sweeps.push((t, p));
            }
        }
        sweeps.sort();
        let id = dir.file_name().and_then(|n| n.to_str()).unwrap_or("log").to_string();
        Ok(SensorLog {
            dir: dir.to_path_buf(),
            id,
            annotations,
            poses,
            map,
            sweeps,
        })
    }

    /// Reads the log into a recording on the 0.1 s grid of its annotated sweeps.
    pub fn read(&self) -> Result<(Recording, LogCounts)> {
        let city_poses = read_city_poses(&self.poses)?;
        let table = Table::read_feather(&self.annotations)?;
        let rows = Annotations::of(&table)?;
        let path = &self.annotations;
        let (Some(&start), Some(&end)) = (rows.times.iter().min(), rows.times.iter().max()) else {
            return Err(ImportError::format(path, "holds no annotations"));
        };
        let grid = Grid::spanning(start, end, 100_000_000);
        let mut counts = LogCounts {
            annotation_rows: table.len(),
            ..Default::default()
        };
        let first_pose = pose_at(&city_poses, start).ok_or_else(|| {
            ImportError::format(&self.poses, format!("no ego pose near the first sweep at {start} ns"))
        })?;
        let origin = [first_pose.translation[0].round(), first_pose.translation[1].round()];
        let ground = |r: &Rigid3| {
            let p = r.ground_pose();
            Pose2::new(p.x - origin[0], p.y - origin[1], p.heading)
        };
        let tracks = self.boxes_by_track(&rows, &city_poses, &ground, &mut counts)?;

        let ego_series = PoseSeries::new(city_poses.iter().map(|(t, r)| (*t, ground(r))).collect())
            .map_err(|e| ImportError::format(&self.poses, e))?;
        let ego = EgoTrack::on_grid(&ego_series, &grid).map_err(|k| {
            ImportError::format(
                &self.poses,
                format!("no ego pose at {} ns (grid step {k})", grid.time(k)),
            )
        })?;
        let tracks = tracks
            .into_iter()
            .map(|raw| {
                Ok(RawTrack {
                    class: raw.class,
                    size: median_size(&raw.sizes),
                    series: PoseSeries::new(raw.samples).map_err(|e| ImportError::format(path, e))?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let map = VectorMap::read(&self.map)?.shifted(origin);
        Ok((Recording::assemble(&self.id, grid, origin, ego, &tracks, map), counts))
    }

    /// Every annotated box of a known road-user category by track, on the ground in the city
    /// frame (`ground`), the tracks in order of first appearance; counts the frames, the tracks
    /// and the rows of unknown categories (left out).
    fn boxes_by_track(
        &self,
        rows: &Annotations,
        city_poses: &[(i64, Rigid3)],
        ground: &dyn Fn(&Rigid3) -> Pose2,
        counts: &mut LogCounts,
    ) -> Result<Vec<TrackBoxes>> {
        let path = &self.annotations;
        let mut tracks: Vec<TrackBoxes> = Vec::new();
        let mut index: HashMap<&str, usize> = HashMap::new();
        let mut frames = std::collections::HashSet::new();
        let mut order: Vec<usize> = (0..rows.times.len()).collect();
        order.sort_by_key(|&i| (rows.times[i], i));
        for i in order {
            let time = rows.times[i];
            frames.insert(time);
            let category = &rows.categories[i];
            let class = match sensor_category(category) {
                Some(Role::Ego) => continue,
                Some(Role::Agent(c)) => c,
                None => {
                    *counts.unknown_categories.entry(category.clone()).or_default() += 1;
                    continue;
                }
            };
            let size = rows.size(i);
            if !size.iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(ImportError::format(
                    path,
                    format!("row {i}: box size {size:?} is not positive"),
                ));
            }
            let in_ego = rows
                .in_ego(i)
                .map_err(|e| ImportError::format(path, format!("row {i}: {e}")))?;
            let city_ego = pose_at(city_poses, time).ok_or_else(|| {
                ImportError::format(
                    &self.poses,
                    format!("no ego pose within 50 ms of the sweep at {time} ns"),
                )
            })?;
            let k = *index.entry(rows.uuids[i].as_str()).or_insert_with(|| {
                tracks.push(TrackBoxes {
                    class,
                    samples: Vec::new(),
                    sizes: Vec::new(),
                });
                tracks.len() - 1
            });
            tracks[k].samples.push((time, ground(&city_ego.compose(&in_ego))));
            tracks[k].sizes.push(size);
        }
        counts.frames = frames.len();
        counts.tracks = tracks.len();
        Ok(tracks)
    }
}

/// The columns of an annotation file the import reads: row i is one box, in the ego frame of
/// the sweep at `times[i]`.
struct Annotations {
    times: Vec<i64>,
    uuids: Vec<String>,
    categories: Vec<String>,
    /// Length, width, height (m).
    dims: [Vec<f64>; 3],
    /// Rotation (w, x, y, z) and translation (m) of the box in the ego frame.
    rotation: [Vec<f64>; 4],
    translation: [Vec<f64>; 3],
}

impl Annotations {
    fn of(table: &Table) -> Result<Annotations> {
        Ok(Annotations {
            times: table.i64s("timestamp_ns")?,
            uuids: table.strings("track_uuid")?,
            categories: table.strings("category")?,
            dims: [table.f64s("length_m")?, table.f64s("width_m")?, table.f64s("height_m")?],
            rotation: [
                table.f64s("qw")?,
                table.f64s("qx")?,
                table.f64s("qy")?,
                table.f64s("qz")?,
            ],
            translation: [table.f64s("tx_m")?, table.f64s("ty_m")?, table.f64s("tz_m")?],
        })
    }

    fn size(&self, i: usize) -> [f64; 3] {
        self.dims.each_ref().map(|d| d[i])
    }

    /// Row i's box pose in the ego frame (an error for a rotation that is no rotation).
    fn in_ego(&self, i: usize) -> std::result::Result<Rigid3, String> {
        let (q, t) = (&self.rotation, &self.translation);
        Rigid3::from_quaternion([q[0][i], q[1][i], q[2][i], q[3][i]], [t[0][i], t[1][i], t[2][i]])
    }
}

/// One track's boxes in time order: its class, ground poses and sizes.
struct TrackBoxes {
    class: tisa_scenes::AgentClass,
    samples: Vec<(i64, Pose2)>,
    sizes: Vec<[f64; 3]>,
}

/// Each dimension's median over the track's frames (annotators resize boxes now and then).
fn median_size(sizes: &[[f64; 3]]) -> [f64; 3] {
    [0, 1, 2].map(|d| {
        let mut v: Vec<f64> = sizes.iter().map(|s| s[d]).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(1.0)
    })
}

/// The ego poses of `city_SE3_egovehicle.feather`, by time.
pub fn read_city_poses(path: &Path) -> Result<Vec<(i64, Rigid3)>> {
    let t = Table::read_feather(path)?;
    let times = t.i64s("timestamp_ns")?;
    let q = [t.f64s("qw")?, t.f64s("qx")?, t.f64s("qy")?, t.f64s("qz")?];
    let tr = [t.f64s("tx_m")?, t.f64s("ty_m")?, t.f64s("tz_m")?];
    let mut poses = (0..t.len())
        .map(|i| {
            Rigid3::from_quaternion([q[0][i], q[1][i], q[2][i], q[3][i]], [tr[0][i], tr[1][i], tr[2][i]])
                .map(|r| (times[i], r))
                .map_err(|e| ImportError::format(path, format!("row {i}: {e}")))
        })
        .collect::<Result<Vec<_>>>()?;
    if poses.is_empty() {
        return Err(ImportError::format(path, "holds no poses"));
    }
    poses.sort_by_key(|p| p.0);
    Ok(poses)
}

/// The ego pose at `t`: the sample with that timestamp (every sweep has one in AV2), else
/// the blend of the samples around it when they are close.
fn pose_at(poses: &[(i64, Rigid3)], t: i64) -> Option<Rigid3> {
    let i = poses.partition_point(|p| p.0 < t);
    if let Some(p) = poses.get(i).filter(|p| p.0 == t) {
        return Some(p.1);
    }
    let (a, b) = (poses.get(i.checked_sub(1)?)?, poses.get(i)?);
    if b.0 - a.0 > 2 * POSE_LOOKUP_GAP_NS {
        return None;
    }
    Some(a.1.lerp(&b.1, (t - a.0) as f64 / (b.0 - a.0) as f64))
}
