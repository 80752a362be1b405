//! Road layouts: lanes, lines, drivable area and the lane sequences vehicles can drive.
//!
//! Right-hand traffic. Every layout is built in a local frame and then moved by a random rigid
//! transform, so nothing downstream can rely on world axes.

use crate::geometry::{offset_polyline, P2};
use crate::scene::{Lane, Layout, LineType, Map};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, PI};
use tisa_core::{Command, Pose2};

/// A lane sequence a vehicle can follow, with the command it stands for.
#[derive(Debug, Clone, PartialEq)]
pub struct RouteSpec {
    pub lanes: Vec<u32>,
    pub command: Command,
    /// Arm (junctions) or direction (roads: 0 forward, 1 backward) it enters from.
    pub entry: usize,
}

#[derive(Debug, Clone)]
pub struct BuiltMap {
    pub layout: Layout,
    pub map: Map,
    pub routes: Vec<RouteSpec>,
    /// Indices into `routes` the ego may take.
    pub ego_routes: Vec<usize>,
    /// Centrelines of parking strips at the kerb (parked cars go there).
    pub parking: Vec<Vec<P2>>,
}

struct Builder {
    map: Map,
    next_id: u32,
}

impl Builder {
    fn new() -> Self {
        Builder {
            map: Map::default(),
            next_id: 1,
        }
    }

    fn lane(
        &mut self,
        centerline: Vec<P2>,
        width: f64,
        speed: f64,
        left: LineType,
        right: LineType,
        junction: bool,
    ) -> u32 {
        let id = self.next_id;
        self.next_id += 1;
        self.map.lanes.push(Lane {
            id,
            centerline,
            width,
            successors: vec![],
            speed_limit: speed,
            left_line: left,
            right_line: right,
            in_junction: junction,
        });
        id
    }

    fn link(&mut self, from: u32, to: u32) {
        if let Some(l) = self.map.lanes.iter_mut().find(|l| l.id == from) {
            l.successors.push(to);
        }
    }
}

fn line_types(i: usize, n: usize) -> (LineType, LineType) {
    let left = if i == 0 { LineType::Solid } else { LineType::Dashed };
    let right = if i + 1 == n { LineType::Solid } else { LineType::Dashed };
    (left, right)
}

/// Straight or curved two-way road: reference line = road centre, forward lanes on its right.
fn road(rng: &mut ChaCha8Rng, curved: bool) -> BuiltMap {
    let mut reference: Vec<P2> = vec![[-150.0, 0.0]];
    if curved {
        let l1 = rng.random_range(40.0..110.0);
        let radius: f64 = rng.random_range(35.0..180.0);
        let angle: f64 = rng.random_range(0.35..1.5) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        reference.push([l1, 0.0]);
        let arc = radius * angle.abs();
        let n = (arc / 2.0).ceil() as usize;
        let (cx, cy) = (l1, radius * angle.signum());
        for k in 1..=n {
            let phi = angle * k as f64 / n as f64;
            // Start at (l1, 0) heading +x, turning left for positive angles.
            reference.push([
                cx + radius * phi.abs().sin(),
                cy - radius * angle.signum() * phi.abs().cos(),
            ]);
        }
        let end = reference[reference.len() - 1];
        let h = angle;
        reference.push([end[0] + 150.0 * h.cos(), end[1] + 150.0 * h.sin()]);
    } else {
        reference.push([250.0, 0.0]);
    }
    let n_fwd = rng.random_range(1..=3usize);
    let n_bwd = rng.random_range(1..=2usize).min(n_fwd.max(1));
    let width = rng.random_range(3.2..3.8);
    let speed = rng.random_range(10.0..16.7);
    let parking_right = rng.random_bool(0.5);
    let parking_left = n_bwd == 1 && rng.random_bool(0.3);
    const PARK_W: f64 = 2.5;

    let mut b = Builder::new();
    let mut routes = vec![];
    for i in 0..n_fwd {
        let (l, r) = line_types(i, n_fwd);
        let c = offset_polyline(&reference, -(i as f64 + 0.5) * width);
        let id = b.lane(c, width, speed, l, r, false);
        routes.push(RouteSpec {
            lanes: vec![id],
            command: Command::Straight,
            entry: 0,
        });
    }
    for i in 0..n_bwd {
        let (l, r) = line_types(i, n_bwd);
        let mut c = offset_polyline(&reference, (i as f64 + 0.5) * width);
        c.reverse();
        let id = b.lane(c, width, speed, l, r, false);
        routes.push(RouteSpec {
            lanes: vec![id],
            command: Command::Straight,
            entry: 1,
        });
    }
    let mut parking = vec![];
    let right_edge = -(n_fwd as f64 * width + if parking_right { PARK_W } else { 0.0 });
    let left_edge = n_bwd as f64 * width + if parking_left { PARK_W } else { 0.0 };
    if parking_right {
        parking.push(offset_polyline(&reference, -(n_fwd as f64 * width + 0.5 * PARK_W)));
    }
    if parking_left {
        let mut p = offset_polyline(&reference, n_bwd as f64 * width + 0.5 * PARK_W);
        p.reverse();
        parking.push(p);
    }
    let mut poly = offset_polyline(&reference, right_edge);
    let mut left = offset_polyline(&reference, left_edge);
    left.reverse();
    poly.extend(left);
    b.map.drivable.push(poly);
    let ego_routes = (0..n_fwd).collect();
    BuiltMap {
        layout: if curved { Layout::Curved } else { Layout::Straight },
        map: b.map,
        routes,
        ego_routes,
        parking,
    }
}

