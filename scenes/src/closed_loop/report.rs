//! What a closed-loop run writes and reads back: one report per episode, a run's summary
//! (means, what ended the episodes, scores per scenario tag, speed), and the table that puts
//! several runs side by side.

use super::episode::Timing;
use super::metrics::EpisodeMetrics;
use super::record::{AgentMode, Episode, EpisodeEnd};
use crate::scene::{Layout, SceneTag};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write;

/// One episode's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeReport {
    /// The scene's index in its dataset, and its id (the generator seed).
    pub index: usize,
    pub id: u64,
    pub layout: Layout,
    pub tags: Vec<SceneTag>,
    pub planner: String,
    pub agents: AgentMode,
    pub end: EpisodeEnd,
    /// Simulated seconds.
    pub seconds: f64,
    pub metrics: EpisodeMetrics,
    /// The expert's own drive in its log, scored the same way.
    pub expert: EpisodeMetrics,
    /// The PDM score of the planner's plan for the stored scene (open loop), where computed.
    pub open_loop_pdms: Option<f64>,
    pub timing: Timing,
    /// The ego's executed rear-axle path: x, y, heading, speed per tick.
    pub path: Vec<[f64; 4]>,
}

impl EpisodeReport {
    pub fn path_of(episode: &Episode) -> Vec<[f64; 4]> {
        episode
            .ego
            .iter()
            .map(|s| [s.pose.x, s.pose.y, s.pose.heading, s.speed()])
            .collect()
    }
}

/// Mean and count.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Mean {
    pub n: usize,
    pub mean: f64,
}

fn mean(values: impl Iterator<Item = f64>) -> Mean {
    let (n, sum) = values.fold((0usize, 0.0), |(n, s), v| (n + 1, s + v));
    Mean {
        n,
        mean: if n > 0 { sum / n as f64 } else { 0.0 },
    }
}

/// Pearson's correlation of paired values (None under 3 pairs or without spread).
pub fn pearson(pairs: &[(f64, f64)]) -> Option<f64> {
    let n = pairs.len() as f64;
    if pairs.len() < 3 {
        return None;
    }
    let (mx, my) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (x, y) in pairs {
        sxy += (x - mx) * (y - my);
        sxx += (x - mx) * (x - mx);
        syy += (y - my) * (y - my);
    }
    (sxx > 0.0 && syy > 0.0).then(|| sxy / (sxx * syy).sqrt())
}

/// A run (one planner, one agent mode) summed up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub planner: String,
    pub agents: AgentMode,
    pub episodes: usize,
    pub score: f64,
    pub nc: f64,
    pub dac: f64,
    pub ddc: f64,
    pub making_progress: f64,
    pub ep: f64,
    pub ttc: f64,
    pub speed_limit: f64,
    pub comfort: f64,
    /// The expert's score in its log on the same scenes.
    pub expert_score: f64,
    /// Mean open-loop PDMS over the episodes that have one, and its correlation with the
    /// closed-loop score across those episodes.
    pub open_loop_pdms: Option<f64>,
    pub pdms_score_correlation: Option<f64>,
    /// What ended the episodes: for each end, the episodes as `index:id`.
    pub ends: BTreeMap<String, Vec<String>>,
    /// The score per scenario tag and per layout.
    pub by_tag: BTreeMap<String, Mean>,
    pub by_layout: BTreeMap<String, Mean>,
    /// Simulated seconds per wall-clock second: the world alone (the expert's log), and the
    /// episodes with the planner (its world, the planner's calls, the judging).
    pub world_speed: f64,
    pub episode_speed: f64,
    /// Mean wall-clock milliseconds of one planner call.
    pub planner_call_ms: f64,
}

