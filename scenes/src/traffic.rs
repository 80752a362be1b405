//! Traffic simulation at 0.1 s: IDM car-following along lane paths, pure-pursuit steering,
//! yielding at path conflicts in junctions. The ego expert is one of the vehicles.
//!
//! Every vehicle integrates `tisa_core::kinematics::step` (acceleration, yaw rate), so the
//! expert's ground truth is exactly representable by the planner's kinematic model.

use crate::geometry::{dist, segment_intersection, Path, P2};
use crate::scene::{AgentClass, TrackState, SCENE_DT};
use tisa_core::kinematics::{step, Action, EgoState};
use tisa_core::Pose2;

/// Intelligent Driver Model parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Idm {
    /// Desired speed as a fraction of the speed limit.
    pub speed_factor: f64,
    pub headway: f64,
    pub min_gap: f64,
    pub max_accel: f64,
    pub comfort_decel: f64,
}

impl Default for Idm {
    fn default() -> Self {
        Idm {
            speed_factor: 1.0,
            headway: 1.5,
            min_gap: 2.5,
            max_accel: 1.4,
            comfort_decel: 2.0,
        }
    }
}

/// Comfortable lateral acceleration used to slow down for curves (m/s²).
const CURVE_LAT_ACCEL: f64 = 1.8;
/// Deceleration used to plan ahead for slower stretches (m/s²).
const PLAN_DECEL: f64 = 1.2;
/// Jerk limits of the acceleration command (m/s³): gentle unless braking hard is needed.
const JERK_UP: f64 = 2.0;
const JERK_DOWN: f64 = 3.0;
const MAX_BRAKE: f64 = 7.0;
const MAX_YAW_RATE: f64 = 0.9;
const MAX_YAW_ACCEL: f64 = 1.2;

#[derive(Debug, Clone)]
pub struct Vehicle {
    pub id: u32,
    pub is_ego: bool,
    pub class: AgentClass,
    pub length: f64,
    pub width: f64,
    pub height: f64,
    /// Reference point → front bumper, → rear bumper, → box centre (along the heading).
    pub front: f64,
    pub rear: f64,
    pub center_offset: f64,
    pub path: Path,
    /// (s_start, s_end) of the path's junction lanes, and their lane ids.
    pub junction_spans: Vec<(f64, f64, u32)>,
    /// Speed cap at each path point (speed limit × factor, curves).
    pub speed_cap: Vec<f64>,
    pub s: f64,
    pub pose: Pose2,
    pub v: f64,
    pub a: f64,
    pub yaw_rate: f64,
    pub idm: Idm,
    pub is_static: bool,
    /// When not empty, the vehicle is not simulated but replays these box-centre states, one
    /// per step (the first is the initial state); the last is held after the end.
    pub replay: Vec<TrackState>,
}

impl Vehicle {
    /// Places a vehicle on `path` at arc length `s`, heading along it.
    #[allow(clippy::too_many_arguments)]
    pub fn on_path(
        id: u32,
        class: AgentClass,
        dims: (f64, f64, f64),
        path: Path,
        limits: &[f64],
        junction_spans: Vec<(f64, f64, u32)>,
        s: f64,
        v: f64,
        idm: Idm,
    ) -> Vehicle {
        let (length, width, height) = dims;
        let curv = path.curvatures();
        let speed_cap = curv
            .iter()
            .zip(limits)
            .map(|(k, lim)| (lim * idm.speed_factor).min((CURVE_LAT_ACCEL / k.max(1e-6)).sqrt()))
            .collect();
        let pose = path.pose_at(s);
        Vehicle {
            id,
            is_ego: false,
            class,
            length,
            width,
            height,
            front: length / 2.0,
            rear: length / 2.0,
            center_offset: 0.0,
            path,
            junction_spans,
            speed_cap,
            s,
            pose,
            v,
            a: 0.0,
            yaw_rate: 0.0,
            idm,
            is_static: false,
            replay: vec![],
        }
    }

    /// A vehicle that replays a recorded track (box-centre states at 0.1 s).
    pub fn replaying(id: u32, class: AgentClass, dims: (f64, f64, f64), track: Vec<TrackState>) -> Vehicle {
        let first = track.first().copied().unwrap_or_default();
        let mut v = Vehicle::on_path(
            id,
            class,
            dims,
            Path::new(&[]),
            &[],
            vec![],
            0.0,
            first.speed(),
            Idm::default(),
        );
        v.pose = first.pose;
        v.replay = track;
        v
    }

