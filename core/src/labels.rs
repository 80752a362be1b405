//! Label inference (paper §III): the discrete actions that reproduce a ground-truth trajectory.
//!
//! For each step k, from the current *reconstructed* state, the chosen action is the one that,
//! held for a horizon of up to 3 steps, minimises the squared L2 distance between the
//! rolled-out positions and the GT positions k+1..k+3 (step j of the horizon weighted by
//! `horizon_decay`^j: equal weights let a held action lead a ramping yaw rate and drift, see the
//! tests). The reconstructed state is then advanced
//! with it, and the reconstructed trajectory replaces the GT.
//!
//! Two refinements keep this exact and fast:
//! - When some action reproduces the next GT pose exactly (within `exact_tolerance`), that action
//!   is the answer: the GT is on the action grid at this step. This makes inference idempotent —
//!   labelling a trajectory the kinematic model produced gives back its actions.
//! - The 3-step cost is minimised by a hill climb over the 128 × 64 grid, started at the
//!   one-step analytic inverse of the model, instead of trying all 8192 actions.
//!
//! A segment is filtered when the reconstruction strays from the GT by more than
//! `max_position_error` at any step, or when the GT needs an action outside the bins' range.

use crate::actions::{ActionBins, ActionIndex, ACCEL_BINS, YAW_RATE_BINS};
use crate::kinematics::{step, EgoState};
use crate::se2::Pose2;
use serde::{Deserialize, Serialize};

const DECAY: f64 = 0.3;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelConfig {
    /// Steps over which a candidate action is held when it is compared with the GT.
    pub horizon: usize,
    /// Weight of step j+1 of the horizon relative to step j. 1 weighs the three steps equally;
    /// less keeps a held action from leading a ramping yaw rate or acceleration.
    pub horizon_decay: f64,
    pub dt: f64,
    /// A segment whose reconstruction is further than this from the GT (m) is filtered.
    pub max_position_error: f64,
    /// Position and heading tolerance under which a one-step match counts as exact.
    pub exact_tolerance: f64,
}

impl Default for LabelConfig {
    fn default() -> Self {
        Self {
            horizon: 3,
            horizon_decay: DECAY,
            dt: 0.5,
            max_position_error: 1.0,
            exact_tolerance: 1e-6,
        }
    }
}

/// Why a segment is filtered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterReason {
    /// The GT needs an acceleration or yaw rate outside the bins' range.
    ActionOutOfRange,
    /// The reconstruction strays further than the bound from the GT.
    ReconstructionError,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelResult {
    pub actions: Vec<ActionIndex>,
    /// The reconstructed states after each action, in the frame of t.
    pub reconstructed: Vec<EgoState>,
    /// Largest and mean position distance between reconstruction and GT (m).
    pub max_error: f64,
    pub mean_error: f64,
    pub filtered: Option<FilterReason>,
}

impl LabelResult {
    pub fn is_filtered(&self) -> bool {
        self.filtered.is_some()
    }
}

/// Summed squared distance of holding `action` for `gt.len()` steps from `state`.
fn held_cost(state: &EgoState, bins: &ActionBins, index: ActionIndex, gt: &[Pose2], dt: f64, decay: f64) -> f64 {
    let action = bins.action(index);
    let mut s = *state;
    let mut cost = 0.0;
    let mut weight = 1.0;
    for g in gt {
        s = step(&s, action, dt);
        cost += weight * ((s.x - g.x).powi(2) + (s.y - g.y).powi(2));
        weight *= decay;
    }
    cost
}

