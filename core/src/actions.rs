//! The discrete action vocabulary: 128 acceleration bins × 64 yaw-rate bins.
//!
//! Bin values are evenly spaced with both range ends included (so the extremes of the range are
//! actions). The joint index is `i_accel · 64 + i_yaw`. The bin values travel in the manifest so
//! that the server decodes exactly what the trainer encoded.

use crate::kinematics::Action;
use serde::{Deserialize, Serialize};

pub const ACCEL_BINS: usize = 128;
pub const YAW_RATE_BINS: usize = 64;
pub const JOINT_ACTIONS: usize = ACCEL_BINS * YAW_RATE_BINS;
pub const ACCEL_RANGE: (f64, f64) = (-12.5, 12.5);
pub const YAW_RATE_RANGE: (f64, f64) = (-1.5, 1.5);

/// A joint action index in `0..8192`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct ActionIndex(pub u16);

impl ActionIndex {
    pub fn from_bins(i_accel: usize, i_yaw: usize) -> Self {
        debug_assert!(i_accel < ACCEL_BINS && i_yaw < YAW_RATE_BINS);
        ActionIndex((i_accel * YAW_RATE_BINS + i_yaw) as u16)
    }

    /// `None` when the index is outside the vocabulary.
    pub fn new(joint: usize) -> Option<Self> {
        (joint < JOINT_ACTIONS).then_some(ActionIndex(joint as u16))
    }

    pub fn accel_bin(self) -> usize {
        self.0 as usize / YAW_RATE_BINS
    }

    pub fn yaw_bin(self) -> usize {
        self.0 as usize % YAW_RATE_BINS
    }

    pub fn joint(self) -> usize {
        self.0 as usize
    }
}

/// The bin values of both axes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionBins {
    pub accel: Vec<f64>,
    pub yaw_rate: Vec<f64>,
}

fn linspace(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n).map(|i| lo + (hi - lo) * i as f64 / (n - 1) as f64).collect()
}

impl Default for ActionBins {
    fn default() -> Self {
        Self {
            accel: linspace(ACCEL_RANGE.0, ACCEL_RANGE.1, ACCEL_BINS),
            yaw_rate: linspace(YAW_RATE_RANGE.0, YAW_RATE_RANGE.1, YAW_RATE_BINS),
        }
    }
}

impl ActionBins {
    pub fn action(&self, index: ActionIndex) -> Action {
        Action {
            accel: self.accel[index.accel_bin()],
            yaw_rate: self.yaw_rate[index.yaw_bin()],
        }
    }

    pub fn accel_step(&self) -> f64 {
        self.accel[1] - self.accel[0]
    }

    pub fn yaw_step(&self) -> f64 {
        self.yaw_rate[1] - self.yaw_rate[0]
    }

    /// The nearest acceleration bin to `a` (clamped to the range).
    pub fn nearest_accel(&self, a: f64) -> usize {
        nearest(&self.accel, a)
    }

    /// The nearest yaw-rate bin to `w` (clamped to the range).
    pub fn nearest_yaw(&self, w: f64) -> usize {
        nearest(&self.yaw_rate, w)
    }

    /// Checks that the bins have the vocabulary's sizes and are strictly increasing.
    pub fn validate(&self) -> Result<(), String> {
        if self.accel.len() != ACCEL_BINS || self.yaw_rate.len() != YAW_RATE_BINS {
            return Err(format!(
                "expected {ACCEL_BINS} acceleration and {YAW_RATE_BINS} yaw-rate bins, got {} and {}",
                self.accel.len(),
                self.yaw_rate.len()
            ));
        }
        for (name, v) in [("accel", &self.accel), ("yaw_rate", &self.yaw_rate)] {
            if v.windows(2).any(|w| w[1] <= w[0] || w[1].is_nan()) || v.iter().any(|x| !x.is_finite()) {
                return Err(format!("{name} bins must be finite and strictly increasing"));
            }
        }
        Ok(())
    }
}

fn nearest(bins: &[f64], x: f64) -> usize {
    let lo = bins[0];
    let step = bins[1] - bins[0];
    let i = ((x - lo) / step).round();
    if i.is_nan() {
        return 0;
    }
    i.clamp(0.0, (bins.len() - 1) as f64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_index_round_trips_for_all_8192() {
        for j in 0..JOINT_ACTIONS {
            let a = ActionIndex::new(j).unwrap();
            assert_eq!(ActionIndex::from_bins(a.accel_bin(), a.yaw_bin()), a);
            assert_eq!(a.joint(), j);
        }
        assert!(ActionIndex::new(JOINT_ACTIONS).is_none());
    }

    #[test]
    fn bins_span_the_range() {
        let b = ActionBins::default();
        b.validate().unwrap();
        assert_eq!(b.accel[0], -12.5);
        assert_eq!(b.accel[127], 12.5);
        assert_eq!(b.yaw_rate[0], -1.5);
        assert_eq!(b.yaw_rate[63], 1.5);
        assert_eq!(b.nearest_accel(100.0), 127);
        assert_eq!(b.nearest_yaw(b.yaw_rate[17] + 1e-3), 17);
    }
}