    pub fn center(&self) -> Pose2 {
        self.pose.compose(&Pose2::new(self.center_offset, 0.0, 0.0))
    }

    pub fn track_state(&self) -> TrackState {
        let (s, c) = self.pose.heading.sin_cos();
        let p = self.pose;
        TrackState {
            pose: Pose2::new(p.x, p.y, tisa_core::se2::wrap_angle(p.heading)),
            velocity: [self.v * c, self.v * s],
        }
    }

    /// The box-centre track state (what agents store).
    pub fn center_state(&self) -> TrackState {
        let mut t = self.track_state();
        let c = self.center();
        t.pose = Pose2::new(c.x, c.y, t.pose.heading);
        t
    }

    /// The speed this vehicle wants now, looking ahead for slower stretches.
    fn desired_speed(&self) -> f64 {
        let pts = &self.path.s;
        let start = pts.partition_point(|&x| x < self.s).saturating_sub(1);
        let mut v = f64::INFINITY;
        for (s, cap) in pts.iter().zip(&self.speed_cap).skip(start) {
            let d = (s - self.s).max(0.0);
            if d > 120.0 {
                break;
            }
            v = v.min((cap * cap + 2.0 * PLAN_DECEL * d).sqrt());
        }
        if v.is_finite() {
            v
        } else {
            self.speed_cap.last().copied().unwrap_or(10.0)
        }
    }
}

/// A crossing of two vehicles' paths inside a junction.
#[derive(Debug, Clone, Copy)]
struct Conflict {
    other: usize,
    s_self: f64,
    s_other: f64,
}

fn conflicts_of(vs: &[Vehicle]) -> Vec<Vec<Conflict>> {
    let mut out = vec![vec![]; vs.len()];
    for i in 0..vs.len() {
        for j in (i + 1)..vs.len() {
            let (a, b) = (&vs[i], &vs[j]);
            if a.is_static || b.is_static || a.junction_spans.is_empty() || b.junction_spans.is_empty() {
                continue;
            }
            let mut best: Option<(f64, f64)> = None;
            for &(a0, a1, la) in &a.junction_spans {
                for &(b0, b1, lb) in &b.junction_spans {
                    if la == lb {
                        continue; // same connector: plain car-following
                    }
                    for (sa, pa) in segments(&a.path, a0, a1) {
                        for (sb, pb) in segments(&b.path, b0, b1) {
                            if let Some((u, w)) = segment_intersection(pa.0, pa.1, pb.0, pb.1) {
                                let ca = sa.0 + u * (sa.1 - sa.0);
                                let cb = sb.0 + w * (sb.1 - sb.0);
                                if best.is_none_or(|(x, _)| ca < x) {
                                    best = Some((ca, cb));
                                }
                            }
                        }
                    }
                }
            }
            // Paths that start together (a diverge) are not a conflict.
            if let Some((ca, cb)) = best {
                let diverge = a.junction_spans.iter().any(|s| (s.0 - ca).abs() < 0.5)
                    && b.junction_spans.iter().any(|s| (s.0 - cb).abs() < 0.5);
                if !diverge {
                    out[i].push(Conflict {
                        other: j,
                        s_self: ca,
                        s_other: cb,
                    });
                    out[j].push(Conflict {
                        other: i,
                        s_self: cb,
                        s_other: ca,
                    });
                }
            }
        }
    }
    out
}

type Seg = ((f64, f64), (P2, P2));

fn segments(p: &Path, s0: f64, s1: f64) -> impl Iterator<Item = Seg> + '_ {
    (0..p.pts.len().saturating_sub(1))
        .filter(move |&i| p.s[i + 1] > s0 + 1e-6 && p.s[i] < s1 - 1e-6)
        .map(move |i| ((p.s[i], p.s[i + 1]), (p.pts[i], p.pts[i + 1])))
}

pub struct Simulation {
    pub vehicles: Vec<Vehicle>,
    conflicts: Vec<Vec<Conflict>>,
    /// Steps taken so far.
    pub steps: usize,
}

impl Simulation {
    pub fn new(vehicles: Vec<Vehicle>) -> Simulation {
        let conflicts = conflicts_of(&vehicles);
        Simulation {
            vehicles,
            conflicts,
            steps: 0,
        }
    }

