//! Rasters in the ego frame, laid out like `tisa_core::bev` (row 0 = far front, column 0 = far
//! left), with polygon filling and line stroking. Used for the map-segmentation target and for
//! the LiDAR's ground lookup.

use crate::geometry::{offset_polyline, P2};
use crate::scene::{LineType, Map};
use tisa_core::Pose2;

/// Dash pattern of dashed lane lines: `DASH_ON` metres painted every `DASH_PERIOD` metres.
pub const DASH_ON: f64 = 3.0;
pub const DASH_PERIOD: f64 = 9.0;
/// Painted line width (m).
pub const LINE_WIDTH: f64 = 0.15;

#[derive(Debug, Clone, PartialEq)]
pub struct EgoGrid {
    pub size: usize,
    pub resolution: f64,
    /// How far the grid's centre lies ahead of the ego (`BevConfig::center_ahead`).
    pub center_ahead: f64,
    pub data: Vec<u8>,
}

impl EgoGrid {
    /// A grid centred on the ego.
    pub fn new(size: usize, resolution: f64) -> EgoGrid {
        EgoGrid {
            size,
            resolution,
            center_ahead: 0.0,
            data: vec![0; size * size],
        }
    }

    /// A grid cell for cell over the model's BEV raster.
    pub fn aligned_with(bev: &tisa_core::BevConfig) -> EgoGrid {
        EgoGrid {
            center_ahead: bev.center_ahead,
            ..EgoGrid::new(bev.size, bev.resolution)
        }
    }

    pub fn range(&self) -> f64 {
        self.size as f64 * self.resolution / 2.0
    }

    /// The cell of an ego-frame position: the BEV raster's own layout, so the two align.
    ///
    /// The same arithmetic as `tisa_core::bev::grid_cell`, with `floor` replaced by a
    /// truncating cast behind the range checks (equal for every non-negative quotient, and a
    /// quotient is in range exactly when its floor is): without SSE4.1 `floor` is a library
    /// call, and the camera makes several of these per pixel. A test pins the equality.
    #[inline]
    pub fn cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let r = self.size as f64 * self.resolution / 2.0;
        let row = (r - (x - self.center_ahead)) / self.resolution;
        let col = (r - y) / self.resolution;
        let n = self.size as f64;
        (row >= 0.0 && row < n && col >= 0.0 && col < n).then_some((row as usize, col as usize))
    }

    /// A cell lookup for many positions, without divisions.
    pub fn finder(&self) -> CellFinder {
        let n = self.size as f64;
        CellFinder {
            ahead: self.center_ahead,
            half: n * self.resolution / 2.0,
            resolution: self.resolution,
            inverse: 1.0 / self.resolution,
            n,
            slack: (n + 1.0) * 1e-12,
        }
    }

    /// The value at an ego-frame position, 0 outside.
    pub fn at(&self, x: f64, y: f64) -> u8 {
        self.cell(x, y).map_or(0, |(r, c)| self.data[r * self.size + c])
    }

    /// Sets every cell whose centre is inside `poly` (ego frame, even-odd rule).
    pub fn fill_polygon(&mut self, poly: &[P2], value: u8) {
        if poly.len() < 3 {
            return;
        }
        let (r, res, n) = (self.range(), self.resolution, self.size);
        // The far front edge: rows count back from it, columns from the far left (at r).
        let top = r + self.center_ahead;
        let (xmin, xmax) = poly.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[0]), hi.max(p[0]))
        });
        let row_lo = ((top - xmax) / res - 0.5).ceil().max(0.0) as usize;
        let row_hi = ((top - xmin) / res - 0.5).floor().min(n as f64 - 1.0);
        if row_hi < 0.0 {
            return;
        }
        let mut ys = Vec::with_capacity(16);
        for row in row_lo..=(row_hi as usize) {
            let xc = top - (row as f64 + 0.5) * res;
            ys.clear();
            let mut j = poly.len() - 1;
            for i in 0..poly.len() {
                let (a, b) = (poly[i], poly[j]);
                if (a[0] > xc) != (b[0] > xc) {
                    ys.push(a[1] + (xc - a[0]) * (b[1] - a[1]) / (b[0] - a[0]));
                }
                j = i;
            }
            ys.sort_by(|a, b| a.total_cmp(b));
            for pair in ys.chunks_exact(2) {
                let c_lo = ((r - pair[1]) / res - 0.5).ceil().max(0.0);
                let c_hi = ((r - pair[0]) / res - 0.5).floor().min(n as f64 - 1.0);
                if c_hi < c_lo {
                    continue;
                }
                let base = row * n;
                self.data[base + c_lo as usize..=base + c_hi as usize].fill(value);
            }
        }
    }

    /// Paints a polyline (ego frame) `width` wide; `dashed` uses the lane-line dash pattern
    /// measured from the polyline's start.
    pub fn stroke(&mut self, pts: &[P2], width: f64, dashed: bool, value: u8) {
        let step = (self.resolution * 0.5).min(width.max(0.05));
        let find = self.finder();
        let mut s0 = 0.0;
        let r = self.range() + 1.0;
        let ahead = self.center_ahead;
        for w in pts.windows(2) {
            let (a, b) = (w[0], w[1]);
            let len = crate::geometry::dist(a, b);
            let (ax, bx) = (a[0] - ahead, b[0] - ahead);
            let outside = (ax.abs() > r && bx.abs() > r && ax.signum() == bx.signum())
                || (a[1].abs() > r && b[1].abs() > r && a[1].signum() == b[1].signum());
            if len < 1e-9 || outside {
                s0 += len;
                continue;
            }
            let (ux, uy) = ((b[0] - a[0]) / len, (b[1] - a[1]) / len);
            let n_along = (len / step).ceil() as usize;
            let n_across = ((width / step).round() as usize).max(1);
            for k in 0..n_along {
                let t = k as f64 * step;
                if dashed && (s0 + t).rem_euclid(DASH_PERIOD) >= DASH_ON {
                    continue;
                }
                for m in 0..n_across {
                    let off = (m as f64 + 0.5) / n_across as f64 * width - width / 2.0;
                    let (x, y) = (a[0] + ux * t - uy * off, a[1] + uy * t + ux * off);
                    if let Some((row, col)) = find.cell(x, y) {
                        self.data[row * self.size + col] = value;
                    }
                }
            }
            s0 += len;
        }
    }
}

