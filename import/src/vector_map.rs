//! The Argoverse 2 vector map (`log_map_archive_*.json`: lane segments with their left and right
//! boundaries, drivable-area polygons, pedestrian crossings as edge pairs) → the scenes' map.
//!
//! Lanes: the centreline is the midpoint of the two boundaries resampled to equal arc length
//! (one point per metre of the longer boundary), the width the mean distance between them.
//! Bike lanes are left out (the scenes' lanes are where the ego may drive); their painted edges
//! stay, as the neighbouring vehicle lane's line. Junction areas (NAVSIM's intersection layer)
//! do not exist in AV2: each is the convex hull of a cluster of touching `is_intersection` lane
//! segments.

use crate::error::{ImportError, Result};
use serde::Deserialize;
use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use tisa_scenes::geometry::{dist, P2};
use tisa_scenes::{Lane, LineType, Map};

/// The scenes' default speed limit: AV2 maps carry none.
pub const DEFAULT_SPEED_LIMIT: f64 = 13.9;
/// Centreline spacing, metres.
const CENTERLINE_SPACING: f64 = 1.0;

#[derive(Deserialize)]
struct PointJson {
    x: f64,
    y: f64,
}

#[derive(Deserialize)]
struct LaneJson {
    id: i64,
    is_intersection: bool,
    lane_type: String,
    left_lane_boundary: Vec<PointJson>,
    right_lane_boundary: Vec<PointJson>,
    left_lane_mark_type: String,
    right_lane_mark_type: String,
    successors: Vec<i64>,
    #[serde(default)]
    left_neighbor_id: Option<i64>,
    #[serde(default)]
    right_neighbor_id: Option<i64>,
}

#[derive(Deserialize)]
struct AreaJson {
    area_boundary: Vec<PointJson>,
}

#[derive(Deserialize)]
struct CrossingJson {
    edge1: Vec<PointJson>,
    edge2: Vec<PointJson>,
}

#[derive(Deserialize)]
struct MapJson {
    lane_segments: BTreeMap<String, LaneJson>,
    drivable_areas: BTreeMap<String, AreaJson>,
    #[serde(default)]
    pedestrian_crossings: BTreeMap<String, CrossingJson>,
}

/// One vehicle or bus lane segment, boundaries kept for the route matching.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneSegment {
    pub lane: Lane,
    /// Left boundary then the right one reversed: the lane's area.
    pub polygon: Vec<P2>,
    pub left_neighbor: Option<u32>,
    pub right_neighbor: Option<u32>,
}

/// A log's map in one planar frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct VectorMap {
    /// Sorted by id.
    pub lanes: Vec<LaneSegment>,
    pub drivable: Vec<Vec<P2>>,
    pub crosswalks: Vec<Vec<P2>>,
    pub intersections: Vec<Vec<P2>>,
}

/// AV2's painted mark types → the scenes' three line kinds. A mark with any solid stroke
/// (DASH_SOLID, SOLID_DASH, double solid) reads as solid: crossing it is not allowed from at
/// least one side.
pub fn line_type(mark: &str) -> Option<LineType> {
    Some(match mark {
        "NONE" | "UNKNOWN" => LineType::None,
        "DASHED_WHITE" | "DASHED_YELLOW" | "DOUBLE_DASH_WHITE" | "DOUBLE_DASH_YELLOW" => LineType::Dashed,
        "SOLID_WHITE"
        | "SOLID_YELLOW"
        | "SOLID_BLUE"
        | "DOUBLE_SOLID_WHITE"
        | "DOUBLE_SOLID_YELLOW"
        | "DASH_SOLID_WHITE"
        | "DASH_SOLID_YELLOW"
        | "SOLID_DASH_WHITE"
        | "SOLID_DASH_YELLOW" => LineType::Solid,
        _ => return None,
    })
}

