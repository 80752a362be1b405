//! Preference pairs from one scene's scored candidates (paper §III-D, Table I).
//!
//! - Winner pool 𝒴_w: the `winners` best candidates by overall PDMS (ties: the policy's more
//!   likely one, then the lower index); a plan that scores 0 is never a winner, so a scene with
//!   fewer good candidates has a smaller pool, and one with none gives no preference.
//! - Targeted losers 𝒴_l, one per objective, each with exactly its Table I row:
//!
//!   | loser | NC | DAC | EP | TTC |
//!   | --- | --- | --- | --- | --- |
//!   | collision | fail | pass | (0) | fail |
//!   | drivable area | pass | fail | 0 | pass |
//!   | progress | pass | pass | ≤ `ep_fail` | pass |
//!   | TTC | pass | pass | any | fail |
//!
//!   NC passes at 1 and fails below (NAVSIM's ½ for a static object is a failure too); DAC and
//!   TTC are binary. EP is multiplied by NC·DAC, so it is 0 once DAC fails or the ego hits an
//!   agent, and halved for a static object (NC ½): the collision row takes EP as it comes.
//!   Among the candidates of a row, the one with the best overall score is the loser: Table I's
//!   "not catastrophically bad", the failure nearest to the winners. A loser must score strictly
//!   below the whole winner pool, so no pair is a tie or inverted.
//! - An anchor (the expert's own plan, where the preferences store it) may be put into the pool
//!   whatever its rank, in place of the pool's last: where the road ahead is blocked the expert
//!   brakes with a margin that costs it progress, so by PDMS alone it is seldom among the best.
//! - The naive baseline: one pair per scene, the best candidate against the worst.

use serde::{Deserialize, Serialize};

/// The PDM sub-metrics of one candidate, and the reference policy's log-probability of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CandidateScore {
    pub nc: f32,
    pub dac: f32,
    pub ttc: f32,
    pub comfort: f32,
    pub ep: f32,
    pub pdms: f32,
    /// Σ_k log π_ref(a_k | …) at temperature 1.
    pub log_prob: f64,
}

impl CandidateScore {
    fn nc_pass(&self) -> bool {
        self.nc >= 1.0
    }
    fn dac_pass(&self) -> bool {
        self.dac >= 1.0
    }
    fn ttc_pass(&self) -> bool {
        self.ttc >= 1.0
    }
}

/// The safety objectives of Table I, in its row order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Objective {
    Collision,
    DrivableArea,
    Progress,
    Ttc,
}

impl Objective {
    pub const ALL: [Objective; 4] = [
        Objective::Collision,
        Objective::DrivableArea,
        Objective::Progress,
        Objective::Ttc,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Objective::Collision => "collision",
            Objective::DrivableArea => "drivable_area",
            Objective::Progress => "progress",
            Objective::Ttc => "ttc",
        }
    }

    /// Whether `c` has exactly this objective's Table I pattern.
    pub fn matches(self, c: &CandidateScore, ep_fail: f32) -> bool {
        match self {
            Objective::Collision => !c.nc_pass() && c.dac_pass() && !c.ttc_pass(),
            Objective::DrivableArea => c.nc_pass() && !c.dac_pass() && c.ep <= 0.0 && c.ttc_pass(),
            Objective::Progress => c.nc_pass() && c.dac_pass() && c.ep <= ep_fail && c.ttc_pass(),
            Objective::Ttc => c.nc_pass() && c.dac_pass() && !c.ttc_pass(),
        }
    }
}

/// How pairs are formed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SelectConfig {
    /// Size of the winner pool (paper: 5).
    pub winners: usize,
    /// The progress loser's EP is at most this (Table I's "0" for a continuous score).
    pub ep_fail: f32,
    /// A candidate in the winner pool whenever it scores above 0, whatever its rank.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anchor: Option<usize>,
}

impl Default for SelectConfig {
    fn default() -> Self {
        Self {
            winners: 5,
            ep_fail: 0.5,
            anchor: None,
        }
    }
}

/// The preference sets of one scene: candidate indices.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Preference {
    pub winners: Vec<usize>,
    pub losers: Vec<(Objective, usize)>,
}

/// Candidate indices from best to worst overall: PDMS, then the more likely, then the lower index.
fn ranked(cands: &[CandidateScore]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..cands.len()).collect();
    order.sort_by(|&a, &b| {
        cands[b]
            .pdms
            .total_cmp(&cands[a].pdms)
            .then(cands[b].log_prob.total_cmp(&cands[a].log_prob))
            .then(a.cmp(&b))
    });
    order
}

