//! The ego's route through the lane graph from its recorded future, and its driving command.
//!
//! Each future pose is matched to the lanes whose area holds the ego's box centre and whose
//! direction is within 45° of its heading; a Viterbi pass then picks one lane per pose,
//! preferring to stay, then to follow successors (lanes skipped between two matches are filled
//! in), then a lane change to a neighbour. The route is the lanes in that order, extended along
//! the straightest successors until it reaches 60 m past the last recorded pose, so that
//! PDM-Closed and the progress metric have road ahead.

use crate::vector_map::VectorMap;
use std::collections::{HashMap, VecDeque};
use tisa_core::se2::wrap_angle;
use tisa_core::{Command, Pose2, VehicleParams};
use tisa_scenes::geometry::{point_in_polygon, Path, P2};

/// The heading change over the recorded future beyond which the command is a turn.
pub const TURN_THRESHOLD_DEG: f64 = 25.0;
/// How far a lane's direction may be from the ego's heading for the ego to drive in it.
const ALIGNMENT_DEG: f64 = 45.0;
/// Successor hops searched between two matched lanes.
const MAX_HOPS: usize = 3;
/// Road the route keeps ahead of the last recorded pose.
const ROUTE_LOOKAHEAD: f64 = 60.0;

/// The NAVSIM-style driving command from the recorded future: left or right when the heading
/// turns by more than [`TURN_THRESHOLD_DEG`] between t and the last future pose, else straight.
pub fn command(at_t: &Pose2, future: &[Pose2]) -> Command {
    let Some(end) = future.last() else {
        return Command::Unknown;
    };
    let turn = wrap_angle(end.heading - at_t.heading).to_degrees();
    if turn > TURN_THRESHOLD_DEG {
        Command::Left
    } else if turn < -TURN_THRESHOLD_DEG {
        Command::Right
    } else {
        Command::Straight
    }
}

struct Candidate {
    lane: u32,
    cost: f64,
}

/// Lanes that hold the ego's centre and run its way, with their emission cost (lateral offset
/// in lane widths plus misalignment in radians).
fn candidates(map: &VectorMap, paths: &HashMap<u32, Path>, centre: &Pose2) -> Vec<Candidate> {
    let p = [centre.x, centre.y];
    map.lanes
        .iter()
        .filter(|l| point_in_polygon(p, &l.polygon))
        .filter_map(|l| {
            let path = paths.get(&l.lane.id)?;
            let (s, lat) = path.project(p);
            let misalign = wrap_angle(path.pose_at(s).heading - centre.heading).abs();
            (misalign < ALIGNMENT_DEG.to_radians()).then(|| Candidate {
                lane: l.lane.id,
                cost: lat.abs() / l.lane.width + misalign,
            })
        })
        .collect()
}

/// The successor lanes strictly between `from` and `to` (empty when `to` follows `from`
/// directly), if `to` is within [`MAX_HOPS`] successors.
fn successor_path(map: &VectorMap, from: u32, to: u32) -> Option<Vec<u32>> {
    let mut queue = VecDeque::from([(from, Vec::new())]);
    while let Some((at, via)) = queue.pop_front() {
        if via.len() >= MAX_HOPS {
            continue;
        }
        for &s in &map.lane(at)?.lane.successors {
            if s == to {
                return Some(via);
            }
            let mut next = via.clone();
            next.push(s);
            queue.push_back((s, next));
        }
    }
    None
}

fn is_neighbour(map: &VectorMap, a: u32, b: u32) -> bool {
    map.lane(a)
        .is_some_and(|l| l.left_neighbor == Some(b) || l.right_neighbor == Some(b))
}

/// The cost of driving from lane `a` at one pose to lane `b` at the next.
fn transition(map: &VectorMap, a: u32, b: u32) -> f64 {
    if a == b {
        0.0
    } else if let Some(via) = successor_path(map, a, b) {
        0.1 * (via.len() + 1) as f64
    } else if is_neighbour(map, a, b) {
        3.0
    } else {
        10.0
    }
}

/// The route of an ego driving `poses` (rear axle, world frame, t first).
pub fn route(map: &VectorMap, vehicle: &VehicleParams, poses: &[Pose2]) -> Vec<u32> {
    let paths: HashMap<u32, Path> = map
        .lanes
        .iter()
        .map(|l| (l.lane.id, Path::new(&l.lane.centerline)))
        .collect();
    let steps: Vec<Vec<Candidate>> = poses
        .iter()
        .map(|p| candidates(map, &paths, &vehicle.center(p)))
        .filter(|c| !c.is_empty())
        .collect();
    if steps.is_empty() {
        return Vec::new();
    }
    // Viterbi: best[i][j] = least cost of a lane sequence ending in candidate j at step i.
    let mut best: Vec<Vec<(f64, usize)>> = vec![steps[0].iter().map(|c| (c.cost, 0)).collect()];
    for i in 1..steps.len() {
        let row = steps[i]
            .iter()
            .map(|c| {
                steps[i - 1]
                    .iter()
                    .enumerate()
                    .map(|(j, prev)| (best[i - 1][j].0 + transition(map, prev.lane, c.lane) + c.cost, j))
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .unwrap_or((f64::INFINITY, 0))
            })
            .collect();
        best.push(row);
    }
    let last = best.len() - 1;
    let mut j = (0..best[last].len())
        .min_by(|&a, &b| best[last][a].0.total_cmp(&best[last][b].0))
        .unwrap_or(0);
    let mut chosen = vec![0u32; steps.len()];
    for i in (0..steps.len()).rev() {
        chosen[i] = steps[i][j].lane;
        j = best[i][j].1;
    }
    let mut lanes: Vec<u32> = Vec::new();
    for lane in chosen {
        match lanes.last() {
            Some(&prev) if prev == lane => {}
            Some(&prev) => {
                if let Some(via) = successor_path(map, prev, lane) {
                    lanes.extend(via);
                }
                lanes.push(lane);
            }
            None => lanes.push(lane),
        }
    }
    lanes.dedup();
    if let Some(end) = poses.last() {
        extend(map, &paths, &mut lanes, [end.x, end.y]);
    }
    lanes
}

