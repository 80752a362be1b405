//! How a driver chooses its speed: the IDM's car-following and MOBIL's lane-change parameters,
//! the deceleration that stops at a line, and the speed caps along a path (limits and curves).

use crate::geometry::Path;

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

impl Idm {
    /// The IDM acceleration at speed `v` towards desired speed `v0`, behind obstacles given as
    /// (bumper gap, obstacle speed along the path).
    pub fn accel(&self, v: f64, v0: f64, obstacles: &[(f64, f64)]) -> f64 {
        let free = if v0 > 0.1 { 1.0 - (v / v0).powi(4) } else { -1.0 };
        let mut interaction: f64 = 0.0;
        for &(gap, vl) in obstacles {
            let dv = v - vl;
            let s_star = self.min_gap
                + (v * self.headway + v * dv / (2.0 * (self.max_accel * self.comfort_decel).sqrt())).max(0.0);
            interaction = interaction.max((s_star / gap.max(0.2)).powi(2));
        }
        self.max_accel * (free - interaction)
    }
}

/// MOBIL lane-change parameters (Kesting, Treiber, Helbing 2007).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChange {
    /// Weight of the new follower's loss against one's own gain.
    pub politeness: f64,
    /// Acceleration gain (m/s²) that makes a change worth it.
    pub threshold: f64,
    /// The most the new follower may have to brake (m/s²).
    pub safe_decel: f64,
}

impl Default for LaneChange {
    fn default() -> Self {
        LaneChange {
            politeness: 0.3,
            threshold: 0.2,
            safe_decel: 2.0,
        }
    }
}

/// Comfortable lateral acceleration used to slow down for curves (m/s²).
const CURVE_LAT_ACCEL: f64 = 1.8;

/// The hardest a vehicle brakes (m/s²).
pub(super) const MAX_BRAKE: f64 = 7.0;

/// The acceleration that stops a vehicle at speed `v` before a line `gap` m ahead of its
/// front bumper: nothing while the stop needs less than 40 % of `comfort`, then the constant
/// deceleration that stops it half a metre short (a little more, so it settles), and a slow
/// creep over the last metres.
pub fn stop_accel(v: f64, gap: f64, comfort: f64) -> f64 {
    let room = gap - 0.5;
    let mut a = f64::INFINITY;
    if room <= 0.05 {
        a = if v > 0.05 { -MAX_BRAKE } else { 0.0 };
    } else {
        let need = v * v / (2.0 * room);
        if need >= 0.4 * comfort {
            a = -(1.15 * need).min(MAX_BRAKE);
        }
        if room < 2.5 {
            a = a.min(0.5 * (room - 0.1) - v);
        }
    }
    a
}

/// The speed cap at each point of `path`: the limit there times the driver's speed factor,
/// and no faster than a comfortable lateral acceleration in curves.
pub(super) fn speed_caps(path: &Path, limits: &[f64], idm: &Idm) -> Vec<f64> {
    let curv = path.curvatures();
    let last = limits.last().copied().unwrap_or(10.0);
    curv.iter()
        .enumerate()
        .map(|(i, k)| {
            let lim = limits.get(i).copied().unwrap_or(last);
            (lim * idm.speed_factor).min((CURVE_LAT_ACCEL / k.max(1e-6)).sqrt())
        })
        .collect()
}
