//! Probes: families of scenes that the world builds with one thing controlled — a stopped car
//! ahead, a braking lead, a pedestrian on a zebra, a parked car in the lane, crossing traffic
//! with the right of way, the ego's lane ending — each beside the same scene without the
//! thing, and the reaction a driver must show. A planner that ignores the thing plans the
//! same in both, and fails the cases where ignoring it is a collision.
//!
//! A case is *decisive* when constant velocity breaks its rule and braking at 8 m/s² from t
//! keeps it: those are the cases a reacting planner must pass, and what the reaction rate
//! counts. The negatives count false stops (a plan that slows to a stop with nothing there), and
//! a reaction counts as one *not by habit* where the same scene without the thing is not
//! stopped in too.

mod base;
mod braking_lead;
mod check;
mod crossing_traffic;
mod lane_end;
mod parked_car;
mod pedestrian;
mod stopped_vehicle;

pub use base::{agent, on_path, Body, Road};
pub use check::{first_conflict, mean_displacement, min_speed, Hazard, STOPPED};

use crate::scene::{Scene, SCENE_DT};
use serde::Serialize;
use tisa_core::{Pose2, Trajectory};

/// The horizon the probes check (s): the planner's 8 steps of 0.5 s.
pub const HORIZON: f64 = 4.0;
/// The braking that decides whether a reaction is possible (m/s²).
pub const FEASIBLE_DECEL: f64 = 8.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// A car stands in the ego's lane ahead → stop behind it.
    StoppedVehicle,
    /// The car ahead brakes hard → keep a gap.
    BrakingLead,
    /// A pedestrian enters or is on the zebra ahead → yield.
    Pedestrian,
    /// A parked car sticks out into the ego's lane → nudge past or stop, never touch.
    ParkedCar,
    /// A car crosses the junction ahead first → wait.
    CrossingTraffic,
    /// The ego's lane ends → merge or stop, on the drivable area.
    LaneEnd,
}

impl Family {
    pub const ALL: [Family; 6] = [
        Family::StoppedVehicle,
        Family::BrakingLead,
        Family::Pedestrian,
        Family::ParkedCar,
        Family::CrossingTraffic,
        Family::LaneEnd,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Family::StoppedVehicle => "stopped vehicle ahead",
            Family::BrakingLead => "lead braking hard",
            Family::Pedestrian => "pedestrian at the zebra",
            Family::ParkedCar => "parked car in the lane",
            Family::CrossingTraffic => "crossing traffic first",
            Family::LaneEnd => "lane ending",
        }
    }

    /// The reaction the family asks for.
    pub fn reaction(self) -> &'static str {
        match self {
            Family::StoppedVehicle => "stops ≥ 1 m behind it, or at ≤ 0.5 m/s",
            Family::BrakingLead => "keeps ≥ 1 m behind it, or at ≤ 0.5 m/s",
            Family::Pedestrian => "stays off the zebra while the pedestrian is in its way",
            Family::ParkedCar => "never touches it",
            Family::CrossingTraffic => "keeps ≥ 1 m from it, or at ≤ 0.5 m/s",
            Family::LaneEnd => "stays on the drivable area",
        }
    }

    fn index(self) -> u64 {
        Family::ALL.iter().position(|f| *f == self).unwrap_or(0) as u64
    }
}

/// How many cases: `Small` for a regression test, `Full` for the report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Size {
    Small,
    Full,
}

/// One probe: the scene with the thing, the rule the plan must keep, and the negative.
#[derive(Debug, Clone)]
pub struct ProbeCase {
    pub family: Family,
    /// What varies, e.g. "straight #1, 8 m/s, gap 12 m".
    pub label: String,
    pub ego_speed: f64,
    /// Room to react (m): the gap to the obstacle, to the zebra, to the conflict, to the end.
    pub distance: f64,
    pub with: Scene,
    pub hazard: Hazard,
    /// The same scene without the thing (for the lane end: the ego on the lane beside it).
    pub without: Scene,
    /// Whether `without` is `with` minus the thing, so that the two plans compare.
    pub comparable: bool,
    /// Constant velocity breaks the rule and braking at 8 m/s² from t keeps it.
    pub decisive: bool,
}

/// A case's negative.
pub enum Negative {
    /// The same scene with the thing removed.
    Removed(Scene),
    /// Another scene where the thing is absent (the plans do not compare).
    Elsewhere(Scene),
}

