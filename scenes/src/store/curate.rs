//! NAVSIM-style curation of a split: the scenes that constant velocity already solves
//! (PDMS ≥ 0.8) are dropped, and so are those the expert fails (PDMS < 0.8), so that what
//! remains needs a planner that looks at its surroundings and is solvable by the log.
//! A rule may also keep only the scenes of some tags (the reaction scenes, for targeted
//! preference data).

use crate::baselines::{constant_velocity, expert};
use crate::error::SceneError;
use crate::pdm_score::PdmScorer;
use crate::scene::{Scene, SceneTag};
use crate::shard::{Dataset, ShardHeader, ShardWriter, EXTENSION, SCENES_PER_SHARD};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The thresholds (NAVSIM's navtest: 0.8 both).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CurationRule {
    /// Scenes where constant velocity scores at least this are dropped as easy.
    pub max_constant_velocity: f64,
    /// Scenes where the expert scores less than this are dropped as unsolved.
    pub min_expert: f64,
    /// Stop once this many scenes are kept (the first ones, in the source's order).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_kept: Option<usize>,
    /// When not empty, only scenes carrying at least one of these tags can be kept.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub tags: Vec<SceneTag>,
}

impl Default for CurationRule {
    fn default() -> Self {
        CurationRule {
            max_constant_velocity: 0.8,
            min_expert: 0.8,
            max_kept: None,
            tags: Vec::new(),
        }
    }
}

/// Why a scene was dropped, or that it was kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Kept,
    /// Constant velocity scores ≥ the rule's maximum.
    ConstantVelocitySolves,
    /// The expert scores < the rule's minimum.
    ExpertFails,
    /// The scene carries none of the rule's tags (it is not scored).
    Untagged,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CurationReport {
    pub source: PathBuf,
    pub rule: CurationRule,
    pub scenes: usize,
    pub kept: usize,
    pub dropped_constant_velocity_solves: usize,
    pub dropped_expert_fails: usize,
    #[serde(skip_serializing_if = "is_zero")]
    pub dropped_untagged: usize,
    /// Scenes carrying each tag, and how many of them were kept.
    pub tags: BTreeMap<String, (usize, usize)>,
    /// Mean PDMS of constant velocity and of the expert on the kept scenes.
    pub kept_constant_velocity_pdms: f64,
    pub kept_expert_pdms: f64,
    pub files: Vec<PathBuf>,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The verdict on one scene, and the two scores it rests on (constant velocity, expert; both
/// NaN for a scene the rule's tags drop unscored).
pub fn judge(
    scene: &crate::scene::Scene,
    scorer: &PdmScorer,
    rule: &CurationRule,
) -> Result<(Verdict, f64, f64), SceneError> {
    if !rule.tags.is_empty() && !scene.tags.iter().any(|t| rule.tags.contains(t)) {
        return Ok((Verdict::Untagged, f64::NAN, f64::NAN));
    }
    let prepared = scorer.prepare(scene)?;
    let horizon = scorer.config.horizon;
    let cv = prepared.score(&constant_velocity(scene, horizon))?.pdms;
    let ex = prepared.score(&expert(scene, horizon)?)?.pdms;
    let verdict = if cv >= rule.max_constant_velocity {
        Verdict::ConstantVelocitySolves
    } else if ex < rule.min_expert {
        Verdict::ExpertFails
    } else {
        Verdict::Kept
    };
    Ok((verdict, cv, ex))
}

/// Curates `source` into `out` (shards marked curated, of the source's split and world), in
/// parallel on rayon's pool; `progress` gets the number of scenes judged so far. `out` must
/// not hold shards already.
pub fn curate(
    source: &Dataset,
    out: &Path,
    rule: &CurationRule,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<CurationReport, SceneError> {
    use rayon::prelude::*;
    refuse_shards_in(out)?;
    let scorer = PdmScorer::default();
    let done = std::sync::atomic::AtomicU64::new(0);
    let mut report = CurationReport::empty(source, rule);
    let mut shards = CuratedShards {
        out,
        header: source.shards()[0].header,
        writer: None,
    };
    let full = |report: &CurationReport| rule.max_kept.is_some_and(|m| report.kept >= m);
    'shards: for start in (0..source.len()).step_by(SCENES_PER_SHARD) {
        if full(&report) {
            report.scenes = start;
            break;
        }
        let end = (start + SCENES_PER_SHARD).min(source.len());
        let judged = (start..end)
            .into_par_iter()
            .map(|i| {
                let scene = source.get(i)?;
                let (verdict, cv, ex) = judge(&scene, &scorer, rule)?;
                progress(done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1);
                Ok((scene, verdict, cv, ex))
            })
            .collect::<Result<Vec<_>, SceneError>>()?;
        for (j, (scene, verdict, cv, ex)) in judged.into_iter().enumerate() {
            if full(&report) {
                // The scenes judged: those before the one that would have been the next kept.
                report.scenes = start + j;
                break 'shards;
            }
            if verdict == Verdict::Kept {
                if let Some(file) = shards.push(&scene, report.kept)? {
                    report.files.push(file);
                }
            }
            report.count(&scene, verdict, cv, ex);
        }
    }
    if let Some(file) = shards.finish()? {
        report.files.push(file);
    }
    if report.kept > 0 {
        report.kept_constant_velocity_pdms /= report.kept as f64;
        report.kept_expert_pdms /= report.kept as f64;
    }
    let json = serde_json::to_string_pretty(&report).map_err(|e| SceneError::Config(e.to_string()))?;
    let summary = out.join("curation.json");
    std::fs::write(&summary, json).map_err(|e| SceneError::io(&summary, e))?;
    Ok(report)
}

/// Creates `out` if need be, and refuses it if it holds shards already.
fn refuse_shards_in(out: &Path) -> Result<(), SceneError> {
    std::fs::create_dir_all(out).map_err(|e| SceneError::io(out, e))?;
    let existing = std::fs::read_dir(out)
        .map_err(|e| SceneError::io(out, e))?
        .filter_map(|e| e.ok())
        .any(|e| e.path().extension().is_some_and(|x| x == EXTENSION));
    if existing {
        return Err(SceneError::shard(
            out,
            "already holds shards: curate into an empty folder".to_string(),
        ));
    }
    Ok(())
}

/// The kept scenes' shards, a new one every [`SCENES_PER_SHARD`] scenes, each with the source's
/// split, seed and world and marked curated.
struct CuratedShards<'a> {
    out: &'a Path,
    header: ShardHeader,
    writer: Option<ShardWriter>,
}

impl CuratedShards<'_> {
    /// Writes the `kept`-th kept scene; returns the shard it finished to start a new one, if any.
    fn push(&mut self, scene: &Scene, kept: usize) -> Result<Option<PathBuf>, SceneError> {
        let mut finished = None;
        if self.writer.is_none() || kept.is_multiple_of(SCENES_PER_SHARD) {
            if let Some(w) = self.writer.take() {
                finished = Some(w.finish()?);
            }
            let k = kept / SCENES_PER_SHARD;
            let split = self.header.split;
            let path = self.out.join(format!("{}-curated-{k:05}.{EXTENSION}", split.name()));
            let mut w = ShardWriter::create(&path, split, self.header.seed, kept as u64)?;
            w.set_origin(self.header.world, true);
            self.writer = Some(w);
        }
        if let Some(w) = self.writer.as_mut() {
            w.push(scene)?;
        }
        Ok(finished)
    }

    /// Finishes the last shard, if there is one.
    fn finish(self) -> Result<Option<PathBuf>, SceneError> {
        self.writer.map(ShardWriter::finish).transpose()
    }
}

