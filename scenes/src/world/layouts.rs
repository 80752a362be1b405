//! Road layouts: lanes, lines, drivable area and the lane sequences vehicles can drive.
//!
//! Right-hand traffic. Every layout is built in a local frame and then moved by a random rigid
//! transform, so nothing downstream can rely on world axes.

use crate::geometry::{offset_polyline, Path, P2};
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

/// A zebra crossing and the line pedestrians walk along it.
#[derive(Debug, Clone, PartialEq)]
pub struct Crossing {
    /// Index into `map.crosswalks`.
    pub polygon: usize,
    /// From the sidewalk on one side, across the road, to the sidewalk on the other (world).
    pub walk: [P2; 2],
    /// Arc lengths along `walk` where it enters and leaves the drivable area.
    pub kerbs: (f64, f64),
}

/// The lane drop of the `merge` layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MergeSpec {
    /// Route of the lane that ends (its last lane is the neighbour's downstream lane).
    pub ending_route: usize,
    /// Route of the neighbour it merges into.
    pub through_route: usize,
    /// The taper lane (the ending lane's last stretch, drifting into the neighbour) and the
    /// neighbour's lane beside it; both lead into the same successor.
    pub taper_lane: u32,
    pub through_lane: u32,
    /// Arc length along the ending route where the taper starts and where it ends (joins).
    pub taper_start: f64,
    pub taper_end: f64,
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
    /// Roads: the road's reference line (world) and the lateral offsets of the drivable
    /// area's right and left edges from it (right negative); empty for junctions.
    pub reference: Vec<P2>,
    pub edges: (f64, f64),
    /// Zebra crossings with their walking lines.
    pub crossings: Vec<Crossing>,
    /// Routes along the kerb (the rightmost lane of each direction), where cyclists ride.
    pub kerb_routes: Vec<usize>,
    /// Sidewalk lines (world) where pedestrians stroll along the road.
    pub sidewalks: Vec<Vec<P2>>,
    pub merge: Option<MergeSpec>,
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

/// Lanes `lanes` of a carriageway of `of` lanes along `reference`, each its own straight
/// route: forward lanes to the right of the line (entry 0), backward lanes to its left, running
/// against it (entry 1). Lane 0 is the one next to the line.
#[allow(clippy::too_many_arguments)]
fn carriageway(
    b: &mut Builder,
    routes: &mut Vec<RouteSpec>,
    reference: &[P2],
    lanes: std::ops::Range<usize>,
    of: usize,
    forward: bool,
    width: f64,
    speed: f64,
) {
    for i in lanes {
        let (l, r) = line_types(i, of);
        let side = if forward { -1.0 } else { 1.0 };
        let mut c = offset_polyline(reference, side * (i as f64 + 0.5) * width);
        if !forward {
            c.reverse();
        }
        let id = b.lane(c, width, speed, l, r, false);
        routes.push(RouteSpec {
            lanes: vec![id],
            command: Command::Straight,
            entry: if forward { 0 } else { 1 },
        });
    }
}

/// A lane's centre drifting from `from_y` to `to_y` between `x_start` and `x_start + len` along
/// a smoothstep, a point every 2 m or less.
fn taper(x_start: f64, len: f64, from_y: f64, to_y: f64) -> Vec<P2> {
    let steps = (len / 2.0).ceil() as usize;
    (0..=steps)
        .map(|j| {
            let u = j as f64 / steps as f64;
            let sm = u * u * (3.0 - 2.0 * u);
            [x_start + u * len, from_y + (to_y - from_y) * sm]
        })
        .collect()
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
    carriageway(&mut b, &mut routes, &reference, 0..n_fwd, n_fwd, true, width, speed);
    carriageway(&mut b, &mut routes, &reference, 0..n_bwd, n_bwd, false, width, speed);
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
    let sidewalks = vec![offset_polyline(&reference, right_edge - 1.8), {
        let mut l = offset_polyline(&reference, left_edge + 1.8);
        l.reverse();
        l
    }];
    BuiltMap {
        layout: if curved { Layout::Curved } else { Layout::Straight },
        map: b.map,
        routes,
        ego_routes,
        parking,
        reference,
        edges: (right_edge, left_edge),
        crossings: vec![],
        kerb_routes: vec![n_fwd - 1, n_fwd + n_bwd - 1],
        sidewalks,
        merge: None,
    }
}