fn rot(v: P2, a: f64) -> P2 {
    let (s, c) = a.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

fn add(a: P2, b: P2, k: f64) -> P2 {
    [a[0] + k * b[0], a[1] + k * b[1]]
}

/// Cubic Bézier from `p0` (heading `h0`) to `p3` (heading `h3`), `n` + 1 samples.
fn bezier(p0: P2, h0: f64, p3: P2, h3: f64, n: usize) -> Vec<P2> {
    let chord = crate::geometry::dist(p0, p3);
    let turn = tisa_core::se2::wrap_angle(h3 - h0).abs();
    // 4/3·tan(θ/4)·R approximates a circular arc; R from the chord.
    let radius = if turn > 1e-3 {
        chord / (2.0 * (turn / 2.0).sin())
    } else {
        chord
    };
    let c = if turn > 1e-3 {
        4.0 / 3.0 * (turn / 4.0).tan() * radius
    } else {
        chord / 3.0
    };
    let p1 = add(p0, [h0.cos(), h0.sin()], c);
    let p2 = add(p3, [h3.cos(), h3.sin()], -c);
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            let u = 1.0 - t;
            let w = [u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t];
            [
                w[0] * p0[0] + w[1] * p1[0] + w[2] * p2[0] + w[3] * p3[0],
                w[0] * p0[1] + w[1] * p1[1] + w[2] * p2[1] + w[3] * p3[1],
            ]
        })
        .collect()
}

#[allow(clippy::needless_range_loop)] // lane i indexes several per-arm tables at once
/// A junction of 3 or 4 orthogonal arms. Arm k points outwards along angle k·90°; arm 3
/// (towards −y) is where the ego comes from. A T-junction drops arm 1.
fn junction(rng: &mut ChaCha8Rng, arms: &[usize]) -> BuiltMap {
    let n = rng.random_range(1..=2usize);
    let width = rng.random_range(3.2..3.7);
    let speed = rng.random_range(9.0..14.0);
    let setback: f64 = rng.random_range(5.0..8.0);
    let hw = n as f64 * width;
    let d0 = hw + setback;
    let far = 120.0;
    let mut b = Builder::new();
    // incoming[k][i], outgoing[k][i]; i = 0 next to the road centre.
    let mut incoming = vec![vec![]; 4];
    let mut outgoing = vec![vec![]; 4];
    for &k in arms {
        let u = rot([1.0, 0.0], k as f64 * FRAC_PI_2);
        let nrm = rot(u, FRAC_PI_2);
        for i in 0..n {
            let off = (i as f64 + 0.5) * width;
            let (l, r) = line_types(i, n);
            let inc = vec![
                add(add([0.0, 0.0], u, far), nrm, off),
                add(add([0.0, 0.0], u, d0), nrm, off),
            ];
            incoming[k].push(b.lane(inc, width, speed, l, r, false));
            let out = vec![
                add(add([0.0, 0.0], u, d0), nrm, -off),
                add(add([0.0, 0.0], u, far), nrm, -off),
            ];
            outgoing[k].push(b.lane(out, width, speed, l, r, false));
        }
    }
    let mut routes = vec![];
    let has = |k: usize| arms.contains(&k);
    for &k in arms {
        let h_in = k as f64 * FRAC_PI_2 + PI;
        for i in 0..n {
            let mut turns = vec![((k + 2) % 4, i, Command::Straight)];
            if i == 0 {
                turns.push(((k + 3) % 4, 0, Command::Left));
            }
            if i + 1 == n {
                turns.push(((k + 1) % 4, n - 1, Command::Right));
            }
            for (m, j, cmd) in turns {
                if !has(m) {
                    continue;
                }
                let from = incoming[k][i];
                let to = outgoing[m][j];
                let p0 = *b
                    .map
                    .lane(from)
                    .and_then(|l| l.centerline.last())
                    .unwrap_or(&[0.0, 0.0]);
                let p3 = *b.map.lane(to).and_then(|l| l.centerline.first()).unwrap_or(&[0.0, 0.0]);
                let h_out = m as f64 * FRAC_PI_2;
                let pts = if cmd == Command::Straight {
                    vec![p0, p3]
                } else {
                    bezier(p0, h_in, p3, h_out, 16)
                };
                let via = b.lane(pts, width, speed, LineType::None, LineType::None, true);
                b.link(from, via);
                b.link(via, to);
                routes.push(RouteSpec {
                    lanes: vec![from, via, to],
                    command: cmd,
                    entry: k,
                });
            }
        }
        for j in 0..n {
            routes.push(RouteSpec {
                lanes: vec![outgoing[k][j]],
                command: Command::Straight,
                entry: 4 + k,
            });
        }
    }
    // Drivable: the union of the arms' strips and the junction box, with chamfered corners.
    let cf = setback;
    let mut poly = vec![];
    for k in 0..4 {
        let a = k as f64 * FRAC_PI_2;
        let corner = |x: f64, y: f64| rot([x, y], a);
        if has(k) {
            poly.push(corner(far, -hw));
            poly.push(corner(far, hw));
        } else {
            poly.push(corner(hw, -hw));
            poly.push(corner(hw, hw));
        }
        // Inner corner between arm k and arm k+1.
        if has(k) && has((k + 1) % 4) {
            poly.push(corner(hw + cf, hw));
            poly.push(corner(hw, hw + cf));
        } else {
            poly.push(corner(hw, hw));
        }
    }
    // Consecutive duplicate corners (next to a missing arm) are harmless to the even-odd rule
    // but drop them for cleanliness.
    poly.dedup_by(|a, b| crate::geometry::dist(*a, *b) < 1e-9);
    b.map.drivable.push(poly);
    b.map
        .intersections
        .push(vec![[d0, -d0], [d0, d0], [-d0, d0], [-d0, -d0]]);
    let ego_routes = routes
        .iter()
        .enumerate()
        .filter(|(_, r)| r.entry == 3)
        .map(|(i, _)| i)
        .collect();
    let layout = if arms.len() == 4 {
        Layout::Intersection
    } else {
        Layout::TJunction
    };
    BuiltMap {
        layout,
        map: b.map,
        routes,
        ego_routes,
        parking: vec![],
    }
}