/// The multi-objective preference of one scene; `None` when it has no targeted loser.
pub fn select_multi(cands: &[CandidateScore], cfg: &SelectConfig) -> Option<Preference> {
    if cands.is_empty() || cfg.winners == 0 {
        return None;
    }
    let order = ranked(cands);
    let scoring = order.iter().take_while(|&&i| cands[i].pdms > 0.0).count();
    let pool = cfg.winners.min(scoring);
    if pool == 0 {
        return None;
    }
    let mut winners: Vec<usize> = order[..pool].to_vec();
    if let Some(anchor) = cfg.anchor.filter(|&a| cands.get(a).is_some_and(|c| c.pdms > 0.0)) {
        if !winners.contains(&anchor) {
            winners.pop();
            winners.insert(0, anchor);
        }
    }
    let floor = winners.iter().map(|&i| cands[i].pdms).fold(f32::INFINITY, f32::min);
    let losers: Vec<(Objective, usize)> = Objective::ALL
        .iter()
        .filter_map(|&objective| {
            // `order` is ranked, so the first match is the row's best-scoring candidate.
            order
                .iter()
                .copied()
                .filter(|i| !winners.contains(i))
                .find(|&i| cands[i].pdms < floor && objective.matches(&cands[i], cfg.ep_fail))
                .map(|i| (objective, i))
        })
        .collect();
    (!losers.is_empty()).then_some(Preference { winners, losers })
}

/// The naive single pair of one scene: the best against the worst overall, when they differ.
pub fn select_naive(cands: &[CandidateScore]) -> Option<Preference> {
    let order = ranked(cands);
    let (&best, &worst) = (order.first()?, order.last()?);
    (cands[worst].pdms < cands[best].pdms).then(|| Preference {
        winners: vec![best],
        losers: vec![(worst_objective(&cands[worst]), worst)],
    })
}