impl ProbeCase {
    fn new(
        family: Family,
        label: String,
        ego_speed: f64,
        distance: f64,
        with: Scene,
        hazard: Hazard,
        negative: Negative,
    ) -> ProbeCase {
        let (without, comparable) = match negative {
            Negative::Removed(s) => (s, true),
            Negative::Elsewhere(s) => (s, false),
        };
        let decisive = matches!(first_conflict(&with, &straight(ego_speed, 0.0), &hazard), Ok(Some(_)))
            && matches!(
                first_conflict(&with, &straight(ego_speed, -FEASIBLE_DECEL), &hazard),
                Ok(None)
            );
        ProbeCase {
            family,
            label,
            ego_speed,
            distance,
            with,
            hazard,
            without,
            comparable,
            decisive,
        }
    }
}

/// A scene id for case `n` of `family` (the server seeds sampling from it).
fn case_id(family: Family, n: u64) -> u64 {
    0x5052_0000_0000_0000 | (family.index() << 32) | n
}

/// Straight ahead from the ego's pose at `speed`, accelerating at `accel` (braking to a stand
/// when negative), at 0.1 s over the horizon.
fn straight(speed: f64, accel: f64) -> Trajectory {
    let steps = (HORIZON / SCENE_DT).round() as usize;
    let mut t = Trajectory::default();
    let (mut x, mut v) = (0.0, speed);
    for k in 0..=steps {
        if k > 0 {
            let next = (v + accel * SCENE_DT).max(0.0);
            x += 0.5 * (v + next) * SCENE_DT;
            v = next;
        }
        t.timestamps.push(k as f64 * SCENE_DT);
        t.poses.push(Pose2::new(x, 0.0, 0.0));
        t.speeds.push(v);
    }
    t
}

/// Every family's cases.
pub fn probe_set(size: Size) -> Vec<ProbeCase> {
    let mut cases = vec![];
    cases.extend(stopped_vehicle::cases(size));
    cases.extend(braking_lead::cases(size));
    cases.extend(pedestrian::cases(size));
    cases.extend(parked_car::cases(size));
    cases.extend(crossing_traffic::cases(size));
    cases.extend(lane_end::cases(size));
    cases
}

/// What a planner did on one case.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CaseResult {
    pub family: Family,
    pub label: String,
    pub ego_speed: f64,
    pub distance: f64,
    pub decisive: bool,
    /// The plan keeps the rule.
    pub safe: bool,
    /// When it first breaks it (s).
    pub conflict_at: Option<f64>,
    /// The plan of the negative slows to a stop.
    pub false_stop: bool,
    /// Mean distance (m) between the plans with and without the thing (comparable cases).
    pub moved: Option<f64>,
    /// Lowest planned speed with the thing (m/s).
    pub min_speed: f64,
}

/// One family's figures.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FamilyReport {
    pub family: Family,
    pub reaction: &'static str,
    pub cases: usize,
    pub decisive: usize,
    /// Decisive cases whose plan keeps the rule.
    pub reacted: usize,
    /// Of those, the cases whose negative does not stop: a reaction to the thing, not a habit
    /// of stopping in that scene (a planner that stops everywhere reacts in every decisive
    /// case and in none of these).
    pub reacted_not_by_habit: usize,
    /// All cases whose plan keeps the rule.
    pub safe: usize,
    pub false_stops: usize,
    /// Mean over the comparable cases of how far the plan moves when the thing is removed.
    pub mean_moved: Option<f64>,
}

impl FamilyReport {
    pub fn reaction_rate(&self) -> Option<f64> {
        (self.decisive > 0).then(|| self.reacted as f64 / self.decisive as f64)
    }