/// A straight road whose kerb-side forward lane ends: it runs beside its neighbour, then a
/// taper drifts it into the neighbour, whose downstream lane is the successor of both. The
/// drivable area narrows along the taper; the painted line between the two lanes stops where
/// the taper starts and the kerb line follows the taper.
fn merge_road(rng: &mut ChaCha8Rng) -> BuiltMap {
    let n_fwd = rng.random_range(2..=3usize);
    let n_bwd = rng.random_range(1..=2usize);
    let width = rng.random_range(3.3..3.8);
    let speed = rng.random_range(12.0..19.5);
    let x0 = -150.0;
    let x_end = 250.0;
    let taper_start: f64 = rng.random_range(10.0..50.0);
    let taper_len: f64 = rng.random_range(50.0..90.0);
    let taper_end = taper_start + taper_len;
    let reference: Vec<P2> = vec![[x0, 0.0], [x_end, 0.0]];
    let y_of = |i: usize| -(i as f64 + 0.5) * width;
    let (dashed, solid, none) = (LineType::Dashed, LineType::Solid, LineType::None);
    let mut b = Builder::new();
    let mut routes = vec![];
    // Lanes that run through untouched.
    carriageway(&mut b, &mut routes, &reference, 0..n_fwd - 2, n_fwd, true, width, speed);
    // The neighbour, in three stretches: beside the ending lane, beside the taper, after it.
    let k = n_fwd - 2;
    let (left_k, _) = line_types(k, n_fwd);
    let yk = y_of(k);
    let n0 = b.lane(vec![[x0, yk], [taper_start, yk]], width, speed, left_k, dashed, false);
    let n1 = b.lane(
        vec![[taper_start, yk], [taper_end, yk]],
        width,
        speed,
        left_k,
        none,
        false,
    );
    let n2 = b.lane(vec![[taper_end, yk], [x_end, yk]], width, speed, left_k, solid, false);
    b.link(n0, n1);
    b.link(n1, n2);
    // The ending lane and its taper: a smoothstep from its own centre onto the neighbour's.
    let ye = y_of(k + 1);
    let e0 = b.lane(vec![[x0, ye], [taper_start, ye]], width, speed, dashed, solid, false);
    let taper = taper(taper_start, taper_len, ye, yk);
    let e1 = b.lane(taper.clone(), width, speed, none, solid, false);
    b.link(e0, e1);
    b.link(e1, n2);
    let through_route = routes.len();
    routes.push(RouteSpec {
        lanes: vec![n0, n1, n2],
        command: Command::Straight,
        entry: 0,
    });
    let ending_route = routes.len();
    routes.push(RouteSpec {
        lanes: vec![e0, e1, n2],
        command: Command::Straight,
        entry: 0,
    });
    carriageway(&mut b, &mut routes, &reference, 0..n_bwd, n_bwd, false, width, speed);
    // Drivable: the full road up to the taper, the taper's outer edge, the narrowed road.
    let right_full = -(n_fwd as f64) * width;
    let left_edge = n_bwd as f64 * width;
    let mut poly = vec![[x0, right_full]];
    poly.extend(offset_polyline(&taper, -width / 2.0));
    poly.push([x_end, right_full + width]);
    poly.push([x_end, left_edge]);
    poly.push([x0, left_edge]);
    b.map.drivable.push(poly);
    let ego_routes = (0..n_fwd).collect();
    let sidewalks = vec![
        vec![[x0, right_full - 1.8], [taper_start, right_full - 1.8]],
        vec![[x_end, left_edge + 1.8], [x0, left_edge + 1.8]],
    ];
    let start_s = taper_start - x0;
    BuiltMap {
        layout: Layout::Merge,
        map: b.map,
        routes,
        ego_routes,
        parking: vec![],
        reference,
        edges: (right_full, left_edge),
        crossings: vec![],
        kerb_routes: vec![],
        sidewalks,
        merge: Some(MergeSpec {
            ending_route,
            through_route,
            taper_lane: e1,
            through_lane: n1,
            taper_start: start_s,
            taper_end: start_s + Path::new(&taper).length(),
        }),
    }
}