/// Appends the straightest successors until the route runs [`ROUTE_LOOKAHEAD`] past `end`.
fn extend(map: &VectorMap, paths: &HashMap<u32, Path>, lanes: &mut Vec<u32>, end: P2) {
    let Some(&last) = lanes.last() else { return };
    let Some(path) = paths.get(&last) else { return };
    let mut ahead = path.length() - path.project(end).0;
    let mut at = last;
    while ahead < ROUTE_LOOKAHEAD {
        let (Some(lane), Some(here)) = (map.lane(at), paths.get(&at)) else {
            break;
        };
        let heading = here.pose_at(here.length()).heading;
        let next = lane
            .lane
            .successors
            .iter()
            .filter(|s| !lanes.contains(s))
            .filter_map(|s| paths.get(s).map(|p| (*s, p)))
            .min_by(|a, b| {
                let turn = |p: &Path| wrap_angle(p.pose_at(p.length()).heading - heading).abs();
                turn(a.1).total_cmp(&turn(b.1))
            });
        let Some((id, p)) = next else { break };
        lanes.push(id);
        ahead += p.length();
        at = id;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vector_map::LaneSegment;
    use tisa_scenes::{Lane, LineType};

    /// A straight lane of `len` metres along +x at y, from x0.
    fn lane(id: u32, x0: f64, y: f64, len: f64, successors: Vec<u32>) -> LaneSegment {
        LaneSegment {
            lane: Lane {
                id,
                centerline: vec![[x0, y], [x0 + len, y]],
                width: 3.5,
                successors,
                speed_limit: 13.9,
                left_line: LineType::Dashed,
                right_line: LineType::Solid,
                in_junction: false,
            },
            polygon: vec![
                [x0, y + 1.75],
                [x0 + len, y + 1.75],
                [x0 + len, y - 1.75],
                [x0, y - 1.75],
            ],
            left_neighbor: None,
            right_neighbor: None,
        }
    }

    /// Two parallel lanes of three segments: 1 → 2 → 3 at y = 0, 11 → 12 → 13 at y = 3.5.
    fn road() -> VectorMap {
        let mut lanes = vec![
            lane(1, 0.0, 0.0, 30.0, vec![2]),
            lane(2, 30.0, 0.0, 5.0, vec![3]),
            lane(3, 35.0, 0.0, 100.0, vec![]),
            lane(11, 0.0, 3.5, 30.0, vec![12]),
            lane(12, 30.0, 3.5, 5.0, vec![13]),
            lane(13, 35.0, 3.5, 100.0, vec![]),
        ];
        for (a, b) in [(0, 3), (1, 4), (2, 5)] {
            lanes[a].left_neighbor = Some(lanes[b].lane.id);
            lanes[b].right_neighbor = Some(lanes[a].lane.id);
        }
        VectorMap {
            lanes,
            ..Default::default()
        }
    }

    fn drive(from: f64, to: f64, y: impl Fn(f64) -> f64) -> Vec<Pose2> {
        (0..=50)
            .map(|k| {
                let x = from + (to - from) * k as f64 / 50.0;
                Pose2::new(x, y(x), 0.0)
            })
            .collect()
    }

    #[test]
    fn straight_driving_follows_successors_and_extends() {
        let v = VehicleParams::default();
        let r = route(&road(), &v, &drive(5.0, 40.0, |_| 0.0));
        assert_eq!(r, vec![1, 2, 3]);
        // The short middle lane is filled in even when no pose is matched inside it.
        let sparse: Vec<Pose2> = [5.0, 25.0, 40.0].iter().map(|&x| Pose2::new(x, 0.0, 0.0)).collect();
        assert_eq!(route(&road(), &v, &sparse), vec![1, 2, 3]);
        // Ending in lane 1, the route runs on through 2 and 3.
        assert_eq!(route(&road(), &v, &drive(0.0, 10.0, |_| 0.0)), vec![1, 2, 3]);
    }

    #[test]
    fn a_lane_change_steps_to_the_neighbour_and_no_lane_is_no_route() {
        let v = VehicleParams::default();
        let r = route(&road(), &v, &drive(0.0, 60.0, |x| if x < 20.0 { 0.0 } else { 3.5 }));
        assert_eq!(r, vec![1, 11, 12, 13]);
        assert!(route(&road(), &v, &drive(0.0, 60.0, |_| 40.0)).is_empty());
        // Driving against the lanes matches none of them.
        let back: Vec<Pose2> = drive(60.0, 0.0, |_| 0.0)
            .into_iter()
            .map(|p| Pose2::new(p.x, p.y, std::f64::consts::PI))
            .collect();
        assert!(route(&road(), &v, &back).is_empty());
    }

    #[test]
    fn the_command_follows_the_heading_change() {
        let t = Pose2::new(0.0, 0.0, 0.1);
        assert_eq!(command(&t, &[Pose2::new(30.0, 20.0, 1.6)]), Command::Left);
        assert_eq!(command(&t, &[Pose2::new(30.0, -20.0, -1.4)]), Command::Right);
        assert_eq!(command(&t, &[Pose2::new(40.0, 3.5, 0.2)]), Command::Straight);
        assert_eq!(command(&t, &[]), Command::Unknown);
    }
}