impl CurationReport {
    /// Nothing judged yet.
    fn empty(source: &Dataset, rule: &CurationRule) -> CurationReport {
        CurationReport {
            source: source.dir().to_path_buf(),
            rule: rule.clone(),
            scenes: source.len(),
            kept: 0,
            dropped_constant_velocity_solves: 0,
            dropped_expert_fails: 0,
            dropped_untagged: 0,
            tags: BTreeMap::new(),
            kept_constant_velocity_pdms: 0.0,
            kept_expert_pdms: 0.0,
            files: vec![],
        }
    }

    /// Counts one judged scene: its tags, its verdict, and for a kept one its two scores.
    fn count(&mut self, scene: &Scene, verdict: Verdict, cv: f64, ex: f64) {
        for tag in &scene.tags {
            let e = self.tags.entry(tag_name(*tag)).or_default();
            e.0 += 1;
            e.1 += usize::from(verdict == Verdict::Kept);
        }
        match verdict {
            Verdict::ConstantVelocitySolves => self.dropped_constant_velocity_solves += 1,
            Verdict::ExpertFails => self.dropped_expert_fails += 1,
            Verdict::Untagged => self.dropped_untagged += 1,
            Verdict::Kept => {
                self.kept += 1;
                self.kept_constant_velocity_pdms += cv;
                self.kept_expert_pdms += ex;
            }
        }
    }
}

fn tag_name(tag: SceneTag) -> String {
    tag.name().to_string()
}