/// Adds a zebra crossing `width` m wide across the whole road at arc length `s` of the
/// reference line (roads only; a junction has its crossings already). Returns its index in
/// `crossings`, or `None` when the map has no reference line.
pub fn add_crossing(built: &mut BuiltMap, s: f64, width: f64) -> Option<usize> {
    if built.reference.len() < 2 {
        return None;
    }
    let reference = Path::new(&built.reference);
    let p = reference.pose_at(s);
    let (right, left) = built.edges;
    let (sn, cs) = p.heading.sin_cos();
    let at = |along: f64, lat: f64| [p.x + along * cs - lat * sn, p.y + along * sn + lat * cs];
    let hw = width / 2.0;
    let poly = vec![at(-hw, right), at(hw, right), at(hw, left), at(-hw, left)];
    built.map.crosswalks.push(poly);
    let walk = [at(0.0, right - 2.5), at(0.0, left + 2.5)];
    built.crossings.push(Crossing {
        polygon: built.map.crosswalks.len() - 1,
        walk,
        kerbs: (2.5, 2.5 + (left - right)),
    });
    Some(built.crossings.len() - 1)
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
    let j = Junction {
        arms,
        lanes: n,
        width,
        speed,
        setback,
        hw,
        d0: hw + setback,
        far: 120.0,
    };
    let mut b = Builder::new();
    let (incoming, outgoing) = j.arm_lanes(&mut b);
    let routes = j.routes(&mut b, &incoming, &outgoing);
    b.map.drivable.push(j.drivable());
    b.map
        .intersections
        .push(vec![[j.d0, -j.d0], [j.d0, j.d0], [-j.d0, j.d0], [-j.d0, -j.d0]]);
    let (crossings, sidewalks) = j.crossings(&mut b, rng);
    // Kerb-side routes: from the outer incoming lane, straight on or turning right.
    let kerb_routes = routes
        .iter()
        .enumerate()
        .filter(|(_, r)| r.lanes.len() == 3 && r.command != Command::Left)
        .filter(|(_, r)| incoming.iter().any(|arm| arm.last() == Some(&r.lanes[0])))
        .map(|(i, _)| i)
        .collect();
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
        reference: vec![],
        edges: (0.0, 0.0),
        crossings,
        kerb_routes,
        sidewalks,
        merge: None,
    }
}

/// A junction of `arms` (0–3, counter-clockwise from +x) around the origin, each with `lanes`
/// lanes per direction.
struct Junction<'a> {
    arms: &'a [usize],
    lanes: usize,
    width: f64,
    speed: f64,
    /// How far the stop lines are set back from the crossing road's edge (m); the drivable
    /// area's corners are chamfered by as much.
    setback: f64,
    /// Half the road's width.
    hw: f64,
    /// Distance from the centre to the stop lines.
    d0: f64,
    /// Length of an arm.
    far: f64,
}