/// Moves all geometry by `pose` (local → world).
fn transform(built: &mut BuiltMap, pose: &Pose2) {
    let f = |p: &mut P2| {
        let q = pose.transform_point(nalgebra_point(*p));
        *p = [q.x, q.y];
    };
    for l in &mut built.map.lanes {
        l.centerline.iter_mut().for_each(f);
    }
    built
        .map
        .drivable
        .iter_mut()
        .chain(built.map.crosswalks.iter_mut())
        .chain(built.map.intersections.iter_mut())
        .flatten()
        .for_each(f);
    built.parking.iter_mut().flatten().for_each(f);
}

fn nalgebra_point(p: P2) -> nalgebra::Point2<f64> {
    nalgebra::Point2::new(p[0], p[1])
}

/// Builds a map of `layout`, placed at a random world pose.
pub fn build(layout: Layout, rng: &mut ChaCha8Rng) -> BuiltMap {
    let mut built = match layout {
        Layout::Straight => road(rng, false),
        Layout::Curved => road(rng, true),
        Layout::Intersection => junction(rng, &[0, 1, 2, 3]),
        Layout::TJunction => junction(rng, &[0, 2, 3]),
    };
    let pose = Pose2::new(
        rng.random_range(-500.0..500.0),
        rng.random_range(-500.0..500.0),
        rng.random_range(-PI..PI),
    );
    transform(&mut built, &pose);
    built
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn layouts_are_consistent() {
        for seed in 0..20 {
            for layout in [
                Layout::Straight,
                Layout::Curved,
                Layout::Intersection,
                Layout::TJunction,
            ] {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let b = build(layout, &mut rng);
                let scene = crate::scene::Scene {
                    map: b.map.clone(),
                    ..Default::default()
                };
                scene.validate().unwrap();
                assert!(!b.ego_routes.is_empty(), "{layout:?}");
                for r in &b.routes {
                    for w in r.lanes.windows(2) {
                        assert!(b.map.lane(w[0]).unwrap().successors.contains(&w[1]));
                    }
                }
                // Every lane's middle is on the drivable area.
                for l in &b.map.lanes {
                    let (a, c) = (l.centerline[0], l.centerline[1]);
                    let mid = [0.5 * (a[0] + c[0]), 0.5 * (a[1] + c[1])];
                    assert!(
                        b.map
                            .drivable
                            .iter()
                            .any(|poly| crate::geometry::point_in_polygon(mid, poly)),
                        "{layout:?} lane {} off the drivable area",
                        l.id
                    );
                }
            }
        }
    }
}