/// [`EgoGrid::cell`] with the divisions by the resolution turned into multiplications by its
/// inverse. The product differs from the quotient by a few units in the last place, which only
/// matters within that much of a cell edge; there the division decides, so the cell is always
/// the one `EgoGrid::cell` gives (a test pins it).
#[derive(Debug, Clone, Copy)]
pub struct CellFinder {
    /// The grid centre's offset ahead of the ego, and its half side.
    ahead: f64,
    half: f64,
    resolution: f64,
    inverse: f64,
    n: f64,
    /// Far above the product's error (≈ 3.4e-16 · quotient) over the whole grid.
    slack: f64,
}

impl CellFinder {
    /// The index along one axis of the offset `a` from the grid's far edge.
    #[inline]
    fn index(&self, a: f64) -> Option<usize> {
        let q = a * self.inverse;
        // Also rejects NaN; the quotient is outside too, as it is within rounding of q.
        if !(q > -0.5 && q < self.n + 0.5) {
            return None;
        }
        let whole = q as i64; // truncates; q is small here
        let frac = q - whole as f64;
        if frac.abs() < self.slack || frac > 1.0 - self.slack {
            let q = a / self.resolution;
            return (q >= 0.0 && q < self.n).then_some(q as usize);
        }
        // Not near an edge: the quotient is on the same side of every integer as q.
        (q >= 0.0 && (whole as f64) < self.n).then_some(whole as usize)
    }

    #[inline]
    pub fn cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let row = self.index(self.half - (x - self.ahead));
        let col = self.index(self.half - y);
        row.zip(col)
    }
}

/// The painted lines of a map (world frame): each lane's edges with their line types.
pub fn lane_lines(map: &Map) -> Vec<(Vec<P2>, LineType)> {
    let mut out = vec![];
    for l in &map.lanes {
        if l.left_line != LineType::None {
            out.push((offset_polyline(&l.centerline, l.width / 2.0), l.left_line));
        }
        if l.right_line != LineType::None {
            out.push((offset_polyline(&l.centerline, -l.width / 2.0), l.right_line));
        }
    }
    out
}

/// Points mapped from the world into the frame of `ego`.
pub fn to_ego(ego: &Pose2, pts: &[P2]) -> Vec<P2> {
    let (s, c) = ego.heading.sin_cos();
    pts.iter()
        .map(|p| {
            let (dx, dy) = (p[0] - ego.x, p[1] - ego.y);
            [c * dx + s * dy, -s * dx + c * dy]
        })
        .collect()
}

/// Class values of the ground grid.
pub const GROUND_OFFROAD: u8 = 0;
pub const GROUND_ROAD: u8 = 1;
pub const GROUND_MARKING: u8 = 2;
pub const GROUND_CROSSWALK: u8 = 3;

