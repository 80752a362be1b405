//! Plane geometry: polylines with arc length, offsets, polygons, oriented boxes.

use tisa_core::Pose2;

pub type P2 = [f64; 2];

/// A polyline parametrised by arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pub pts: Vec<P2>,
    /// Cumulative arc length at each point.
    pub s: Vec<f64>,
}

impl Path {
    /// Drops consecutive points closer than 1 mm. A path of fewer than 2 points has length 0.
    pub fn new(points: &[P2]) -> Path {
        let mut pts: Vec<P2> = Vec::with_capacity(points.len());
        for p in points {
            if pts.last().is_none_or(|q| dist(*q, *p) > 1e-3) {
                pts.push(*p);
            }
        }
        let mut s = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        for i in 0..pts.len() {
            if i > 0 {
                acc += dist(pts[i - 1], pts[i]);
            }
            s.push(acc);
        }
        Path { pts, s }
    }

    pub fn length(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    /// Index of the segment containing arc length `s` (clamped).
    fn segment(&self, s: f64) -> usize {
        if self.pts.len() < 2 {
            return 0;
        }
        let i = self.s.partition_point(|&x| x <= s);
        i.saturating_sub(1).min(self.pts.len() - 2)
    }

    /// Position and heading at arc length `s`; beyond the ends the end segments are extended.
    pub fn pose_at(&self, s: f64) -> Pose2 {
        match self.pts.len() {
            0 => Pose2::default(),
            1 => Pose2::new(self.pts[0][0], self.pts[0][1], 0.0),
            _ => {
                let i = self.segment(s);
                let (a, b) = (self.pts[i], self.pts[i + 1]);
                let len = self.s[i + 1] - self.s[i];
                let u = (s - self.s[i]) / len;
                let h = (b[1] - a[1]).atan2(b[0] - a[0]);
                Pose2::new(a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1]), h)
            }
        }
    }

    /// Projects `p` onto the path searching segments whose span meets [s_lo, s_hi]: returns the
    /// arc length of the foot and the signed lateral offset (left positive). Before the start
    /// and after the end the end segments are extended, so progress keeps counting.
    pub fn project_window(&self, p: P2, s_lo: f64, s_hi: f64) -> (f64, f64) {
        if self.pts.len() < 2 {
            return (0.0, 0.0);
        }
        let n = self.pts.len() - 1;
        let (i0, i1) = (self.segment(s_lo), self.segment(s_hi));
        let mut best = (f64::INFINITY, 0.0, 0.0);
        for i in i0..=i1 {
            let (a, b) = (self.pts[i], self.pts[i + 1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            let mut u = ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2;
            if i > 0 {
                u = u.max(0.0);
            }
            if i < n - 1 {
                u = u.min(1.0);
            }
            let (fx, fy) = (a[0] + u * dx, a[1] + u * dy);
            let d2 = (p[0] - fx).powi(2) + (p[1] - fy).powi(2);
            if d2 < best.0 {
                let len = len2.sqrt();
                let lat = (dx * (p[1] - a[1]) - dy * (p[0] - a[0])) / len;
                best = (d2, self.s[i] + u * len, lat);
            }
        }
        (best.1, best.2)
    }

    pub fn project(&self, p: P2) -> (f64, f64) {
        self.project_window(p, f64::NEG_INFINITY, f64::INFINITY)
    }

    /// The path extended straight by `extra` metres past its end.
    pub fn extended(&self, extra: f64) -> Path {
        if self.pts.len() < 2 {
            return self.clone();
        }
        let end = self.pose_at(self.length());
        let mut pts = self.pts.clone();
        pts.push([end.x + extra * end.heading.cos(), end.y + extra * end.heading.sin()]);
        Path::new(&pts)
    }

    /// How far along the segment `ab` it first crosses this path (m from `a`), if it does.
    pub fn crossed_by(&self, a: P2, b: P2) -> Option<f64> {
        self.pts
            .windows(2)
            .find_map(|w| segment_intersection(a, b, w[0], w[1]))
            .map(|(u, _)| u * dist(a, b))
    }

    /// Curvature magnitude at each point, from the turning of its neighbours (1/m).
    pub fn curvatures(&self) -> Vec<f64> {
        let n = self.pts.len();
        (0..n)
            .map(|i| {
                if i == 0 || i + 1 >= n {
                    return 0.0;
                }
                let h0 = heading(self.pts[i - 1], self.pts[i]);
                let h1 = heading(self.pts[i], self.pts[i + 1]);
                let ds = 0.5 * (self.s[i + 1] - self.s[i - 1]);
                tisa_core::se2::wrap_angle(h1 - h0).abs() / ds.max(1e-6)
            })
            .collect()
    }
}

pub fn dist(a: P2, b: P2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

pub fn heading(a: P2, b: P2) -> f64 {
    (b[1] - a[1]).atan2(b[0] - a[0])
}

/// The polyline offset sideways by `d` (left positive), using the mean normal at inner points.
pub fn offset_polyline(pts: &[P2], d: f64) -> Vec<P2> {
    let n = pts.len();
    if n < 2 {
        return pts.to_vec();
    }
    (0..n)
        .map(|i| {
            let h = if i == 0 {
                heading(pts[0], pts[1])
            } else if i == n - 1 {
                heading(pts[n - 2], pts[n - 1])
            } else {
                let (h0, h1) = (heading(pts[i - 1], pts[i]), heading(pts[i], pts[i + 1]));
                h0 + 0.5 * tisa_core::se2::wrap_angle(h1 - h0)
            };
            // Scale so that the offset lines stay parallel at a bend (miter).
            let half_turn = if i == 0 || i == n - 1 {
                0.0
            } else {
                0.5 * tisa_core::se2::wrap_angle(heading(pts[i], pts[i + 1]) - heading(pts[i - 1], pts[i]))
            };
            let k = d / half_turn.cos().max(0.3);
            [pts[i][0] - k * h.sin(), pts[i][1] + k * h.cos()]
        })
        .collect()
}

/// Even-odd point-in-polygon.
pub fn point_in_polygon(p: P2, poly: &[P2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Intersection of segments ab and cd: the parameters (u on ab, w on cd), endpoints included.
pub fn segment_intersection(a: P2, b: P2, c: P2, d: P2) -> Option<(f64, f64)> {
    let r = [b[0] - a[0], b[1] - a[1]];
    let s = [d[0] - c[0], d[1] - c[1]];
    let den = r[0] * s[1] - r[1] * s[0];
    if den.abs() < 1e-12 {
        return None;
    }
    let q = [c[0] - a[0], c[1] - a[1]];
    let u = (q[0] * s[1] - q[1] * s[0]) / den;
    let w = (q[0] * r[1] - q[1] * r[0]) / den;
    let eps = 1e-9;
    ((-eps..=1.0 + eps).contains(&u) && (-eps..=1.0 + eps).contains(&w)).then_some((u, w))
}

/// Corners of an oriented box (centre pose), counter-clockwise from front-left.
pub fn box_corners(center: &Pose2, length: f64, width: f64) -> [P2; 4] {
    let (s, c) = center.heading.sin_cos();
    let (hl, hw) = (0.5 * length, 0.5 * width);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)].map(|(x, y)| [center.x + c * x - s * y, center.y + s * x + c * y])
}

/// Separating-axis overlap test of two convex quadrilaterals.
pub fn quads_overlap(a: &[P2; 4], b: &[P2; 4]) -> bool {
    for poly in [a, b] {
        for i in 0..4 {
            let (p, q) = (poly[i], poly[(i + 1) % 4]);
            let axis = [q[1] - p[1], p[0] - q[0]];
            let proj = |pts: &[P2; 4]| {
                pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    let d = v[0] * axis[0] + v[1] * axis[1];
                    (lo.min(d), hi.max(d))
                })
            };
            let (a0, a1) = proj(a);
            let (b0, b1) = proj(b);
            if a1 < b0 || b1 < a0 {
                return false;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn path_pose_and_projection() {
        let p = Path::new(&[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]);
        assert_eq!(p.length(), 20.0);
        let q = p.pose_at(15.0);
        assert!((q.x - 10.0).abs() < 1e-12 && (q.y - 5.0).abs() < 1e-12);
        let (s, lat) = p.project([5.0, 1.0]);
        assert!((s - 5.0).abs() < 1e-12 && (lat - 1.0).abs() < 1e-12);
        // Past the end, progress keeps counting along the last segment.
        let (s, _) = p.project([10.0, 13.0]);
        assert!((s - 23.0).abs() < 1e-12);
    }

    #[test]
    fn polygons_and_boxes() {
        let sq = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]];
        assert!(point_in_polygon([1.0, 1.0], &sq));
        assert!(!point_in_polygon([3.0, 1.0], &sq));
        let a = box_corners(&Pose2::new(0.0, 0.0, 0.0), 4.0, 2.0);
        let b = box_corners(&Pose2::new(3.9, 0.0, 0.7), 4.0, 2.0);
        let c = box_corners(&Pose2::new(0.0, 3.1, 0.0), 4.0, 2.0);
        assert!(quads_overlap(&a, &b));
        assert!(!quads_overlap(&a, &c));
        let off = offset_polyline(&[[0.0, 0.0], [10.0, 0.0]], 1.5);
        assert_eq!(off, vec![[0.0, 1.5], [10.0, 1.5]]);
        assert!(segment_intersection([0.0, 0.0], [2.0, 2.0], [0.0, 2.0], [2.0, 0.0]).is_some());
    }
}
