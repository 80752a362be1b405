//! A scene's stored candidates made into preference sets: the winners and losers the pairing
//! picks, each with its teacher-forcing inputs and its weight in Eq. 3.

use super::Pairing;
use crate::likelihood::teacher_inputs;
use crate::prefs::store::SceneCandidates;
use serde::Serialize;
use std::collections::BTreeMap;

/// One candidate sequence of a preference scene.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Sequence {
    /// Teacher-forcing inputs s_0 … s_{T−1} (x, y, v, θ).
    pub(super) states: Vec<[f32; 4]>,
    pub(super) actions: Vec<i64>,
    pub(super) reference_log_prob: f64,
    /// +1/|𝒴_w| for a winner, −1/|𝒴_l| for a loser.
    pub(super) weight: f32,
    pub(super) winner: bool,
}

/// One scene's preference sets, ready to batch.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct PreferenceItem {
    pub(super) scene: usize,
    pub(super) sequences: Vec<Sequence>,
}

/// Counts of what the pairing found.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct PairingStats {
    pub scenes: usize,
    pub used: usize,
    pub losers: BTreeMap<String, usize>,
}

/// The preference items of `records`; `expert` is the index of the expert's stored plan.
pub(super) fn preference_items(
    records: &[SceneCandidates],
    pairing: &Pairing,
    expert: Option<usize>,
    dt: f64,
) -> (Vec<PreferenceItem>, PairingStats) {
    let mut stats = PairingStats {
        scenes: records.len(),
        ..Default::default()
    };
    let mut items = Vec::new();
    for r in records {
        let Some(p) = pairing.select(r, expert) else { continue };
        stats.used += 1;
        let mut sequences = Vec::with_capacity(p.winners.len() + p.losers.len());
        let seq = |i: usize, weight: f32, winner: bool| Sequence {
            states: teacher_inputs(r.speed, &r.actions[i], dt),
            actions: r.actions[i].iter().map(|a| a.joint() as i64).collect(),
            reference_log_prob: r.scores[i].log_prob,
            weight,
            winner,
        };
        let w = 1.0 / p.winners.len() as f32;
        let l = -1.0 / p.losers.len() as f32;
        sequences.extend(p.winners.iter().map(|&i| seq(i, w, true)));
        for &(objective, i) in &p.losers {
            let name = match pairing {
                Pairing::Naive => "worst",
                Pairing::MultiObjective { .. } => objective.name(),
            };
            *stats.losers.entry(name.to_string()).or_default() += 1;
            sequences.push(seq(i, l, false));
        }
        items.push(PreferenceItem {
            scene: r.scene,
            sequences,
        });
    }
    (items, stats)
}