    /// The gap (bumper to bumper along `i`'s path) and the along-path speed of the nearest
    /// vehicle ahead that overlaps `i`'s path laterally.
    fn leader(&self, i: usize) -> Option<(f64, f64)> {
        let me = &self.vehicles[i];
        let mut best: Option<(f64, f64)> = None;
        for (j, o) in self.vehicles.iter().enumerate() {
            if j == i {
                continue;
            }
            let c = o.center();
            if dist([c.x, c.y], [me.pose.x, me.pose.y]) > 90.0 {
                continue;
            }
            let (sj, lat) = me.path.project_window([c.x, c.y], me.s - 5.0, me.s + 90.0);
            if sj <= me.s {
                continue;
            }
            let dh = c.heading - me.path.pose_at(sj).heading;
            let (sd, cd) = dh.sin_cos();
            let half_along = 0.5 * (o.length * cd.abs() + o.width * sd.abs());
            let half_across = 0.5 * (o.length * sd.abs() + o.width * cd.abs());
            if lat.abs() > 0.5 * me.width + half_across + 0.3 {
                continue;
            }
            let gap = sj - me.s - me.front - half_along;
            let v_along = o.v * cd;
            if best.is_none_or(|(g, _)| gap < g) {
                best = Some((gap, v_along));
            }
        }
        best
    }

    /// Distance to a stop before a conflict point where another vehicle has the right of way.
    fn yield_gap(&self, i: usize) -> Option<f64> {
        let me = &self.vehicles[i];
        let mut best: Option<f64> = None;
        for c in &self.conflicts[i] {
            let o = &self.vehicles[c.other];
            let d_me = c.s_self - me.s;
            if d_me - me.front < -1.0 || d_me > 70.0 {
                continue; // passed it, or far away
            }
            if o.s - o.rear > c.s_other + 1.5 {
                continue; // the other has cleared it
            }
            // Committed: cannot stop before the point any more.
            let stop_dist = me.v * me.v / (2.0 * 5.0);
            if d_me - me.front - 1.0 < stop_dist && me.v > 1.0 {
                continue;
            }
            let d_o = c.s_other - o.s;
            let inside = |d: f64, v: &Vehicle| d - v.front < 2.0;
            let (me_in, o_in) = (inside(d_me, me), inside(d_o, o));
            let t_me = (d_me - me.front).max(0.0) / me.v.max(1.0);
            let t_o = (d_o - o.front).max(0.0) / o.v.max(1.0);
            let other_first = if me_in != o_in {
                o_in
            } else if (t_o - t_me).abs() > 0.3 {
                t_o < t_me
            } else {
                o.id < me.id
            };
            if other_first {
                let gap = d_me - me.front - 1.5;
                if best.is_none_or(|g| gap < g) {
                    best = Some(gap);
                }
            }
        }
        best
    }

    fn accel(&self, i: usize) -> f64 {
        let me = &self.vehicles[i];
        let p = me.idm;
        let v0 = me.desired_speed().max(0.0);
        let free = if v0 > 0.1 { 1.0 - (me.v / v0).powi(4) } else { -1.0 };
        let mut interaction: f64 = 0.0;
        let mut obstacles = vec![];
        if let Some(l) = self.leader(i) {
            obstacles.push(l);
        }
        if let Some(g) = self.yield_gap(i) {
            obstacles.push((g, 0.0));
        }
        for (gap, vl) in obstacles {
            let dv = me.v - vl;
            let s_star =
                p.min_gap + (me.v * p.headway + me.v * dv / (2.0 * (p.max_accel * p.comfort_decel).sqrt())).max(0.0);
            interaction = interaction.max((s_star / gap.max(0.2)).powi(2));
        }
        let target = (p.max_accel * (free - interaction)).clamp(-MAX_BRAKE, p.max_accel);
        // Jerk-limited, except when hard braking is needed.
        let lo = if target < -3.0 {
            -MAX_BRAKE
        } else {
            me.a - JERK_DOWN * SCENE_DT
        };
        target.clamp(lo, me.a + JERK_UP * SCENE_DT)
    }

    fn yaw_rate(&self, i: usize) -> f64 {
        let me = &self.vehicles[i];
        let look = (3.0 + 0.6 * me.v).clamp(4.0, 15.0);
        let target = me.path.pose_at(me.s + look);
        let local = me.pose.relative(&target);
        let alpha = local.y.atan2(local.x);
        let curvature = 2.0 * alpha.sin() / look;
        let w = (me.v * curvature).clamp(-MAX_YAW_RATE, MAX_YAW_RATE);
        let dw = MAX_YAW_ACCEL * SCENE_DT;
        w.clamp(me.yaw_rate - dw, me.yaw_rate + dw)
    }