/// `n` points at equal arc length along `pts` (a single point repeats).
pub fn resample(pts: &[P2], n: usize) -> Vec<P2> {
    let mut cum = vec![0.0];
    for w in pts.windows(2) {
        cum.push(cum[cum.len() - 1] + dist(w[0], w[1]));
    }
    let total = cum[cum.len() - 1];
    (0..n)
        .map(|k| {
            let s = if n > 1 { total * k as f64 / (n - 1) as f64 } else { 0.0 };
            let i = cum.partition_point(|&c| c <= s).clamp(1, pts.len().max(2) - 1);
            if pts.len() < 2 || cum[i] - cum[i - 1] <= 0.0 {
                return pts[i.min(pts.len() - 1)];
            }
            let u = ((s - cum[i - 1]) / (cum[i] - cum[i - 1])).clamp(0.0, 1.0);
            let (a, b) = (pts[i - 1], pts[i]);
            [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
        })
        .collect()
}

fn length(pts: &[P2]) -> f64 {
    pts.windows(2).map(|w| dist(w[0], w[1])).sum()
}

/// Andrew's monotone chain: the convex hull, counter-clockwise.
pub fn convex_hull(points: &[P2]) -> Vec<P2> {
    let mut p: Vec<P2> = points.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: P2, a: P2, b: P2| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<P2> = Vec::with_capacity(2 * p.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &P2>> = if pass == 0 {
            Box::new(p.iter())
        } else {
            Box::new(p.iter().rev())
        };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

fn bbox(pts: &[P2]) -> (P2, P2) {
    pts.iter()
        .fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
        })
}

fn boxes_meet(a: &(P2, P2), b: &(P2, P2), margin: f64) -> bool {
    a.0[0] - margin <= b.1[0] && b.0[0] - margin <= a.1[0] && a.0[1] - margin <= b.1[1] && b.0[1] - margin <= a.1[1]
}

/// Junction areas: convex hulls of the clusters of junction lanes whose bounding boxes touch.
fn junction_areas(lanes: &[LaneSegment]) -> Vec<Vec<P2>> {
    let junction: Vec<&LaneSegment> = lanes.iter().filter(|l| l.lane.in_junction).collect();
    let boxes: Vec<(P2, P2)> = junction.iter().map(|l| bbox(&l.polygon)).collect();
    let mut cluster: Vec<usize> = (0..junction.len()).collect();
    fn root(c: &mut [usize], mut i: usize) -> usize {
        while c[i] != i {
            c[i] = c[c[i]];
            i = c[i];
        }
        i
    }
    for i in 0..junction.len() {
        for j in i + 1..junction.len() {
            if boxes_meet(&boxes[i], &boxes[j], 0.5) {
                let (a, b) = (root(&mut cluster, i), root(&mut cluster, j));
                cluster[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: BTreeMap<usize, Vec<P2>> = BTreeMap::new();
    for (i, l) in junction.iter().enumerate() {
        let r = root(&mut cluster, i);
        groups.entry(r).or_default().extend_from_slice(&l.polygon);
    }
    groups
        .values()
        .map(|pts| convex_hull(pts))
        .filter(|h| h.len() >= 3)
        .collect()
}

fn lane_id(path: &Path, id: i64) -> Result<u32> {
    u32::try_from(id).map_err(|_| {
        ImportError::format(
            path,
            format!("lane segment id {id} does not fit the scenes' u32 lane ids"),
        )
    })
}

fn points(v: &[PointJson]) -> Vec<P2> {
    v.iter().map(|p| [p.x, p.y]).collect()
}

fn finite(pts: &[P2]) -> bool {
    pts.iter().flatten().all(|v| v.is_finite())
}

/// A vehicle or bus lane as its boundaries give it, before its links are resolved.
struct DrawnLane<'a> {
    json: &'a LaneJson,
    centerline: Vec<P2>,
    width: f64,
    polygon: Vec<P2>,
    left_line: LineType,
    right_line: LineType,
}

/// The lane segment `key` of the map file `path`: its centre line (midway between the
/// boundaries, resampled about every [`CENTERLINE_SPACING`] m), mean width and polygon, or
/// `None` for a bike lane.
fn drawn_lane<'a>(path: &Path, key: &str, l: &'a LaneJson) -> Result<Option<DrawnLane<'a>>> {
    let bad = |why: &str| ImportError::format(path, format!("lane_segments.{key}: {why}"));
    if l.lane_type == "BIKE" {
        return Ok(None);
    }
    if !matches!(l.lane_type.as_str(), "VEHICLE" | "BUS") {
        return Err(bad(&format!("unknown lane_type {:?}", l.lane_type)));
    }
    let (left, right) = (points(&l.left_lane_boundary), points(&l.right_lane_boundary));
    if left.is_empty() || right.is_empty() || !finite(&left) || !finite(&right) {
        return Err(bad("a boundary is empty or not finite"));
    }
    let kind = |m: &str| line_type(m).ok_or_else(|| bad(&format!("unknown lane mark type {m:?}")));
    let (left_line, right_line) = (kind(&l.left_lane_mark_type)?, kind(&l.right_lane_mark_type)?);
    let n = ((length(&left).max(length(&right)) / CENTERLINE_SPACING).ceil() as usize + 1).clamp(2, 400);
    let (l_even, r_even) = (resample(&left, n), resample(&right, n));
    let centerline: Vec<P2> = l_even
        .iter()
        .zip(&r_even)
        .map(|(a, b)| [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])])
        .collect();
    let width = l_even.iter().zip(&r_even).map(|(a, b)| dist(*a, *b)).sum::<f64>() / n as f64;
    if length(&centerline) < 1e-3 || width <= 0.0 {
        return Err(bad("boundaries enclose no lane (zero length or width)"));
    }
    let mut polygon = left;
    polygon.extend(right.iter().rev());
    Ok(Some(DrawnLane {
        json: l,
        centerline,
        width,
        polygon,
        left_line,
        right_line,
    }))
}