/// The continuous action that reaches `target` in one step from `state`, if the vehicle keeps
/// moving: inverse of the arc model (heading change = twice the chord angle).
fn one_step_inverse(state: &EgoState, target: &Pose2, dt: f64) -> (f64, f64) {
    let local = state.pose().relative(target);
    let chord = local.x.hypot(local.y);
    if chord < 1e-9 {
        // Not moving: brake as hard as needed to stop; the yaw rate is unobservable.
        let accel = if state.v > 0.0 { -2.0 * state.v / dt } else { 0.0 };
        return (accel, 0.0);
    }
    let half = local.y.atan2(local.x);
    let sinc = if half.abs() < 1e-4 {
        1.0 - half * half / 6.0
    } else {
        half.sin() / half
    };
    let distance = chord / sinc;
    let accel = 2.0 * (distance - state.v * dt) / (dt * dt);
    (accel, 2.0 * half / dt)
}

fn matches_exactly(state: &EgoState, bins: &ActionBins, index: ActionIndex, target: &Pose2, dt: f64, tol: f64) -> bool {
    let s = step(state, bins.action(index), dt);
    (s.x - target.x).abs() <= tol
        && (s.y - target.y).abs() <= tol
        && crate::se2::wrap_angle(s.heading - target.heading).abs() <= tol
}

/// Infers the action labels of `gt` (the future poses at k·dt, k = 1..T, in the frame of t) for
/// an ego starting at the origin with speed `initial_speed`.
pub fn infer_labels(gt: &[Pose2], initial_speed: f64, bins: &ActionBins, cfg: &LabelConfig) -> LabelResult {
    let dt = cfg.dt;
    let mut state = EgoState::initial(initial_speed);
    let mut actions = Vec::with_capacity(gt.len());
    let mut reconstructed = Vec::with_capacity(gt.len());
    let mut out_of_range = false;
    let a_hi = bins.accel[ACCEL_BINS - 1] + bins.accel_step();
    let (w_lo, w_hi) = (
        bins.yaw_rate[0] - bins.yaw_step(),
        bins.yaw_rate[YAW_RATE_BINS - 1] + bins.yaw_step(),
    );

    for k in 0..gt.len() {
        let target = &gt[k];
        let (a, w) = one_step_inverse(&state, target, dt);
        // The inverse is well-conditioned only when the step covers some distance: near a stop,
        // centimetres of GT noise mean huge yaw rates. A stop within the step also hides the
        // deceleration it needed, so only accelerations above the range count.
        let travel = target.distance(&state.pose());
        if !a.is_finite() || !w.is_finite() || (travel > 1.0 && (a > a_hi || w < w_lo || w > w_hi)) {
            out_of_range = true;
        }
        let (ia, iw) = (bins.nearest_accel(a), bins.nearest_yaw(w));

        let mut chosen = None;
        'exact: for da in -1i64..=1 {
            for dw in -1i64..=1 {
                let (i, j) = (ia as i64 + da, iw as i64 + dw);
                if i < 0 || j < 0 || i >= ACCEL_BINS as i64 || j >= YAW_RATE_BINS as i64 {
                    continue;
                }
                let idx = ActionIndex::from_bins(i as usize, j as usize);
                if matches_exactly(&state, bins, idx, target, dt, cfg.exact_tolerance) {
                    chosen = Some(idx);
                    break 'exact;
                }
            }
        }

        let chosen = chosen.unwrap_or_else(|| {
            let window = &gt[k..(k + cfg.horizon).min(gt.len())];
            hill_climb(&state, bins, ia, iw, window, dt, cfg.horizon_decay)
        });
        state = step(&state, bins.action(chosen), dt);
        actions.push(chosen);
        reconstructed.push(state);
    }

    let errors: Vec<f64> = reconstructed
        .iter()
        .zip(gt)
        .map(|(s, g)| s.pose().distance(g))
        .collect();
    let max_error = errors.iter().cloned().fold(0.0, f64::max);
    let mean_error = if errors.is_empty() {
        0.0
    } else {
        errors.iter().sum::<f64>() / errors.len() as f64
    };
    let filtered = if out_of_range {
        Some(FilterReason::ActionOutOfRange)
    } else if max_error > cfg.max_position_error {
        Some(FilterReason::ReconstructionError)
    } else {
        None
    };
    LabelResult {
        actions,
        reconstructed,
        max_error,
        mean_error,
        filtered,
    }
}