impl Summary {
    /// The summary of reports of one planner in one mode; an error names a report that is not.
    pub fn of(reports: &[EpisodeReport]) -> Result<Summary, String> {
        let first = reports.first().ok_or("no episode reports to sum up")?;
        if let Some(r) = reports
            .iter()
            .find(|r| r.planner != first.planner || r.agents != first.agents)
        {
            return Err(format!(
                "episode {} is of {} ({}), the first of {} ({})",
                r.index,
                r.planner,
                r.agents.name(),
                first.planner,
                first.agents.name()
            ));
        }
        let m = |f: fn(&EpisodeMetrics) -> f64| mean(reports.iter().map(|r| f(&r.metrics))).mean;
        let mut ends: BTreeMap<String, Vec<String>> = BTreeMap::new();
        let mut by_tag: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        let mut by_layout: BTreeMap<String, Vec<f64>> = BTreeMap::new();
        for r in reports {
            ends.entry(r.end.name().to_string())
                .or_default()
                .push(format!("{}:{}", r.index, r.id));
            for t in &r.tags {
                by_tag.entry(t.name().to_string()).or_default().push(r.metrics.score);
            }
            by_layout
                .entry(r.layout.name().to_string())
                .or_default()
                .push(r.metrics.score);
        }
        let means = |m: BTreeMap<String, Vec<f64>>| {
            m.into_iter()
                .map(|(k, v)| (k, mean(v.into_iter())))
                .collect::<BTreeMap<_, _>>()
        };
        let paired: Vec<(f64, f64)> = reports
            .iter()
            .filter_map(|r| r.open_loop_pdms.map(|p| (p, r.metrics.score)))
            .collect();
        let t = |f: fn(&Timing) -> f64| reports.iter().map(|r| f(&r.timing)).sum::<f64>();
        let simulated: f64 = reports.iter().map(|r| r.seconds).sum();
        let calls = reports.iter().map(|r| r.timing.planner_calls).sum::<usize>();
        Ok(Summary {
            planner: first.planner.clone(),
            agents: first.agents,
            episodes: reports.len(),
            score: m(|x| x.score),
            nc: m(|x| x.nc),
            dac: m(|x| x.dac),
            ddc: m(|x| x.ddc),
            making_progress: m(|x| x.making_progress),
            ep: m(|x| x.ep),
            ttc: m(|x| x.ttc),
            speed_limit: m(|x| x.speed_limit),
            comfort: m(|x| x.comfort),
            expert_score: mean(reports.iter().map(|r| r.expert.score)).mean,
            open_loop_pdms: (!paired.is_empty()).then(|| mean(paired.iter().map(|p| p.0)).mean),
            pdms_score_correlation: pearson(&paired),
            ends,
            by_tag: means(by_tag),
            by_layout: means(by_layout),
            world_speed: t(|x| x.log_ticks as f64 * crate::scene::SCENE_DT) / t(|x| x.log_s).max(1e-12),
            episode_speed: simulated / t(|x| x.world_s + x.planner_s).max(1e-12),
            planner_call_ms: 1e3 * t(|x| x.planner_s) / calls.max(1) as f64,
        })
    }

    /// The run as text: its means, what ended its episodes, its score per tag and its speed.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{} ({}), {} episodes: score {:.3} (the expert in its log {:.3})",
            self.planner,
            self.agents.name(),
            self.episodes,
            self.score,
            self.expert_score
        );
        let _ = writeln!(
            s,
            "NC {:.3}  DAC {:.3}  DDC {:.3}  MP {:.3}  EP {:.3}  TTC {:.3}  SL {:.3}  C {:.3}",
            self.nc, self.dac, self.ddc, self.making_progress, self.ep, self.ttc, self.speed_limit, self.comfort
        );
        if let Some(p) = self.open_loop_pdms {
            let r = self
                .pdms_score_correlation
                .map_or("n/a".to_string(), |r| format!("{r:.3}"));
            let _ = writeln!(s, "open-loop PDMS {p:.3}; Pearson r with the closed-loop score {r}");
        }
        for (end, ids) in &self.ends {
            let shown: Vec<&str> = ids.iter().take(40).map(String::as_str).collect();
            let more = if ids.len() > shown.len() { " …" } else { "" };
            let _ = writeln!(s, "  {end}: {} ({}{more})", ids.len(), shown.join(" "));
        }
        let list = |m: &BTreeMap<String, Mean>| {
            m.iter()
                .map(|(k, m)| format!("{k} {:.3} (n={})", m.mean, m.n))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let _ = writeln!(s, "by layout: {}", list(&self.by_layout));
        let _ = writeln!(s, "by tag: {}", list(&self.by_tag));
        let _ = writeln!(
            s,
            "simulated s per wall s: world alone {:.1}, episodes with the planner {:.1} ({:.1} ms per planner call)",
            self.world_speed, self.episode_speed, self.planner_call_ms
        );
        s
    }
}