/// The lanes with their successors and neighbours, those outside the map (or bike lanes)
/// dropped, in id order; two lanes of one id are refused.
fn linked(path: &Path, drawn: Vec<DrawnLane<'_>>) -> Result<Vec<LaneSegment>> {
    let ids: HashSet<i64> = drawn.iter().map(|d| d.json.id).collect();
    let known = |id: &Option<i64>| -> Result<Option<u32>> {
        match id {
            Some(i) if ids.contains(i) => lane_id(path, *i).map(Some),
            _ => Ok(None),
        }
    };
    let mut lanes = Vec::with_capacity(drawn.len());
    for d in drawn {
        let l = d.json;
        let successors = l
            .successors
            .iter()
            .filter(|s| ids.contains(s))
            .map(|s| lane_id(path, *s))
            .collect::<Result<Vec<_>>>()?;
        lanes.push(LaneSegment {
            lane: Lane {
                id: lane_id(path, l.id)?,
                centerline: d.centerline,
                width: d.width,
                successors,
                speed_limit: DEFAULT_SPEED_LIMIT,
                left_line: d.left_line,
                right_line: d.right_line,
                in_junction: l.is_intersection,
            },
            polygon: d.polygon,
            left_neighbor: known(&l.left_neighbor_id)?,
            right_neighbor: known(&l.right_neighbor_id)?,
        });
    }
    lanes.sort_by_key(|l| l.lane.id);
    if let Some(w) = lanes.windows(2).find(|w| w[0].lane.id == w[1].lane.id) {
        return Err(ImportError::format(
            path,
            format!("two lane segments have the id {}", w[0].lane.id),
        ));
    }
    Ok(lanes)
}

/// The drivable-area polygons, each of at least 3 finite points.
fn drivable_areas(path: &Path, json: &MapJson) -> Result<Vec<Vec<P2>>> {
    let mut drivable = Vec::new();
    for (key, a) in &json.drivable_areas {
        let p = points(&a.area_boundary);
        if p.len() < 3 || !finite(&p) {
            return Err(ImportError::format(
                path,
                format!("drivable_areas.{key}: a polygon needs at least 3 finite points"),
            ));
        }
        drivable.push(p);
    }
    Ok(drivable)
}

/// The pedestrian crossings as polygons, from their two edges of 2 finite points each.
fn crosswalks(path: &Path, json: &MapJson) -> Result<Vec<Vec<P2>>> {
    let mut crosswalks = Vec::new();
    for (key, c) in &json.pedestrian_crossings {
        let (e1, e2) = (points(&c.edge1), points(&c.edge2));
        if e1.len() != 2 || e2.len() != 2 || !finite(&e1) || !finite(&e2) {
            return Err(ImportError::format(
                path,
                format!("pedestrian_crossings.{key}: each edge needs 2 finite points"),
            ));
        }
        // Both edges run the same way: one forward and the other back close the polygon.
        crosswalks.push(vec![e1[0], e1[1], e2[1], e2[0]]);
    }
    Ok(crosswalks)
}