impl Junction<'_> {
    fn has(&self, k: usize) -> bool {
        self.arms.contains(&k)
    }

    /// The lanes of each arm towards the junction and away from it: `incoming[k][i]`,
    /// `outgoing[k][i]`, i = 0 next to the road centre.
    fn arm_lanes(&self, b: &mut Builder) -> (Vec<Vec<u32>>, Vec<Vec<u32>>) {
        let mut incoming = vec![vec![]; 4];
        let mut outgoing = vec![vec![]; 4];
        for &k in self.arms {
            let u = rot([1.0, 0.0], k as f64 * FRAC_PI_2);
            let nrm = rot(u, FRAC_PI_2);
            for i in 0..self.lanes {
                let off = (i as f64 + 0.5) * self.width;
                let (l, r) = line_types(i, self.lanes);
                let inc = vec![
                    add(add([0.0, 0.0], u, self.far), nrm, off),
                    add(add([0.0, 0.0], u, self.d0), nrm, off),
                ];
                incoming[k].push(b.lane(inc, self.width, self.speed, l, r, false));
                let out = vec![
                    add(add([0.0, 0.0], u, self.d0), nrm, -off),
                    add(add([0.0, 0.0], u, self.far), nrm, -off),
                ];
                outgoing[k].push(b.lane(out, self.width, self.speed, l, r, false));
            }
        }
        (incoming, outgoing)
    }

    /// The connectors through the junction (straight on from every lane, left from the inner
    /// one, right from the outer one) and the routes over them, then each outgoing lane as a
    /// route of its own.
    fn routes(&self, b: &mut Builder, incoming: &[Vec<u32>], outgoing: &[Vec<u32>]) -> Vec<RouteSpec> {
        let n = self.lanes;
        let mut routes = vec![];
        for &k in self.arms {
            let h_in = k as f64 * FRAC_PI_2 + PI;
            for (i, &from) in incoming[k].iter().enumerate() {
                let mut turns = vec![((k + 2) % 4, i, Command::Straight)];
                if i == 0 {
                    turns.push(((k + 3) % 4, 0, Command::Left));
                }
                if i + 1 == n {
                    turns.push(((k + 1) % 4, n - 1, Command::Right));
                }
                for (m, j, cmd) in turns {
                    if !self.has(m) {
                        continue;
                    }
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
                    let via = b.lane(pts, self.width, self.speed, LineType::None, LineType::None, true);
                    b.link(from, via);
                    b.link(via, to);
                    routes.push(RouteSpec {
                        lanes: vec![from, via, to],
                        command: cmd,
                        entry: k,
                    });
                }
            }
            for &lane in &outgoing[k] {
                routes.push(RouteSpec {
                    lanes: vec![lane],
                    command: Command::Straight,
                    entry: 4 + k,
                });
            }
        }
        routes
    }

    /// The drivable area: the union of the arms' strips and the junction box, with chamfered
    /// corners between neighbouring arms.
    fn drivable(&self) -> Vec<P2> {
        let (hw, cf, far) = (self.hw, self.setback, self.far);
        let mut poly = vec![];
        for k in 0..4 {
            let a = k as f64 * FRAC_PI_2;
            let corner = |x: f64, y: f64| rot([x, y], a);
            if self.has(k) {
                poly.push(corner(far, -hw));
                poly.push(corner(far, hw));
            } else {
                poly.push(corner(hw, -hw));
                poly.push(corner(hw, hw));
            }
            // Inner corner between arm k and arm k+1.
            if self.has(k) && self.has((k + 1) % 4) {
                poly.push(corner(hw + cf, hw));
                poly.push(corner(hw, hw + cf));
            } else {
                poly.push(corner(hw, hw));
            }
        }
        // Consecutive duplicate corners (next to a missing arm) are harmless to the even-odd rule
        // but drop them for cleanliness.
        poly.dedup_by(|a, b| crate::geometry::dist(*a, *b) < 1e-9);
        poly
    }

    /// Zebra crossings just outside the junction box, across some arms, and the sidewalks
    /// along every arm.
    fn crossings(&self, b: &mut Builder, rng: &mut ChaCha8Rng) -> (Vec<Crossing>, Vec<Vec<P2>>) {
        let (hw, d0, far) = (self.hw, self.d0, self.far);
        let cw: f64 = rng.random_range(3.0..4.5);
        let mut crossings = vec![];
        let mut sidewalks = vec![];
        for &k in self.arms {
            let u = rot([1.0, 0.0], k as f64 * FRAC_PI_2);
            let nrm = rot(u, FRAC_PI_2);
            let at = |along: f64, lat: f64| add(add([0.0, 0.0], u, along), nrm, lat);
            sidewalks.push(vec![at(far, -hw - 1.8), at(d0 + 0.5, -hw - 1.8)]);
            sidewalks.push(vec![at(d0 + 0.5, hw + 1.8), at(far, hw + 1.8)]);
            if !rng.random_bool(0.6) {
                continue;
            }
            let (a0, a1) = (d0 + 1.0, d0 + 1.0 + cw);
            b.map
                .crosswalks
                .push(vec![at(a0, -hw), at(a1, -hw), at(a1, hw), at(a0, hw)]);
            let mid = 0.5 * (a0 + a1);
            crossings.push(Crossing {
                polygon: b.map.crosswalks.len() - 1,
                walk: [at(mid, -hw - 2.5), at(mid, hw + 2.5)],
                kerbs: (2.5, 2.5 + 2.0 * hw),
            });
        }
        (crossings, sidewalks)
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
    built.reference.iter_mut().for_each(f);
    built.sidewalks.iter_mut().flatten().for_each(f);
    for c in &mut built.crossings {
        c.walk.iter_mut().for_each(f);
    }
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
        Layout::Merge => merge_road(rng),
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
    use crate::geometry::{dist, point_in_polygon};
    use rand::SeedableRng;

    #[test]
    fn layouts_are_consistent() {
        for seed in 0..20 {
            for layout in Layout::ALL {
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
                for c in &b.crossings {
                    let poly = &b.map.crosswalks[c.polygon];
                    let len = dist(c.walk[0], c.walk[1]);
                    let at = |s: f64| {
                        let u = s / len;
                        [
                            c.walk[0][0] + u * (c.walk[1][0] - c.walk[0][0]),
                            c.walk[0][1] + u * (c.walk[1][1] - c.walk[0][1]),
                        ]
                    };
                    let on_road = |p| b.map.drivable.iter().any(|d| point_in_polygon(p, d));
                    // Sidewalk, then road inside the zebra, then sidewalk.
                    assert!(
                        !on_road(at(c.kerbs.0 - 0.3)) && !on_road(at(c.kerbs.1 + 0.3)),
                        "{layout:?}"
                    );
                    let mid = at(0.5 * (c.kerbs.0 + c.kerbs.1));
                    assert!(on_road(mid) && point_in_polygon(mid, poly), "{layout:?}");
                }
            }
        }
    }

    /// Points across the road at station `x` of the merge layout's local frame, world frame.
    fn merge_map(seed: u64) -> BuiltMap {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        build(Layout::Merge, &mut rng)
    }

    #[test]
    fn a_lane_drop_has_a_valid_successor_graph_and_drivable_area() {
        for seed in 0..20 {
            let b = merge_map(seed);
            let m = b.merge.expect("the merge layout has a lane drop");
            let lane = |id: u32| b.map.lane(id).unwrap();
            let ending = &b.routes[m.ending_route].lanes;
            let through = &b.routes[m.through_route].lanes;
            assert_eq!(ending.len(), 3);
            assert_eq!(through.len(), 3);
            // Both the taper and the neighbour's lane beside it lead into one successor, the
            // neighbour's downstream lane, which has no successor of its own in the map.
            assert_eq!(ending[1], m.taper_lane);
            assert_eq!(through[1], m.through_lane);
            assert_eq!(ending[2], through[2]);
            assert_eq!(lane(m.taper_lane).successors, vec![ending[2]]);
            assert_eq!(lane(m.through_lane).successors, vec![ending[2]]);
            assert_eq!(lane(ending[0]).successors, vec![m.taper_lane]);
            assert_eq!(lane(through[0]).successors, vec![m.through_lane]);
            let pred_count = b.map.lanes.iter().filter(|l| l.successors.contains(&ending[2])).count();
            assert_eq!(pred_count, 2);
            // Consecutive lanes join end to start, and the taper ends on the neighbour's centre.
            for r in [ending, through] {
                for w in r.windows(2) {
                    let a = *lane(w[0]).centerline.last().unwrap();
                    let c = lane(w[1]).centerline[0];
                    assert!(dist(a, c) < 1e-6);
                }
            }
            let taper = &lane(m.taper_lane).centerline;
            let beside = Path::new(&lane(m.through_lane).centerline);
            let (_, lat0) = beside.project(taper[0]);
            let (_, lat1) = beside.project(*taper.last().unwrap());
            let w = lane(m.taper_lane).width;
            assert!((lat0.abs() - w).abs() < 1e-6 && lat1.abs() < 1e-6, "{lat0} {lat1}");
            // Drivable: the whole taper lane (both edges, just inside), and nothing where the
            // ending lane would have continued.
            let on_road = |p: P2| b.map.drivable.iter().any(|d| point_in_polygon(p, d));
            let t = Path::new(taper);
            let mut s = 0.0;
            while s <= t.length() {
                let p = t.pose_at(s);
                for side in [-1.0, 1.0] {
                    let q = p.compose(&Pose2::new(0.0, side * (0.5 * w - 0.05), 0.0));
                    assert!(on_road([q.x, q.y]), "seed {seed}: taper edge off the road at s {s}");
                }
                s += 1.0;
            }
            let after = Path::new(&lane(ending[2]).centerline);
            for s in [5.0, 30.0, 80.0] {
                let p = after.pose_at(s).compose(&Pose2::new(0.0, -w, 0.0));
                assert!(!on_road([p.x, p.y]), "seed {seed}: the dropped lane is still drivable");
                let q = after.pose_at(s).compose(&Pose2::new(0.0, -(0.5 * w - 0.05), 0.0));
                assert!(on_road([q.x, q.y]));
            }
            // No painted line between the taper and its neighbour; the kerb line follows the taper.
            assert_eq!(lane(m.taper_lane).left_line, LineType::None);
            assert_eq!(lane(m.through_lane).right_line, LineType::None);
            assert_eq!(lane(m.taper_lane).right_line, LineType::Solid);
            assert_eq!(lane(ending[2]).right_line, LineType::Solid);
            assert!(m.taper_end > m.taper_start + 40.0);
        }
    }
}