/// The objective a naive loser is filed under (for counting only): its first failure.
fn worst_objective(c: &CandidateScore) -> Objective {
    if !c.nc_pass() {
        Objective::Collision
    } else if !c.dac_pass() {
        Objective::DrivableArea
    } else if !c.ttc_pass() {
        Objective::Ttc
    } else {
        Objective::Progress
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(nc: f32, dac: f32, ttc: f32, ep: f32) -> CandidateScore {
        let mult = nc * dac;
        let ep = if mult == 0.0 { 0.0 } else { ep };
        let pdms = mult * (5.0 * ttc + 5.0 * ep + 2.0) / 12.0;
        CandidateScore {
            nc,
            dac,
            ttc,
            comfort: 1.0,
            ep,
            pdms,
            log_prob: -10.0,
        }
    }

    /// One candidate of every Table I row, several that pass everything, and decoys that fail
    /// two objectives at once.
    fn table_set() -> Vec<CandidateScore> {
        vec![
            cand(1.0, 1.0, 1.0, 0.95), // 0 winner
            cand(1.0, 1.0, 1.0, 0.90), // 1 winner
            cand(0.0, 1.0, 0.0, 0.0),  // 2 collision
            cand(1.0, 1.0, 1.0, 0.97), // 3 winner
            cand(1.0, 0.0, 1.0, 0.0),  // 4 drivable area
            cand(1.0, 1.0, 1.0, 0.85), // 5 winner
            cand(1.0, 1.0, 1.0, 0.30), // 6 progress
            cand(1.0, 1.0, 0.0, 0.80), // 7 TTC
            cand(1.0, 1.0, 1.0, 0.88), // 8 winner
            cand(0.0, 0.0, 0.0, 0.0),  // 9 collision AND off-road: no row
            cand(1.0, 0.0, 0.0, 0.0),  // 10 off-road AND TTC: no row
            cand(1.0, 1.0, 1.0, 0.70), // 11 passes, EP above ep_fail: no row
        ]
    }

    #[test]
    fn each_selector_picks_exactly_its_row() {
        let set = table_set();
        let p = select_multi(&set, &SelectConfig::default()).unwrap();
        let mut winners = p.winners.clone();
        winners.sort();
        assert_eq!(winners, vec![0, 1, 3, 5, 8]);
        assert_eq!(
            p.losers,
            vec![
                (Objective::Collision, 2),
                (Objective::DrivableArea, 4),
                (Objective::Progress, 6),
                (Objective::Ttc, 7)
            ]
        );
        for &(objective, i) in &p.losers {
            let c = &set[i];
            let pattern = (c.nc >= 1.0, c.dac >= 1.0, c.ttc >= 1.0);
            let expected = match objective {
                Objective::Collision => (false, true, false),
                Objective::DrivableArea => (true, false, true),
                Objective::Progress => (true, true, true),
                Objective::Ttc => (true, true, false),
            };
            assert_eq!(pattern, expected, "{objective:?}");
            for other in Objective::ALL {
                assert_eq!(other.matches(c, 0.5), other == objective, "{objective:?} vs {other:?}");
            }
        }
    }

    #[test]
    fn the_best_of_a_row_is_chosen_and_rows_may_be_missing() {
        let mut set = table_set();
        set.push(cand(1.0, 1.0, 0.0, 0.6)); // 12: a second TTC loser, lower EP → lower PDMS
        set.push(cand(1.0, 1.0, 0.0, 0.9)); // 13: the best TTC loser
        let p = select_multi(&set, &SelectConfig::default()).unwrap();
        assert!(p.losers.contains(&(Objective::Ttc, 13)));
        // Without a collision or progress candidate those rows are absent.
        let only_ttc: Vec<CandidateScore> = vec![cand(1.0, 1.0, 1.0, 1.0), cand(1.0, 1.0, 0.0, 0.5)];
        let p = select_multi(
            &only_ttc,
            &SelectConfig {
                winners: 1,
                ep_fail: 0.5,
                anchor: None,
            },
        )
        .unwrap();
        assert_eq!(p.losers, vec![(Objective::Ttc, 1)]);
        // All candidates pass: no targeted loser, no preference.
        let good = vec![cand(1.0, 1.0, 1.0, 0.9); 8];
        assert_eq!(select_multi(&good, &SelectConfig::default()), None);
        // Two good candidates: a pool of two, never a zero-score winner.
        let few = vec![
            cand(1.0, 0.0, 1.0, 0.0),
            cand(1.0, 1.0, 1.0, 0.9),
            cand(0.0, 1.0, 0.0, 0.0),
            cand(1.0, 1.0, 1.0, 0.8),
        ];
        let p = select_multi(&few, &SelectConfig::default()).unwrap();
        assert_eq!(p.winners, vec![1, 3]);
        assert_eq!(p.losers, vec![(Objective::Collision, 2), (Objective::DrivableArea, 0)]);
        assert_eq!(select_multi(&few[..1], &SelectConfig::default()), None);
    }

    #[test]
    fn a_loser_never_ties_or_beats_the_pool() {
        // The pool of 5 reaches down to a TTC failure; an equal-scoring TTC failure is no loser.
        let mut set = vec![cand(1.0, 1.0, 1.0, 0.9); 4];
        set.push(cand(1.0, 1.0, 0.0, 0.8));
        set.push(cand(1.0, 1.0, 0.0, 0.8));
        assert_eq!(select_multi(&set, &SelectConfig::default()), None);
        set.push(cand(1.0, 1.0, 0.0, 0.7));
        let p = select_multi(&set, &SelectConfig::default()).unwrap();
        assert_eq!(p.losers, vec![(Objective::Ttc, 6)]);
    }

    #[test]
    fn an_anchor_takes_the_pools_last_place_and_lowers_its_floor() {
        let mut set = table_set();
        set.push(cand(1.0, 1.0, 1.0, 0.6)); // 12: passes everything, ranked below the pool
        let anchored = SelectConfig {
            anchor: Some(12),
            ..SelectConfig::default()
        };
        let p = select_multi(&set, &anchored).unwrap();
        // The anchor first, then the four best: candidate 5 (EP 0.85, the pool's last) leaves.
        assert_eq!(p.winners, vec![12, 3, 0, 1, 8]);
        // Every loser still scores below the whole pool, the anchor included.
        for &(_, i) in &p.losers {
            assert!(set[i].pdms < set[12].pdms, "loser {i}");
        }
        assert!(!p.losers.iter().any(|&(_, i)| i == 5));
        // Already in the pool: the pool is the plain one.
        let in_pool = SelectConfig {
            anchor: Some(3),
            ..SelectConfig::default()
        };
        assert_eq!(
            select_multi(&set, &in_pool),
            select_multi(&set, &SelectConfig::default())
        );
        // An anchor that scores 0, or that is not a candidate, is no winner.
        for anchor in [2, 99] {
            let cfg = SelectConfig {
                anchor: Some(anchor),
                ..SelectConfig::default()
            };
            assert_eq!(select_multi(&set, &cfg), select_multi(&set, &SelectConfig::default()));
        }
    }

    #[test]
    fn naive_pairs_best_with_worst() {
        let set = table_set();
        let p = select_naive(&set).unwrap();
        assert_eq!(p.winners, vec![3]);
        let (_, worst) = p.losers[0];
        assert_eq!(set[worst].pdms, 0.0);
        assert!(select_naive(&[cand(1.0, 1.0, 1.0, 0.9); 3]).is_none());
        assert!(select_naive(&[]).is_none());
    }
}