impl VectorMap {
    /// Reads a map file (city frame).
    pub fn read(path: &Path) -> Result<VectorMap> {
        let bytes = std::fs::read(path).map_err(|e| ImportError::io(path, e))?;
        let json: MapJson = serde_json::from_slice(&bytes)
            .map_err(|e| ImportError::format(path, format!("not an Argoverse 2 map: {e}")))?;
        let mut drawn = Vec::new();
        for (key, l) in &json.lane_segments {
            drawn.extend(drawn_lane(path, key, l)?);
        }
        let lanes = linked(path, drawn)?;
        let intersections = junction_areas(&lanes);
        Ok(VectorMap {
            lanes,
            drivable: drivable_areas(path, &json)?,
            crosswalks: crosswalks(path, &json)?,
            intersections,
        })
    }

    /// The same map with every point moved by `-origin`.
    pub fn shifted(mut self, origin: P2) -> VectorMap {
        let mv = |pts: &mut Vec<P2>| pts.iter_mut().for_each(|p| *p = [p[0] - origin[0], p[1] - origin[1]]);
        for l in &mut self.lanes {
            mv(&mut l.lane.centerline);
            mv(&mut l.polygon);
        }
        self.drivable
            .iter_mut()
            .chain(&mut self.crosswalks)
            .chain(&mut self.intersections)
            .for_each(mv);
        self
    }

    pub fn lane(&self, id: u32) -> Option<&LaneSegment> {
        self.lanes
            .binary_search_by_key(&id, |l| l.lane.id)
            .ok()
            .map(|i| &self.lanes[i])
    }

    /// The scene's map: what lies within `radius` of `centre` (a polygon whose bounding box
    /// reaches that far is kept whole), plus the lanes of `keep`; successors point only at kept lanes.
    pub fn scene_map(&self, centre: P2, radius: f64, keep: &[u32]) -> Map {
        let near_box = |pts: &[P2]| boxes_meet(&bbox(pts), &(centre, centre), radius);
        let lanes: Vec<&LaneSegment> = self
            .lanes
            .iter()
            .filter(|l| keep.contains(&l.lane.id) || l.lane.centerline.iter().any(|p| dist(*p, centre) <= radius))
            .collect();
        let ids: HashSet<u32> = lanes.iter().map(|l| l.lane.id).collect();
        let polys = |v: &[Vec<P2>]| v.iter().filter(|p| near_box(p)).cloned().collect::<Vec<_>>();
        Map {
            lanes: lanes
                .iter()
                .map(|l| {
                    let mut lane = l.lane.clone();
                    lane.successors.retain(|s| ids.contains(s));
                    lane
                })
                .collect(),
            drivable: polys(&self.drivable),
            crosswalks: polys(&self.crosswalks),
            intersections: polys(&self.intersections),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAP: &str = r#"{
      "lane_segments": {
        "7": {"id": 7, "is_intersection": false, "lane_type": "VEHICLE",
              "left_lane_boundary": [{"x": 0, "y": 2, "z": 0}, {"x": 20, "y": 2, "z": 0}],
              "right_lane_boundary": [{"x": 0, "y": -1.5, "z": 0}, {"x": 10, "y": -1.5, "z": 0}, {"x": 20, "y": -1.5, "z": 0}],
              "left_lane_mark_type": "DOUBLE_SOLID_YELLOW", "right_lane_mark_type": "DASHED_WHITE",
              "successors": [8, 99], "predecessors": [], "left_neighbor_id": null, "right_neighbor_id": 9},
        "8": {"id": 8, "is_intersection": true, "lane_type": "BUS",
              "left_lane_boundary": [{"x": 20, "y": 2, "z": 0}, {"x": 30, "y": 2, "z": 0}],
              "right_lane_boundary": [{"x": 20, "y": -1.5, "z": 0}, {"x": 30, "y": -1.5, "z": 0}],
              "left_lane_mark_type": "NONE", "right_lane_mark_type": "NONE",
              "successors": [], "predecessors": [7], "left_neighbor_id": null, "right_neighbor_id": null},
        "9": {"id": 9, "is_intersection": false, "lane_type": "BIKE",
              "left_lane_boundary": [{"x": 0, "y": -1.5, "z": 0}, {"x": 20, "y": -1.5, "z": 0}],
              "right_lane_boundary": [{"x": 0, "y": -3, "z": 0}, {"x": 20, "y": -3, "z": 0}],
              "left_lane_mark_type": "SOLID_WHITE", "right_lane_mark_type": "NONE",
              "successors": [], "predecessors": [], "left_neighbor_id": 7, "right_neighbor_id": null}
      },
      "drivable_areas": {"1": {"area_boundary": [{"x": -1, "y": -4, "z": 0}, {"x": 31, "y": -4, "z": 0}, {"x": 31, "y": 3, "z": 0}], "id": 1}},
      "pedestrian_crossings": {"3": {"edge1": [{"x": 25, "y": -3, "z": 0}, {"x": 25, "y": 3, "z": 0}],
                                     "edge2": [{"x": 28, "y": -3, "z": 0}, {"x": 28, "y": 3, "z": 0}], "id": 3}}
    }"#;

    fn read(text: &str) -> Result<VectorMap> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log_map_archive_x.json");
        std::fs::write(&path, text).unwrap();
        VectorMap::read(&path)
    }