    /// Advances every vehicle by one step of 0.1 s.
    pub fn step(&mut self) {
        let controls: Vec<(f64, f64)> = (0..self.vehicles.len())
            .map(|i| {
                if self.vehicles[i].is_static || !self.vehicles[i].replay.is_empty() {
                    (0.0, 0.0)
                } else {
                    (self.accel(i), self.yaw_rate(i))
                }
            })
            .collect();
        self.steps += 1;
        for (v, (a, w)) in self.vehicles.iter_mut().zip(controls) {
            if let Some(s) = v.replay.get(self.steps.min(v.replay.len().saturating_sub(1))) {
                v.pose = s.pose;
                v.v = s.speed();
                continue;
            }
            if v.is_static {
                continue;
            }
            let state = EgoState {
                x: v.pose.x,
                y: v.pose.y,
                v: v.v,
                heading: v.pose.heading,
            };
            let next = step(&state, Action { accel: a, yaw_rate: w }, SCENE_DT);
            // A stop within the step means the deceleration actually applied was less.
            v.a = if next.v == 0.0 && a < 0.0 { -v.v / SCENE_DT } else { a };
            v.yaw_rate = w;
            v.v = next.v;
            v.pose = Pose2::new(next.x, next.y, next.heading);
            let (s, _) = v
                .path
                .project_window([next.x, next.y], v.s - 1.0, v.s + v.v * SCENE_DT + 3.0);
            v.s = s.max(v.s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(id: u32, s: f64, v: f64, speed_factor: f64) -> Vehicle {
        let path = Path::new(&[[0.0, 0.0], [1000.0, 0.0]]);
        let idm = Idm {
            speed_factor,
            ..Idm::default()
        };
        Vehicle::on_path(
            id,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            path,
            &[15.0, 15.0],
            vec![],
            s,
            v,
            idm,
        )
    }

    #[test]
    fn follower_keeps_a_gap_behind_a_slow_leader() {
        let mut sim = Simulation::new(vec![car(1, 40.0, 5.0, 0.33), car(2, 0.0, 15.0, 1.0)]);
        for _ in 0..300 {
            sim.step();
        }
        let (l, f) = (&sim.vehicles[0], &sim.vehicles[1]);
        let gap = l.s - f.s - 4.5;
        assert!(gap > 3.0 && gap < 20.0, "gap {gap}");
        assert!((f.v - l.v).abs() < 0.5, "speeds {} {}", f.v, l.v);
    }

    #[test]
    fn stops_behind_a_standing_car() {
        let mut standing = car(1, 60.0, 0.0, 1.0);
        standing.is_static = true;
        let mut sim = Simulation::new(vec![standing, car(2, 0.0, 12.0, 1.0)]);
        for _ in 0..200 {
            sim.step();
        }
        let f = &sim.vehicles[1];
        assert!(
            f.v < 0.1 && f.s < 60.0 - 4.5 && f.s > 60.0 - 4.5 - 6.0,
            "s {} v {}",
            f.s,
            f.v
        );
    }

    #[test]
    fn crossing_paths_yield() {
        let pa = Path::new(&[[-100.0, 0.0], [100.0, 0.0]]);
        let pb = Path::new(&[[0.0, -100.0], [0.0, 100.0]]);
        let idm = Idm::default();
        let a = Vehicle::on_path(
            1,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            pa,
            &[10.0; 2],
            vec![(90.0, 110.0, 10)],
            60.0,
            10.0,
            idm,
        );
        let b = Vehicle::on_path(
            2,
            AgentClass::Vehicle,
            (4.5, 1.9, 1.5),
            pb,
            &[10.0; 2],
            vec![(90.0, 110.0, 11)],
            62.0,
            10.0,
            idm,
        );
        let mut sim = Simulation::new(vec![a, b]);
        let mut min_d = f64::INFINITY;
        for _ in 0..150 {
            sim.step();
            let (p, q) = (sim.vehicles[0].pose, sim.vehicles[1].pose);
            min_d = min_d.min(p.distance(&q));
        }
        assert!(min_d > 4.0, "vehicles came within {min_d} m");
    }
}
