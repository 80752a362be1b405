//! The learning-rate schedule of paper §IV-B: linear warm-up, then cosine annealing to a floor.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CosineSchedule {
    pub peak: f64,
    pub floor: f64,
    pub warmup_steps: usize,
    pub total_steps: usize,
}

impl CosineSchedule {
    /// Warm-up of `warmup_epochs` epochs of `steps_per_epoch`, capped at `max_fraction` of the run.
    pub fn new(
        peak: f64,
        floor: f64,
        total_steps: usize,
        warmup_epochs: f64,
        steps_per_epoch: f64,
        max_fraction: f64,
    ) -> Self {
        let by_epochs = (warmup_epochs * steps_per_epoch).round().max(0.0) as usize;
        let cap = (max_fraction * total_steps as f64).floor() as usize;
        Self {
            peak,
            floor,
            warmup_steps: by_epochs.min(cap),
            total_steps,
        }
    }

    /// The learning rate of optimiser step `step` (0-based).
    pub fn lr(&self, step: usize) -> f64 {
        if step < self.warmup_steps {
            return self.peak * (step + 1) as f64 / self.warmup_steps as f64;
        }
        let span = self.total_steps.saturating_sub(self.warmup_steps).max(1) as f64;
        let progress = ((step - self.warmup_steps) as f64 / span).min(1.0);
        self.floor + 0.5 * (self.peak - self.floor) * (1.0 + (std::f64::consts::PI * progress).cos())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_to_the_floor() {
        let s = CosineSchedule::new(6e-4, 1e-6, 100, 5.0, 2.0, 0.5);
        assert_eq!(s.warmup_steps, 10);
        assert!((s.lr(0) - 6e-5).abs() < 1e-15);
        assert!((s.lr(9) - 6e-4).abs() < 1e-15);
        assert!((s.lr(10) - 6e-4).abs() < 1e-15);
        assert!((s.lr(55) - (1e-6 + 0.5 * (6e-4 - 1e-6))).abs() < 1e-12);
        assert!((s.lr(100) - 1e-6).abs() < 1e-15);
        assert!(s.lr(1000) >= 1e-6);
        for k in 10..99 {
            assert!(s.lr(k + 1) <= s.lr(k));
        }
        // The cap: 5 epochs of 100 steps is more than half of a 100-step run.
        assert_eq!(CosineSchedule::new(1.0, 0.0, 100, 5.0, 100.0, 0.1).warmup_steps, 10);
    }
}