/// Greedy descent over the 8-neighbourhood of the action grid, first with a coarse stride, then
/// with stride 1. The held-action cost is smooth in both axes, so this finds the grid optimum
/// in a few dozen evaluations instead of 8192.
fn hill_climb(
    state: &EgoState,
    bins: &ActionBins,
    ia: usize,
    iw: usize,
    gt: &[Pose2],
    dt: f64,
    decay: f64,
) -> ActionIndex {
    let mut best = (ia as i64, iw as i64);
    let mut best_cost = held_cost(state, bins, ActionIndex::from_bins(ia, iw), gt, dt, decay);
    for stride in [4i64, 1] {
        loop {
            let mut improved = false;
            for da in -1i64..=1 {
                for dw in -1i64..=1 {
                    if da == 0 && dw == 0 {
                        continue;
                    }
                    let (i, j) = (best.0 + da * stride, best.1 + dw * stride);
                    if i < 0 || j < 0 || i >= ACCEL_BINS as i64 || j >= YAW_RATE_BINS as i64 {
                        continue;
                    }
                    let c = held_cost(
                        state,
                        bins,
                        ActionIndex::from_bins(i as usize, j as usize),
                        gt,
                        dt,
                        decay,
                    );
                    if c < best_cost {
                        best_cost = c;
                        best = (i, j);
                        improved = true;
                    }
                }
            }
            if !improved {
                break;
            }
        }
    }
    ActionIndex::from_bins(best.0 as usize, best.1 as usize)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kinematics::rollout;
    use proptest::prelude::*;

    fn poses(states: &[EgoState]) -> Vec<Pose2> {
        states.iter().map(|s| s.pose()).collect()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// On-grid actions come back exactly, with zero reconstruction error. Speeds stay above
        /// 1 m/s so that every action is observable (a stopped car's yaw rate is not).
        #[test]
        fn grid_actions_round_trip(v0 in 3.0..25.0f64, seq in proptest::collection::vec((0usize..128, 0usize..64), 8)) {
            let bins = ActionBins::default();
            let mut v = v0;
            let mut acts = Vec::new();
            for (ia, iw) in seq {
                // Keep the speed in [1, 40] m/s: pick the nearest admissible acceleration bin.
                let mut ia = ia;
                while v + bins.accel[ia] * 0.5 < 1.0 { ia += 1; }
                while v + bins.accel[ia] * 0.5 > 40.0 { ia -= 1; }
                v += bins.accel[ia] * 0.5;
                acts.push(ActionIndex::from_bins(ia, iw));
            }
            let cont: Vec<_> = acts.iter().map(|&a| bins.action(a)).collect();
            let states = rollout(&EgoState::initial(v0), &cont, 0.5);
            let r = infer_labels(&poses(&states), v0, &bins, &LabelConfig::default());
            prop_assert_eq!(&r.actions, &acts);
            prop_assert!(r.max_error == 0.0, "max error {}", r.max_error);
            prop_assert!(r.filtered.is_none());
        }

        /// Smooth off-grid trajectories (curvature and speed varying smoothly, within range)
        /// reconstruct closer than the filter's 1 m at every step, so they are never filtered.
        /// The grid is 0.197 m/s² × 0.048 rad/s, and the greedy choice of one action held over 3
        /// steps lags a ramping yaw rate. Seen over 3,000 cases with the default decay 0.3: at
        /// most 0.56 m; a later CI run found 0.80 m (v0 18.2 m/s accelerating at 1.8 m/s², the
        /// lateral-acceleration clamp bending the yaw rate as the speed grows; kept in
        /// `proptest-regressions/labels.txt`); with equal weights, 0.94 m.
        #[test]
        fn smooth_trajectories_reconstruct_closely(
            v0 in 0.0..20.0f64, a0 in -3.0..2.0f64, da in -0.5..0.5f64,
            k0 in -0.05..0.05f64, dk in -0.01..0.01f64,
        ) {
            // Dense integration of a unicycle at 1 ms, sampled every 0.5 s.
            let (mut x, mut y, mut th, mut v) = (0.0f64, 0.0f64, 0.0f64, v0);
            let mut gt = Vec::new();
            let h = 0.001;
            for i in 1..=4000 {
                let t = i as f64 * h;
                let a = a0 + da * t;
                // Keep the motion drivable: |yaw rate| ≤ 1 rad/s, |lateral acceleration| ≤ 8 m/s².
                let limit = (1.0 / v.max(1e-3)).min(8.0 / (v * v).max(1e-6));
                let kappa = (k0 + dk * t).clamp(-limit, limit);
                v = (v + a * h).max(0.0);
                th += v * kappa * h;
                x += v * th.cos() * h;
                y += v * th.sin() * h;
                if i % 500 == 0 { gt.push(Pose2::new(x, y, th)); }
            }
            let cfg = LabelConfig::default();
            let r = infer_labels(&gt, v0, &ActionBins::default(), &cfg);
            prop_assert!(r.max_error < cfg.max_position_error, "max error {}", r.max_error);
            prop_assert!(r.filtered.is_none());
        }
    }

    /// The hill climb finds the same grid optimum as trying all 8192 actions.
    #[test]
    fn hill_climb_matches_exhaustive_search() {
        use rand::{Rng, SeedableRng};
        let bins = ActionBins::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut agree = 0;
        let cases = 200;
        for _ in 0..cases {
            let state = EgoState {
                x: 0.0,
                y: 0.0,
                v: rng.random_range(0.5..25.0),
                heading: 0.0,
            };
            // GT: a held continuous action plus noise, so the optimum is off-grid.
            let a = crate::kinematics::Action {
                accel: rng.random_range(-4.0..3.0),
                yaw_rate: rng.random_range(-0.5..0.5),
            };
            let mut s = state;
            let gt: Vec<Pose2> = (0..3)
                .map(|_| {
                    s = step(&s, a, 0.5);
                    Pose2::new(
                        s.x + rng.random_range(-0.1..0.1),
                        s.y + rng.random_range(-0.1..0.1),
                        s.heading,
                    )
                })
                .collect();
            let (ea, ew) = one_step_inverse(&state, &gt[0], 0.5);
            let climbed = hill_climb(
                &state,
                &bins,
                bins.nearest_accel(ea),
                bins.nearest_yaw(ew),
                &gt,
                0.5,
                0.25,
            );
            let best = (0..crate::actions::JOINT_ACTIONS)
                .map(|j| ActionIndex(j as u16))
                .min_by(|x, y| {
                    held_cost(&state, &bins, *x, &gt, 0.5, 0.25)
                        .total_cmp(&held_cost(&state, &bins, *y, &gt, 0.5, 0.25))
                })
                .unwrap();
            let (c1, c2) = (
                held_cost(&state, &bins, climbed, &gt, 0.5, 0.25),
                held_cost(&state, &bins, best, &gt, 0.5, 0.25),
            );
            if c1 <= c2 + 1e-12 {
                agree += 1;
            }
        }
        assert!(
            agree >= cases * 99 / 100,
            "hill climb found the optimum in {agree}/{cases} cases"
        );
    }

    #[test]
    fn impossible_motion_is_filtered() {
        // 10 m sideways in half a second from standstill.
        let gt: Vec<_> = (1..=8).map(|k| Pose2::new(0.0, 10.0 * k as f64, 0.0)).collect();
        let r = infer_labels(&gt, 0.0, &ActionBins::default(), &LabelConfig::default());
        assert!(r.is_filtered());
    }

    #[test]
    fn standing_still_is_labelled_without_motion() {
        let gt = vec![Pose2::default(); 8];
        let r = infer_labels(&gt, 0.0, &ActionBins::default(), &LabelConfig::default());
        assert_eq!(r.max_error, 0.0);
        assert!(r.filtered.is_none());
    }
}