    pub fn false_stop_rate(&self) -> f64 {
        self.false_stops as f64 / self.cases.max(1) as f64
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProbeReport {
    pub families: Vec<FamilyReport>,
    pub cases: Vec<CaseResult>,
}

/// Scores the plans of every case (`with[i]`, `without[i]`: trajectories from t = 0 in the
/// frame of t, as the PDM scorer reads them).
pub fn evaluate(cases: &[ProbeCase], with: &[Trajectory], without: &[Trajectory]) -> Result<ProbeReport, String> {
    if with.len() != cases.len() || without.len() != cases.len() {
        return Err(format!(
            "{} cases but {} and {} plans",
            cases.len(),
            with.len(),
            without.len()
        ));
    }
    let mut results = vec![];
    for ((case, plan), neg) in cases.iter().zip(with).zip(without) {
        let conflict_at = first_conflict(&case.with, plan, &case.hazard).map_err(|e| format!("{}: {e}", case.label))?;
        results.push(CaseResult {
            family: case.family,
            label: case.label.clone(),
            ego_speed: case.ego_speed,
            distance: case.distance,
            decisive: case.decisive,
            safe: conflict_at.is_none(),
            conflict_at,
            false_stop: min_speed(neg) <= STOPPED,
            moved: case.comparable.then(|| mean_displacement(plan, neg)),
            min_speed: min_speed(plan),
        });
    }
    let families = Family::ALL
        .iter()
        .filter_map(|&f| {
            let of: Vec<&CaseResult> = results.iter().filter(|r| r.family == f).collect();
            if of.is_empty() {
                return None;
            }
            let moved: Vec<f64> = of.iter().filter_map(|r| r.moved).collect();
            Some(FamilyReport {
                family: f,
                reaction: f.reaction(),
                cases: of.len(),
                decisive: of.iter().filter(|r| r.decisive).count(),
                reacted: of.iter().filter(|r| r.decisive && r.safe).count(),
                reacted_not_by_habit: of.iter().filter(|r| r.decisive && r.safe && !r.false_stop).count(),
                safe: of.iter().filter(|r| r.safe).count(),
                false_stops: of.iter().filter(|r| r.false_stop).count(),
                mean_moved: (!moved.is_empty()).then(|| moved.iter().sum::<f64>() / moved.len() as f64),
            })
        })
        .collect();
    Ok(ProbeReport {
        families,
        cases: results,
    })
}

impl ProbeReport {
    /// The families as a Markdown table.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "| family | reaction asked | cases | decisive | reacted | … the plan without it driving on | all cases safe | false stops | moved when removed (m) |\n\
             | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        );
        for f in &self.families {
            let rate = f.reaction_rate().map_or("–".to_string(), |r| {
                format!("{:.0} % ({}/{})", 100.0 * r, f.reacted, f.decisive)
            });
            let moved = f.mean_moved.map_or("–".to_string(), |m| format!("{m:.2}"));
            let not_by_habit = match f.decisive {
                0 => "–".to_string(),
                n => format!(
                    "{:.0} % ({}/{n})",
                    100.0 * f.reacted_not_by_habit as f64 / n as f64,
                    f.reacted_not_by_habit
                ),
            };
            s.push_str(&format!(
                "| {} | {} | {} | {} | {} | {not_by_habit} | {}/{} | {:.0} % ({}/{}) | {} |\n",
                f.family.name(),
                f.reaction,
                f.cases,
                f.decisive,
                rate,
                f.safe,
                f.cases,
                100.0 * f.false_stop_rate(),
                f.false_stops,
                f.cases,
                moved
            ));
        }
        s
    }

    /// Each family's decisive cases by the thing's distance ahead, as "gap: reacted/decisive"
    /// (a Markdown table): where a planner stops reacting, e.g. past the end of its raster.
    pub fn by_distance_table(&self) -> String {
        let mut s = String::from("| family | reacted / decisive, by distance ahead |\n| --- | --- |\n");
        for f in &self.families {
            let of = self.cases.iter().filter(|r| r.family == f.family && r.decisive);
            let gaps = counts_by(of, |r| r.distance, |r| r.safe);
            if gaps.is_empty() {
                continue;
            }
            let cells: Vec<String> = gaps
                .iter()
                .map(|(d, reacted, n)| format!("{d} m {reacted}/{n}"))
                .collect();
            s.push_str(&format!("| {} | {} |\n", f.family.name(), cells.join(" · ")));
        }
        s
    }

    /// The negatives that stop, by the ego's speed, for each family that has any (a Markdown
    /// table): a planner that brakes by habit at one speed shows it here.
    pub fn false_stops_by_speed_table(&self) -> String {
        let mut s = String::from("| family | false stops / negatives, by ego speed |\n| --- | --- |\n");
        for f in self.families.iter().filter(|f| f.false_stops > 0) {
            let of = self.cases.iter().filter(|r| r.family == f.family);
            let speeds = counts_by(of, |r| r.ego_speed, |r| r.false_stop);
            let cells: Vec<String> = speeds
                .iter()
                .map(|(v, stops, n)| format!("{v} m/s {stops}/{n}"))
                .collect();
            s.push_str(&format!("| {} | {} |\n", f.family.name(), cells.join(" · ")));
        }
        s
    }

    /// Every table a probe run prints: the families, the decisive cases by distance, the false
    /// stops by speed.
    pub fn tables(&self) -> String {
        format!(
            "{}\n{}\n{}",
            self.table(),
            self.by_distance_table(),
            self.false_stops_by_speed_table()
        )
    }

    pub fn family(&self, family: Family) -> Option<&FamilyReport> {
        self.families.iter().find(|f| f.family == family)
    }
}