    #[test]
    fn lanes_crossings_and_junctions_from_the_json() {
        let m = read(MAP).unwrap();
        assert_eq!(m.lanes.len(), 2, "the bike lane is left out");
        let l = &m.lane(7).unwrap().lane;
        assert_eq!(l.centerline.len(), 21);
        assert_eq!(l.centerline[10], [10.0, 0.25]);
        assert!((l.width - 3.5).abs() < 1e-12);
        assert_eq!(l.successors, vec![8], "unknown successor 99 dropped");
        assert_eq!((l.left_line, l.right_line), (LineType::Solid, LineType::Dashed));
        assert_eq!(m.lane(7).unwrap().right_neighbor, None, "the bike lane is no neighbour");
        assert!(m.lane(8).unwrap().lane.in_junction);
        assert_eq!(
            m.crosswalks[0],
            vec![[25.0, -3.0], [25.0, 3.0], [28.0, 3.0], [28.0, -3.0]]
        );
        assert_eq!(m.intersections.len(), 1);
        assert_eq!(m.intersections[0].len(), 4, "the hull of one rectangular junction lane");
        let shifted = m.clone().shifted([10.0, 0.0]);
        assert_eq!(shifted.lane(7).unwrap().lane.centerline[10], [0.0, 0.25]);
        // A scene far away keeps only what it must.
        let scene_map = m.scene_map([500.0, 0.0], 50.0, &[8]);
        assert_eq!(scene_map.lanes.len(), 1);
        assert!(scene_map.drivable.is_empty());
    }

    #[test]
    fn bad_maps_name_the_entry() {
        let e = read(&MAP.replace("DASHED_WHITE", "ZIGZAG")).unwrap_err().to_string();
        assert!(e.contains("lane_segments.7") && e.contains("ZIGZAG"), "{e}");
        let e = read(&MAP.replace(r#""id": 8,"#, r#""id": 8000000000,"#))
            .unwrap_err()
            .to_string();
        assert!(e.contains("8000000000") && e.contains("u32"), "{e}");
        let e = read(&MAP.replace(r#""id": 8,"#, r#""id": 7,"#))
            .unwrap_err()
            .to_string();
        assert!(e.contains("two lane segments have the id 7"), "{e}");
        let e = read(&MAP[..MAP.len() / 2]).unwrap_err().to_string();
        assert!(
            e.contains("log_map_archive_x.json") && e.contains("not an Argoverse 2 map"),
            "{e}"
        );
    }

    #[test]
    fn hull_and_resampling() {
        let h = convex_hull(&[[0.0, 0.0], [2.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 2.0], [1.0, 0.5]]);
        assert_eq!(h, vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]);
        assert_eq!(
            resample(&[[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]], 4),
            vec![[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]]
        );
        assert_eq!(resample(&[[5.0, 5.0]], 3), vec![[5.0, 5.0]; 3]);
    }
}