/// The ground around the ego: drivable area, painted lines and crosswalks.
pub fn ground_grid(map: &Map, ego: &Pose2, size: usize, resolution: f64) -> EgoGrid {
    let mut g = EgoGrid::new(size, resolution);
    for poly in &map.drivable {
        g.fill_polygon(&to_ego(ego, poly), GROUND_ROAD);
    }
    for poly in &map.crosswalks {
        g.fill_polygon(&to_ego(ego, poly), GROUND_CROSSWALK);
    }
    for (line, kind) in lane_lines(map) {
        g.stroke(
            &to_ego(ego, &line),
            LINE_WIDTH,
            kind == LineType::Dashed,
            GROUND_MARKING,
        );
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fill_matches_cell_centres() {
        let mut g = EgoGrid::new(8, 1.0);
        // x ∈ [0, 2], y ∈ [-1, 1]: rows 2..3 (x centres 1.5, 0.5), cols 3..4.
        g.fill_polygon(&[[0.0, -1.0], [2.0, -1.0], [2.0, 1.0], [0.0, 1.0]], 1);
        let set: Vec<(usize, usize)> = (0..64).filter(|i| g.data[*i] == 1).map(|i| (i / 8, i % 8)).collect();
        assert_eq!(set, vec![(2, 3), (2, 4), (3, 3), (3, 4)]);
        assert_eq!(g.at(1.5, 0.5), 1);
        assert_eq!(g.at(-1.5, 0.5), 0);
    }

    #[test]
    fn cell_agrees_with_the_bev_layout() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for (size, res) in [(960, 0.1), (800, 0.1), (7, 0.3), (256, 0.25)] {
            let g = EgoGrid::new(size, res);
            let r = g.range();
            // Random points, and points on and next to every cell boundary of a few lines.
            let mut pts: Vec<(f64, f64)> = (0..20_000)
                .map(|_| (rng.random_range(-1.2 * r..1.2 * r), rng.random_range(-1.2 * r..1.2 * r)))
                .collect();
            for k in 0..=size {
                let b = r - k as f64 * res;
                for e in [-1e-12, 0.0, 1e-12] {
                    pts.push((b + e, 0.3 * b));
                    pts.push((0.7 * b, b + e));
                }
            }
            pts.extend([(-0.0, 0.0), (f64::NAN, 0.0), (0.0, f64::INFINITY)]);
            let finder = g.finder();
            for &(x, y) in &pts {
                let want = tisa_core::bev::grid_cell(size, res, x, y);
                assert_eq!(g.cell(x, y), want, "{x} {y}");
                assert_eq!(finder.cell(x, y), want, "finder: {x} {y}");
            }
            // A grid aligned with a BEV centred ahead of the ego finds the BEV's own cells.
            let bev = tisa_core::BevConfig {
                size,
                resolution: res,
                center_ahead: r / 4.0,
                ..Default::default()
            };
            let (g, ahead) = (EgoGrid::aligned_with(&bev), r / 4.0);
            let finder = g.finder();
            for (x, y) in pts.into_iter().map(|(x, y)| (x + ahead, y)) {
                assert_eq!(g.cell(x, y), bev.cell(x, y), "{x} {y}");
                assert_eq!(finder.cell(x, y), bev.cell(x, y), "finder: {x} {y}");
            }
        }
    }

    #[test]
    fn a_grid_centred_ahead_fills_and_strokes_where_its_cells_are() {
        let bev = tisa_core::BevConfig {
            size: 8,
            resolution: 1.0,
            center_ahead: 2.0,
            ..Default::default()
        };
        let mut g = EgoGrid::aligned_with(&bev);
        // x ∈ [4, 6], y ∈ [-1, 1]: the first two rows (x centres 5.5, 4.5), cols 3..4.
        g.fill_polygon(&[[4.0, -1.0], [6.0, -1.0], [6.0, 1.0], [4.0, 1.0]], 1);
        let set: Vec<(usize, usize)> = (0..64).filter(|i| g.data[*i] == 1).map(|i| (i / 8, i % 8)).collect();
        assert_eq!(set, vec![(0, 3), (0, 4), (1, 3), (1, 4)]);
        // A line 7–9 m ahead is off the grid; one from 3 m behind to 5 m ahead is on it to its end.
        g.stroke(&[[7.0, 2.5], [9.0, 2.5]], 0.5, false, 2);
        assert!(!g.data.contains(&2));
        g.stroke(&[[-3.0, 2.5], [5.0, 2.5]], 0.5, false, 2);
        assert_eq!(g.at(-1.5, 2.5), 2);
        assert_eq!(g.at(4.5, 2.5), 2);
        assert_eq!(g.at(-2.5, 2.5), 0);
    }

    #[test]
    fn dashed_lines_have_gaps() {
        let mut g = EgoGrid::new(200, 0.1);
        g.stroke(&[[-9.0, 0.0], [9.0, 0.0]], 0.1, true, 2);
        assert_eq!(g.at(-7.5, 0.0), 2); // 1.5 m from the start: painted
        assert_eq!(g.at(-3.0, 0.0), 0); // 6 m: gap
        assert_eq!(g.at(1.0, 0.0), 2); // 10 m: painted again
    }
}