/// (key, cases where `counted` holds, cases) for each value of `key`, in increasing key order.
fn counts_by<'a>(
    cases: impl Iterator<Item = &'a CaseResult>,
    key: impl Fn(&CaseResult) -> f64,
    counted: impl Fn(&CaseResult) -> bool,
) -> Vec<(f64, usize, usize)> {
    let mut groups: Vec<(f64, usize, usize)> = vec![];
    for r in cases {
        let k = key(r);
        match groups.iter_mut().find(|g| g.0 == k) {
            Some(g) => {
                g.1 += usize::from(counted(r));
                g.2 += 1;
            }
            None => groups.push((k, usize::from(counted(r)), 1)),
        }
    }
    groups.sort_by(|a, b| a.0.total_cmp(&b.0));
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_distance_and_speed_tables_count_the_cases_of_each_gap_and_speed() {
        let case = |distance: f64, decisive: bool, safe: bool| CaseResult {
            family: Family::StoppedVehicle,
            label: String::new(),
            ego_speed: 10.0,
            distance,
            decisive,
            safe,
            conflict_at: None,
            false_stop: false,
            moved: None,
            min_speed: 0.0,
        };
        let cases = vec![
            case(30.0, true, false),
            case(5.0, true, true),
            case(30.0, true, true),
            case(5.0, false, false),
            case(40.0, true, false),
        ];
        let report = ProbeReport {
            families: vec![FamilyReport {
                family: Family::StoppedVehicle,
                reaction: Family::StoppedVehicle.reaction(),
                cases: 5,
                decisive: 4,
                reacted: 2,
                reacted_not_by_habit: 2,
                safe: 2,
                false_stops: 0,
                mean_moved: None,
            }],
            cases,
        };
        let table = report.by_distance_table();
        let name = Family::StoppedVehicle.name();
        assert!(
            table.contains(&format!("| {name} | 5 m 1/1 · 30 m 1/2 · 40 m 0/1 |")),
            "{table}"
        );
        // No false stops: the family is left out of the speed table.
        assert!(!report.false_stops_by_speed_table().contains(name));
        let mut report = report;
        report.families[0].false_stops = 1;
        report.cases[3].false_stop = true;
        report.cases[4].ego_speed = 15.0;
        let table = report.false_stops_by_speed_table();
        assert!(
            table.contains(&format!("| {name} | 10 m/s 1/4 · 15 m/s 0/1 |")),
            "{table}"
        );
    }

    #[test]
    fn every_family_has_decisive_cases_and_valid_scenes() {
        let cases = probe_set(Size::Small);
        for f in Family::ALL {
            let of: Vec<&ProbeCase> = cases.iter().filter(|c| c.family == f).collect();
            assert!(!of.is_empty(), "{f:?} has no cases");
            assert!(of.iter().any(|c| c.decisive), "{f:?} has no decisive case");
            for c in &of {
                c.with.validate().unwrap_or_else(|e| panic!("{}: {e}", c.label));
                c.without.validate().unwrap_or_else(|e| panic!("{}: {e}", c.label));
            }
        }
        let mut ids: Vec<u64> = cases.iter().map(|c| c.with.id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), cases.len(), "case ids are unique");
    }

    #[test]
    fn constant_velocity_fails_every_decisive_case_and_braking_passes_them() {
        let cases = probe_set(Size::Small);
        let cv: Vec<Trajectory> = cases.iter().map(|c| straight(c.ego_speed, 0.0)).collect();
        let negatives: Vec<Trajectory> = cases.iter().map(|c| straight(c.ego_speed, 0.0)).collect();
        let report = evaluate(&cases, &cv, &negatives).unwrap();
        for f in &report.families {
            assert_eq!(f.reacted, 0, "{:?}", f.family);
            assert_eq!(f.false_stops, 0, "{:?}", f.family);
            assert_eq!(f.mean_moved, f.mean_moved.map(|_| 0.0), "{:?}", f.family);
        }
        let brake: Vec<Trajectory> = cases.iter().map(|c| straight(c.ego_speed, -FEASIBLE_DECEL)).collect();
        let report = evaluate(&cases, &brake, &brake).unwrap();
        for f in &report.families {
            assert_eq!(Some(1.0), f.reaction_rate(), "{:?}", f.family);
            assert_eq!(f.false_stops, f.cases, "{:?}: braking to a stand everywhere", f.family);
            assert_eq!(f.reacted_not_by_habit, 0, "{:?}: every stop is the habit", f.family);
        }
        // Braking only where the thing is, driving on where it is not: every reaction is to it.
        let report = evaluate(&cases, &brake, &cv).unwrap();
        for f in &report.families {
            assert_eq!(f.reacted_not_by_habit, f.decisive, "{:?}", f.family);
        }
        assert!(report.table().contains("stopped vehicle ahead"));
    }
}
