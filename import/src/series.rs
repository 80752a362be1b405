//! Timestamped planar poses → the scenes' regular 0.1 s grid, and velocities and
//! accelerations by Savitzky–Golay differentiation of the gridded positions.

use tisa_core::se2::wrap_angle;
use tisa_core::Pose2;
use tisa_scenes::savgol::savgol_filter;

/// A regular time grid: step k is at `start_ns + k · dt_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Grid {
    pub start_ns: i64,
    pub dt_ns: i64,
    pub steps: usize,
}

/// How far outside its first and last sample a series still answers (with the end sample):
/// sensor timestamps jitter by a few milliseconds around the nominal 10 Hz.
pub const EDGE_TOLERANCE_NS: i64 = 10_000_000;

impl Grid {
    /// The grid of step `dt_ns` from `start_ns` through `end_ns` (within the edge tolerance).
    pub fn spanning(start_ns: i64, end_ns: i64, dt_ns: i64) -> Grid {
        let span = (end_ns - start_ns + EDGE_TOLERANCE_NS).max(0);
        Grid {
            start_ns,
            dt_ns,
            steps: (span / dt_ns) as usize + 1,
        }
    }

    pub fn time(&self, k: usize) -> i64 {
        self.start_ns + k as i64 * self.dt_ns
    }

    pub fn dt(&self) -> f64 {
        self.dt_ns as f64 * 1e-9
    }
}

/// Poses sorted by time, headings unwrapped so that interpolation never crosses ±π the long way.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSeries {
    times: Vec<i64>,
    poses: Vec<Pose2>,
}

impl PoseSeries {
    /// Sorts the samples; two samples at one timestamp must agree (they are then one).
    pub fn new(mut samples: Vec<(i64, Pose2)>) -> Result<PoseSeries, String> {
        samples.sort_by_key(|s| s.0);
        let mut times: Vec<i64> = Vec::with_capacity(samples.len());
        let mut poses: Vec<Pose2> = Vec::with_capacity(samples.len());
        for (t, p) in samples {
            if !(p.x.is_finite() && p.y.is_finite() && p.heading.is_finite()) {
                return Err(format!("pose at {t} ns is not finite"));
            }
            if let (Some(&last_t), Some(last)) = (times.last(), poses.last()) {
                if last_t == t {
                    if last.distance(&p) > 1e-6 {
                        return Err(format!("two different poses at {t} ns"));
                    }
                    continue;
                }
                let heading = last.heading + wrap_angle(p.heading - last.heading);
                times.push(t);
                poses.push(Pose2::new(p.x, p.y, heading));
            } else {
                times.push(t);
                poses.push(p);
            }
        }
        Ok(PoseSeries { times, poses })
    }

    /// The pose at `t` by linear interpolation between the samples around it; `None` outside
    /// the series or where those samples are more than `max_gap_ns` apart. The heading is
    /// unwrapped (continuous along the series).
    pub fn at(&self, t: i64, max_gap_ns: i64) -> Option<Pose2> {
        let (first, last) = (*self.times.first()?, *self.times.last()?);
        if t <= first {
            return (first - t <= EDGE_TOLERANCE_NS).then_some(self.poses[0]);
        }
        if t >= last {
            return (t - last <= EDGE_TOLERANCE_NS).then(|| *self.poses.last().unwrap_or(&self.poses[0]));
        }
        let i = self.times.partition_point(|&s| s <= t);
        let (t0, t1) = (self.times[i - 1], self.times[i]);
        if t0 == t {
            return Some(self.poses[i - 1]);
        }
        if t1 - t0 > max_gap_ns {
            return None;
        }
        let u = (t - t0) as f64 / (t1 - t0) as f64;
        let (a, b) = (self.poses[i - 1], self.poses[i]);
        Some(Pose2::new(
            a.x + u * (b.x - a.x),
            a.y + u * (b.y - a.y),
            a.heading + u * (b.heading - a.heading),
        ))
    }

    /// The runs of consecutive grid steps where the series answers: (first step, poses).
    pub fn on_grid(&self, grid: &Grid, max_gap_ns: i64) -> Vec<(usize, Vec<Pose2>)> {
        let mut runs: Vec<(usize, Vec<Pose2>)> = Vec::new();
        let mut open = false;
        for k in 0..grid.steps {
            match self.at(grid.time(k), max_gap_ns) {
                Some(p) => {
                    match runs.last_mut() {
                        Some((_, poses)) if open => poses.push(p),
                        _ => runs.push((k, vec![p])),
                    }
                    open = true;
                }
                None => open = false,
            }
        }
        runs
    }
}