/// The share of episodes with `end` (a name of `EpisodeEnd`).
fn share(s: &Summary, end: &str) -> f64 {
    s.ends.get(end).map_or(0, |v| v.len()) as f64 / s.episodes.max(1) as f64
}

/// Runs side by side, as markdown: the score table (one row per planner, non-reactive and
/// reactive columns), what ended the episodes, the score per scenario tag, and the
/// correlation between open-loop PDMS and the closed-loop score.
pub fn comparison(summaries: &[Summary], unavailable: &[(&str, &str)]) -> String {
    let runs = Runs::of(summaries);
    let mut out = String::new();
    runs.score_table(&mut out, unavailable);
    let _ = writeln!(out, "\nScore per scenario tag and layout (NR / R; n = episodes):\n");
    runs.scenario_table(&mut out);
    let _ = writeln!(out, "\nOpen-loop PDMS against the closed-loop score:\n");
    runs.correlations(&mut out);
    out
}

/// The summaries of a comparison and its planners, in order of first appearance.
struct Runs<'a> {
    summaries: &'a [Summary],
    planners: Vec<&'a str>,
}

impl<'a> Runs<'a> {
    fn of(summaries: &'a [Summary]) -> Runs<'a> {
        let mut planners: Vec<&str> = vec![];
        for s in summaries {
            if !planners.contains(&s.planner.as_str()) {
                planners.push(&s.planner);
            }
        }
        Runs { summaries, planners }
    }

    /// The planner's non-reactive and reactive summaries, where run.
    fn both(&self, p: &str) -> [Option<&'a Summary>; 2] {
        let find = |a: AgentMode| self.summaries.iter().find(|s| s.planner == p && s.agents == a);
        [find(AgentMode::NonReactive), find(AgentMode::Reactive)]
    }

    /// One row per planner: open-loop PDMS, CLS-NR and CLS-R, what ended the episodes, EP; the
    /// expert's own log; the planners that could not run and why.
    fn score_table(&self, out: &mut String, unavailable: &[(&str, &str)]) {
        let (summaries, planners) = (self.summaries, &self.planners);
        let cell = |s: Option<&Summary>, f: &dyn Fn(&Summary) -> String| s.map_or("–".to_string(), f);
        let pct = |x: f64| format!("{:.0} %", 100.0 * x);
        let _ = writeln!(
            out,
            "| planner | open-loop PDMS | CLS-NR | CLS-R | at-fault collision NR / R | off road NR / R | stalled NR / R | EP NR / R | episodes |"
        );
        let _ = writeln!(out, "| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
        for p in planners {
            let [nr, r] = self.both(p);
            let any = nr.or(r);
            let pair = |f: &dyn Fn(&Summary) -> String| format!("{} / {}", cell(nr, f), cell(r, f));
            let _ = writeln!(
                out,
                "| {p} | {} | {} | {} | {} | {} | {} | {} | {} |",
                cell(any, &|s| s.open_loop_pdms.map_or("–".into(), |v| format!("{v:.3}"))),
                cell(nr, &|s| format!("{:.3}", s.score)),
                cell(r, &|s| format!("{:.3}", s.score)),
                pair(&|s| pct(share(s, "collision"))),
                pair(&|s| pct(share(s, "off_road"))),
                pair(&|s| pct(share(s, "stalled"))),
                pair(&|s| format!("{:.3}", s.ep)),
                pair(&|s| s.episodes.to_string()),
            );
        }
        if let Some(s) = summaries.first() {
            let _ = writeln!(
                out,
                "| expert (its own log) | – | {:.3} | {:.3} | | | | | {} |",
                s.expert_score, s.expert_score, s.episodes
            );
        }
        for (p, why) in unavailable {
            let _ = writeln!(out, "| {p} | {why} | | | | | | | |");
        }
    }

    /// The score per layout and per scenario tag, a column per planner (NR / R).
    fn scenario_table(&self, out: &mut String) {
        let (summaries, planners) = (self.summaries, &self.planners);
        // (layout?, name) of every row, layouts first.
        let mut keys: Vec<(bool, String)> = vec![];
        for s in summaries {
            let rows = s
                .by_layout
                .keys()
                .map(|k| (true, k))
                .chain(s.by_tag.keys().map(|k| (false, k)));
            for (layout, k) in rows {
                if !keys.iter().any(|(l, n)| *l == layout && n == k) {
                    keys.push((layout, k.clone()));
                }
            }
        }
        keys.sort_by(|a, b| b.0.cmp(&a.0).then_with(|| a.1.cmp(&b.1)));
        let _ = writeln!(out, "| scenario | n | {} |", planners.join(" | "));
        let _ = writeln!(out, "| --- | --- |{}", " --- |".repeat(planners.len()));
        for (layout, k) in &keys {
            let get = |s: &Summary| if *layout { s.by_layout.get(k) } else { s.by_tag.get(k) }.copied();
            let n = summaries.iter().filter_map(get).map(|m| m.n).max().unwrap_or(0);
            let cols: Vec<String> = planners
                .iter()
                .map(|p| {
                    let [nr, r] = self.both(p);
                    let f = |s: Option<&Summary>| s.and_then(get).map_or("–".into(), |m| format!("{:.2}", m.mean));
                    format!("{} / {}", f(nr), f(r))
                })
                .collect();
            let what = if *layout { "layout" } else { "tag" };
            let _ = writeln!(out, "| {what} {k} | {n} | {} |", cols.join(" | "));
        }
    }

    /// Pearson's r between open-loop PDMS and closed-loop score, across planners and across
    /// each planner's episodes.
    fn correlations(&self, out: &mut String) {
        let summaries = self.summaries;
        for a in [AgentMode::NonReactive, AgentMode::Reactive] {
            let rows: Vec<&Summary> = summaries
                .iter()
                .filter(|s| s.agents == a && s.open_loop_pdms.is_some())
                .collect();
            let across: Vec<(f64, f64)> = rows
                .iter()
                .filter_map(|s| s.open_loop_pdms.map(|p| (p, s.score)))
                .collect();
            let within: Vec<String> = rows
                .iter()
                .map(|s| {
                    let r = s.pdms_score_correlation.map_or("n/a".into(), |r| format!("{r:.2}"));
                    format!("{} r = {r}", s.planner)
                })
                .collect();
            let r = pearson(&across).map_or("n/a (under 3 planners)".into(), |r| format!("{r:.2}"));
            let _ = writeln!(
                out,
                "- {}: across planners (means) Pearson r = {r}; across episodes, per planner: {}",
                a.name(),
                within.join(", ")
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::AgentClass;

    fn metrics(score: f64) -> EpisodeMetrics {
        EpisodeMetrics {
            nc: if score > 0.0 { 1.0 } else { 0.0 },
            dac: 1.0,
            ddc: 1.0,
            wrong_way: 0.0,
            making_progress: 1.0,
            progress: 50.0,
            expert_progress: 60.0,
            ep: 0.8,
            ttc: 1.0,
            speed_limit: 1.0,
            max_overspeed: 0.0,
            comfort: 1.0,
            comfort_broken: vec![],
            score,
            collision_time: None,
            ttc_time: None,
            off_road_time: None,
        }
    }

    fn report(index: usize, planner: &str, agents: AgentMode, score: f64, end: EpisodeEnd) -> EpisodeReport {
        EpisodeReport {
            index,
            id: 100 + index as u64,
            layout: if index.is_multiple_of(2) {
                Layout::Straight
            } else {
                Layout::Merge
            },
            tags: vec![SceneTag::Cyclist],
            planner: planner.into(),
            agents,
            end,
            seconds: 15.0,
            metrics: metrics(score),
            expert: metrics(0.9),
            open_loop_pdms: Some(score),
            timing: Timing {
                log_s: 0.1,
                log_ticks: 150,
                world_s: 0.5,
                planner_s: 1.0,
                planner_calls: 30,
            },
            path: vec![],
        }
    }

    fn run(planner: &str, agents: AgentMode, scores: [f64; 3]) -> Vec<EpisodeReport> {
        let crash = EpisodeEnd::Collision {
            tick: 40,
            id: 7,
            class: AgentClass::Vehicle,
        };
        vec![
            report(0, planner, agents, scores[0], EpisodeEnd::Completed),
            report(1, planner, agents, scores[1], EpisodeEnd::Completed),
            report(2, planner, agents, scores[2], crash),
        ]
    }

    #[test]
    fn a_summary_means_the_scores_and_lists_what_ended_each_episode() {
        let s = Summary::of(&run("a", AgentMode::Reactive, [1.0, 0.5, 0.0])).unwrap();
        assert_eq!((s.episodes, s.score, s.nc), (3, 0.5, 2.0 / 3.0));
        assert_eq!(s.ends["completed"], vec!["0:100", "1:101"]);
        assert_eq!(s.ends["collision"], vec!["2:102"]);
        assert_eq!(s.by_layout["straight"], Mean { n: 2, mean: 0.5 });
        assert_eq!(s.by_layout["merge"], Mean { n: 1, mean: 0.5 });
        assert_eq!(s.by_tag["cyclist"], Mean { n: 3, mean: 0.5 });
        assert!((s.pdms_score_correlation.unwrap() - 1.0).abs() < 1e-12);
        // 45 simulated s over 4.5 s of world and planner; 0.3 s of log for 45 s.
        assert!((s.episode_speed - 10.0).abs() < 1e-9 && (s.world_speed - 150.0).abs() < 1e-9);
        assert!((s.planner_call_ms - 1e3 / 30.0).abs() < 1e-9);
    }

    #[test]
    fn a_summary_refuses_reports_of_another_planner_or_mode() {
        let mut reports = run("a", AgentMode::Reactive, [1.0, 0.5, 0.0]);
        reports[1].agents = AgentMode::NonReactive;
        assert!(Summary::of(&reports).unwrap_err().contains("episode 1"));
        assert!(Summary::of(&[]).is_err());
    }

    #[test]
    fn pearson_is_one_on_a_rising_line_and_undefined_without_spread() {
        assert!((pearson(&[(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)]).unwrap() - 1.0).abs() < 1e-12);
        assert!((pearson(&[(0.0, 5.0), (1.0, 3.0), (2.0, 1.0)]).unwrap() + 1.0).abs() < 1e-12);
        assert_eq!(pearson(&[(0.0, 1.0), (1.0, 1.0), (2.0, 1.0)]), None);
        assert_eq!(pearson(&[(0.0, 1.0), (1.0, 2.0)]), None);
    }

    #[test]
    fn the_comparison_gives_each_planner_one_row_of_both_modes_and_layouts_before_tags() {
        let summaries = [
            Summary::of(&run("a", AgentMode::NonReactive, [1.0, 0.5, 0.0])).unwrap(),
            Summary::of(&run("a", AgentMode::Reactive, [1.0, 1.0, 0.0])).unwrap(),
            Summary::of(&run("b", AgentMode::Reactive, [0.0, 0.0, 0.3])).unwrap(),
        ];
        let table = comparison(&summaries, &[("c", "not served")]);
        let row = |p: &str| table.lines().find(|l| l.starts_with(&format!("| {p} |"))).unwrap();
        assert_eq!(
            row("a"),
            "| a | 0.500 | 0.500 | 0.667 | 33 % / 33 % | 0 % / 0 % | 0 % / 0 % | 0.800 / 0.800 | 3 / 3 |"
        );
        assert!(row("b").starts_with("| b | 0.100 | – | 0.100 |"), "{}", row("b"));
        assert!(row("c").contains("not served"));
        let at = |s: &str| table.find(s).unwrap();
        assert!(at("| layout merge |") < at("| layout straight |"));
        assert!(at("| layout straight |") < at("| tag cyclist |"));
        assert!(
            table.contains("| layout straight | 2 | 0.50 / 0.50 | – / 0.15 |"),
            "{table}"
        );
    }
}