impl CurationReport {
    /// How many remain and why the others were dropped, as Markdown.
    pub fn table(&self) -> String {
        let pct = |n: usize| 100.0 * n as f64 / self.scenes.max(1) as f64;
        let mut s = format!(
            "| scenes | kept | constant velocity ≥ {} | expert < {} |\n| --- | --- | --- | --- |\n| {} | {} ({:.1} %) | {} ({:.1} %) | {} ({:.1} %) |\n\n",
            self.rule.max_constant_velocity,
            self.rule.min_expert,
            self.scenes,
            self.kept,
            pct(self.kept),
            self.dropped_constant_velocity_solves,
            pct(self.dropped_constant_velocity_solves),
            self.dropped_expert_fails,
            pct(self.dropped_expert_fails)
        );
        if self.dropped_untagged > 0 {
            let tags: Vec<&str> = self.rule.tags.iter().map(|t| t.name()).collect();
            s.push_str(&format!(
                "{} scenes ({:.1} %) carry none of the tags {} and were dropped unscored.\n\n",
                self.dropped_untagged,
                pct(self.dropped_untagged),
                tags.join(", ")
            ));
        }
        s.push_str("| tag | scenes | kept |\n| --- | --- | --- |\n");
        for (tag, (n, kept)) in &self.tags {
            s.push_str(&format!("| {tag} | {n} | {kept} |\n"));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shard::{generate_shards, Split};

    #[test]
    fn the_curated_split_holds_exactly_the_scenes_that_need_a_planner() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        generate_shards(&src, Split::Val, 60, 2, &crate::GenConfig::default(), &|_| {}).unwrap();
        let ds = Dataset::open(&src).unwrap();
        let out = dir.path().join("curated");
        let rule = CurationRule::default();
        let report = curate(&ds, &out, &rule, &|_| {}).unwrap();
        assert_eq!(
            report.kept + report.dropped_constant_velocity_solves + report.dropped_expert_fails,
            60
        );
        assert!(
            report.kept > 0 && report.dropped_constant_velocity_solves > 0,
            "{report:?}"
        );
        let curated = Dataset::open(&out).unwrap();
        assert!(curated.curated());
        assert_eq!(curated.world(), ds.world());
        assert_eq!(curated.len(), report.kept);
        let scorer = PdmScorer::default();
        for scene in curated.iter() {
            let (verdict, cv, ex) = judge(&scene.unwrap(), &scorer, &rule).unwrap();
            assert_eq!(verdict, Verdict::Kept);
            assert!(cv < 0.8 && ex >= 0.8);
        }
        assert!(out.join("curation.json").exists());
        // A second run into the same folder is refused rather than mixed in.
        assert!(curate(&ds, &out, &rule, &|_| {}).is_err());
    }

    #[test]
    fn max_kept_keeps_the_first_scenes_a_full_curation_keeps() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        generate_shards(&src, Split::Val, 40, 2, &crate::GenConfig::default(), &|_| {}).unwrap();
        let ds = Dataset::open(&src).unwrap();
        let all = curate(&ds, &dir.path().join("all"), &CurationRule::default(), &|_| {}).unwrap();
        assert!(all.kept >= 4, "{all:?}");
        let rule = CurationRule {
            max_kept: Some(3),
            ..CurationRule::default()
        };
        let first = curate(&ds, &dir.path().join("first"), &rule, &|_| {}).unwrap();
        assert_eq!(first.kept, 3);
        assert!(first.scenes < ds.len());
        let ids = |p: &str| -> Vec<u64> {
            Dataset::open(dir.path().join(p))
                .unwrap()
                .iter()
                .map(|s| s.unwrap().id)
                .collect()
        };
        assert_eq!(ids("first"), ids("all")[..3]);
    }

    #[test]
    fn a_tag_rule_keeps_exactly_the_kept_scenes_of_those_tags() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("src");
        generate_shards(&src, Split::Train, 80, 2, &crate::GenConfig::default(), &|_| {}).unwrap();
        let ds = Dataset::open(&src).unwrap();
        let all = curate(&ds, &dir.path().join("all"), &CurationRule::default(), &|_| {}).unwrap();
        let tags = vec![SceneTag::StoppedLead, SceneTag::BrakingLead];
        let rule = CurationRule {
            tags: tags.clone(),
            ..CurationRule::default()
        };
        let tagged = curate(&ds, &dir.path().join("tagged"), &rule, &|_| {}).unwrap();
        let scenes = |p: &str| -> Vec<crate::scene::Scene> {
            Dataset::open(dir.path().join(p))
                .map(|d| d.iter().map(|s| s.unwrap()).collect())
                .unwrap_or_default()
        };
        let expected: Vec<u64> = scenes("all")
            .iter()
            .filter(|s| s.tags.iter().any(|t| tags.contains(t)))
            .map(|s| s.id)
            .collect();
        assert!(!expected.is_empty() && expected.len() < all.kept, "{all:?}");
        let got: Vec<u64> = scenes("tagged").iter().map(|s| s.id).collect();
        assert_eq!(got, expected);
        assert_eq!(
            tagged.kept
                + tagged.dropped_constant_velocity_solves
                + tagged.dropped_expert_fails
                + tagged.dropped_untagged,
            80
        );
        assert!(tagged.dropped_untagged > 0);
        assert!(tagged.table().contains("stopped_lead, braking_lead"));
    }
}