/// The `deriv`-th time derivative of `values` sampled every `dt` seconds: a Savitzky–Golay
/// fit of order 2 over `window` samples (shrunk to the largest odd window the run allows),
/// plain differences for runs of 2, zero for a single sample.
pub fn derivative(values: &[f64], dt: f64, window: usize, deriv: usize) -> Vec<f64> {
    let n = values.len();
    let w = window.min(if n.is_multiple_of(2) { n.saturating_sub(1) } else { n });
    if w >= 3 && deriv <= 2 {
        return savgol_filter(values, w, 2, deriv, dt);
    }
    match (n, deriv) {
        (2, 1) => vec![(values[1] - values[0]) / dt; 2],
        _ => vec![0.0; n],
    }
}

/// World-frame velocities and accelerations of consecutive poses `dt` apart.
pub fn kinematics(poses: &[Pose2], dt: f64, window: usize) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let xs: Vec<f64> = poses.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = poses.iter().map(|p| p.y).collect();
    let zip = |a: Vec<f64>, b: Vec<f64>| a.into_iter().zip(b).map(|(a, b)| [a, b]).collect::<Vec<_>>();
    let v = zip(derivative(&xs, dt, window, 1), derivative(&ys, dt, window, 1));
    let a = zip(derivative(&xs, dt, window, 2), derivative(&ys, dt, window, 2));
    (v, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_runs_and_headings_across_pi() {
        const MS: i64 = 1_000_000;
        let s = PoseSeries::new(vec![
            (200 * MS, Pose2::new(2.0, 0.0, 3.1)),
            (0, Pose2::new(0.0, 0.0, 3.0)),
            (400 * MS, Pose2::new(4.0, 0.0, -3.1)),
        ])
        .unwrap();
        let p = s.at(300 * MS, 1000 * MS).unwrap();
        assert!((p.x - 3.0).abs() < 1e-12);
        // 3.1 → −3.1 is a turn of +0.083 rad through π, not −6.2 rad.
        assert!((p.heading - (3.1 + 0.5 * (std::f64::consts::TAU - 6.2))).abs() < 1e-12);
        assert!(s.at(300 * MS, 100 * MS).is_none(), "gap wider than allowed");
        // Within the edge tolerance the end sample answers; beyond it nothing does.
        assert_eq!(s.at(405 * MS, 1000 * MS).map(|p| p.x), Some(4.0));
        let grid = Grid {
            start_ns: -100 * MS,
            dt_ns: 100 * MS,
            steps: 7,
        };
        let runs = s.on_grid(&grid, 1000 * MS);
        assert_eq!(runs.len(), 1);
        assert_eq!((runs[0].0, runs[0].1.len()), (1, 5));
        // With every pair of samples farther apart than the gap allowed, only the samples answer.
        let lone = s.on_grid(&grid, 150 * MS);
        assert_eq!(
            lone.iter().map(|r| (r.0, r.1.len())).collect::<Vec<_>>(),
            vec![(1, 1), (3, 1), (5, 1)]
        );
        assert!(PoseSeries::new(vec![(0, Pose2::default()), (0, Pose2::new(1.0, 0.0, 0.0))]).is_err());
    }

    #[test]
    fn derivatives_of_a_parabola_are_exact() {
        let dt = 0.1;
        let x: Vec<f64> = (0..30).map(|k| 1.5 * (k as f64 * dt).powi(2)).collect();
        let v = derivative(&x, dt, 11, 1);
        let a = derivative(&x, dt, 11, 2);
        for k in 0..30 {
            assert!((v[k] - 3.0 * k as f64 * dt).abs() < 1e-9, "{k}: {}", v[k]);
            assert!((a[k] - 3.0).abs() < 1e-9);
        }
        assert_eq!(derivative(&[1.0, 2.0], 0.5, 11, 1), vec![2.0, 2.0]);
        assert_eq!(derivative(&[1.0], 0.5, 11, 1), vec![0.0]);
        assert_eq!(derivative(&x[..4], dt, 11, 1).len(), 4);
    }

    #[test]
    fn the_grid_spans_jittered_ends() {
        let g = Grid::spanning(0, 15_599_000_000, 100_000_000);
        assert_eq!(g.steps, 157);
    }
}
