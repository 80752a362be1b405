//! The paper's ablation table (Table III) with seeds: the grid of runs that `scripts/ablation`
//! trains and evaluates, and the table of their means over seeds with each difference paired by
//! seed and its standard error, beside the paper's numbers.
//!
//! The grid is defined here once; the script reads it from `trainer ablation --grid`, and
//! `trainer ablation --runs DIR` reads what the script wrote: `DIR/ROW/seed-S/eval-curated.json`
//! and `eval-test.json` (`trainer eval --json`, or `scenes score --json` for a rule-based
//! planner, which has no seeds and lives in `DIR/ROW/`).

use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::Path;

/// How a row's run is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stage {
    /// Imitation training of a preset (a built-in name or a file under the repository root).
    Train { preset: &'static str },
    /// DPO from another row's run of the same seed, on preferences sampled from that run.
    Dpo {
        from: &'static str,
        config: &'static str,
        naive: bool,
    },
    /// A rule-based planner of `scenes score`: no training, no seeds.
    Score { planner: &'static str },
}

/// One row of the table.
#[derive(Debug, Clone, Copy)]
pub struct Row {
    /// Its directory under the runs directory.
    pub id: &'static str,
    pub section: Section,
    /// The switches, as the paper's columns show them (✓ / ✗), or what the row is.
    pub label: &'static str,
    pub stage: Stage,
    /// The row its difference is measured against.
    pub against: Option<&'static str>,
    /// The paper's NC, DAC, TTC, EP, PDMS (×100), where the paper has the row.
    pub paper: Option<[f64; 5]>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Section {
    /// Table III itself, on the paper's decoder (`small-paper`).
    TableIii,
    /// TISA on and off with the decoder's cross-attention to Env_t on (`small`).
    CrossAttention,
    /// The post-training variants from row 5 beside row 6 (multi-pair DPO, the paper's MOPT):
    /// naive DPO, and both with the winners' NLL.
    PostTraining,
    /// What NAVSIM's tables put beside a planner.
    Baselines,
}

impl Section {
    fn title(self) -> &'static str {
        match self {
            Section::TableIii => "The paper's Table III, on the paper's decoder (`small-paper`: no cross-attention to Env_t)",
            Section::CrossAttention => "TISA with the decoder's cross-attention to Env_t on (`small`)",
            Section::PostTraining => "Post-training from row 5 beside row 6 (multi-pair DPO, the paper's MOPT): naive DPO, and both with the winners' NLL",
            Section::Baselines => "Baselines",
        }
    }
}

const MULTI: &str = "trainer/presets/dpo.json";
const MULTI_NLL: &str = "trainer/presets/dpo-nll.json";

/// The grid, in the order the script runs it (a DPO row after the row it starts from).
pub const GRID: &[Row] = &[
    Row {
        id: "row1-bare",
        section: Section::TableIii,
        label: "OD ✗ · MS ✗ · TISA ✗ · MOPT ✗",
        stage: Stage::Train {
            preset: "trainer/presets/ablations/small-paper-no-aux-tisa-off.json",
        },
        against: None,
        paper: Some([97.6, 93.4, 93.4, 79.5, 85.0]),
    },
    Row {
        id: "row2-od",
        section: Section::TableIii,
        label: "OD ✓ · MS ✗ · TISA ✗ · MOPT ✗",
        stage: Stage::Train {
            preset: "trainer/presets/ablations/small-paper-od-tisa-off.json",
        },
        against: Some("row1-bare"),
        paper: Some([97.4, 92.3, 92.3, 78.0, 83.3]),
    },
    Row {
        id: "row3-od-ms",
        section: Section::TableIii,
        label: "OD ✓ · MS ✓ · TISA ✗ · MOPT ✗",
        stage: Stage::Train {
            preset: "trainer/presets/ablations/small-paper-od-ms-tisa-off.json",
        },
        against: Some("row2-od"),
        paper: Some([97.4, 93.2, 93.0, 78.6, 84.1]),
    },
    Row {
        id: "row4-ms",
        section: Section::TableIii,
        label: "OD ✗ · MS ✓ · TISA ✗ · MOPT ✗",
        stage: Stage::Train {
            preset: "trainer/presets/ablations/small-paper-tisa-off.json",
        },
        against: Some("row1-bare"),
        paper: Some([97.8, 94.4, 93.3, 80.1, 85.6]),
    },
    Row {
        id: "row5-ms-tisa",
        section: Section::TableIii,
        label: "OD ✗ · MS ✓ · TISA ✓ · MOPT ✗",
        stage: Stage::Train { preset: "small-paper" },
        against: Some("row4-ms"),
        paper: Some([98.0, 95.5, 93.8, 81.1, 86.8]),
    },
    Row {
        id: "row6-mopt",
        section: Section::TableIii,
        label: "OD ✗ · MS ✓ · TISA ✓ · MOPT ✓",
        stage: Stage::Dpo {
            from: "row5-ms-tisa",
            config: MULTI,
            naive: false,
        },
        against: Some("row5-ms-tisa"),
        paper: Some([98.4, 97.6, 94.7, 84.8, 89.8]),
    },
    Row {
        id: "xattn-tisa-off",
        section: Section::CrossAttention,
        label: "TISA ✗, cross-attention ✓",
        stage: Stage::Train {
            preset: "trainer/presets/ablations/small-tisa-off.json",
        },
        against: None,
        paper: None,
    },
    Row {
        id: "xattn-tisa",
        section: Section::CrossAttention,
        label: "TISA ✓, cross-attention ✓ (`small`)",
        stage: Stage::Train { preset: "small" },
        against: Some("xattn-tisa-off"),
        paper: None,
    },
    Row {
        id: "dpo-naive",
        section: Section::PostTraining,
        label: "naive DPO (one best-vs-worst pair)",
        stage: Stage::Dpo {
            from: "row5-ms-tisa",
            config: MULTI,
            naive: true,
        },
        against: Some("row5-ms-tisa"),
        paper: None,
    },
    Row {
        id: "dpo-naive-nll",
        section: Section::PostTraining,
        label: "naive DPO + the winners' NLL",
        stage: Stage::Dpo {
            from: "row5-ms-tisa",
            config: MULTI_NLL,
            naive: true,
        },
        against: Some("row5-ms-tisa"),
        paper: None,
    },
    Row {
        id: "dpo-multi-nll",
        section: Section::PostTraining,
        label: "multi-pair DPO + the winners' NLL",
        stage: Stage::Dpo {
            from: "row5-ms-tisa",
            config: MULTI_NLL,
            naive: false,
        },
        against: Some("dpo-naive-nll"),
        paper: None,
    },
    Row {
        id: "ego-mlp",
        section: Section::Baselines,
        label: "ego-status MLP (`ego-mlp`: status only, the same decoder, trained alike)",
        stage: Stage::Train { preset: "ego-mlp" },
        // What the sensors are worth to row 1: NAVSIM puts this MLP beside every planner.
        against: Some("row1-bare"),
        paper: None,
    },
    Row {
        id: "constant-velocity",
        section: Section::Baselines,
        label: "constant velocity",
        stage: Stage::Score {
            planner: "constant-velocity",
        },
        against: None,
        paper: None,
    },
];

/// A claim of the paper and the two rows that test it.
pub struct Claim {
    pub claim: &'static str,
    pub row: &'static str,
    pub against: &'static str,
    /// The paper's difference in PDMS points (×100).
    pub paper_points: f64,
}

pub const CLAIMS: &[Claim] = &[
    Claim {
        claim: "TISA helps (rows 5 vs 4)",
        row: "row5-ms-tisa",
        against: "row4-ms",
        paper_points: 1.2,
    },
    Claim {
        claim: "TISA helps, with cross-attention on",
        row: "xattn-tisa",
        against: "xattn-tisa-off",
        paper_points: 1.2,
    },
    Claim {
        claim: "MOPT helps (rows 6 vs 5)",
        row: "row6-mopt",
        against: "row5-ms-tisa",
        paper_points: 3.0,
    },
    Claim {
        claim: "multi-pair beats naive DPO (row 6 vs naive)",
        row: "row6-mopt",
        against: "dpo-naive",
        paper_points: 0.2,
    },
    Claim {
        claim: "multi-pair beats naive DPO, with the winners' NLL",
        row: "dpo-multi-nll",
        against: "dpo-naive-nll",
        paper_points: 0.2,
    },
    Claim {
        claim: "MS helps (rows 4 vs 1)",
        row: "row4-ms",
        against: "row1-bare",
        paper_points: 0.6,
    },
    Claim {
        claim: "OD hurts (rows 2 vs 1)",
        row: "row2-od",
        against: "row1-bare",
        paper_points: -1.7,
    },
];

/// The grid as tab-separated lines for the script: `ID train PRESET`,
/// `ID dpo FROM CONFIG multi|naive`, `ID score PLANNER`.
pub fn grid_lines() -> String {
    let mut s = String::new();
    for r in GRID {
        let _ = match r.stage {
            Stage::Train { preset } => writeln!(s, "{}\ttrain\t{preset}", r.id),
            Stage::Dpo { from, config, naive } => {
                writeln!(
                    s,
                    "{}\tdpo\t{from}\t{config}\t{}",
                    r.id,
                    if naive { "naive" } else { "multi" }
                )
            }
            Stage::Score { planner } => writeln!(s, "{}\tscore\t{planner}", r.id),
        };
    }
    s
}

/// The PDM figures of one evaluation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pdm {
    pub nc: f64,
    pub dac: f64,
    pub ttc: f64,
    pub ep: f64,
    pub pdms: f64,
}

impl Pdm {
    /// From `trainer eval --json` (`{"pdm": {…}}`) or `scenes score --json` (flat).
    pub fn from_json(v: &serde_json::Value) -> Option<Pdm> {
        let p = v.get("pdm").unwrap_or(v);
        let f = |k: &str| p.get(k).and_then(|x| x.as_f64());
        Some(Pdm {
            nc: f("nc")?,
            dac: f("dac")?,
            ttc: f("ttc")?,
            ep: f("ep")?,
            pdms: f("pdms")?,
        })
    }

    fn read(path: &Path) -> Result<Option<Pdm>> {
        let text = match std::fs::read_to_string(path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
        };
        let v: serde_json::Value =
            serde_json::from_str(text.trim()).with_context(|| format!("{} is not one JSON object", path.display()))?;
        Pdm::from_json(&v)
            .map(Some)
            .with_context(|| format!("{} has no nc, dac, ttc, ep and pdms", path.display()))
    }
}

/// Mean and sample standard deviation over seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub n: usize,
    pub mean: f64,
    /// Undefined (NaN) below two values.
    pub sd: f64,
}

impl Spread {
    pub fn of(values: &[f64]) -> Spread {
        let n = values.len();
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = if n < 2 {
            f64::NAN
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        };
        Spread { n, mean, sd }
    }
}

/// A row's PDMS minus another's, paired by seed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// The mean over the paired seeds of (row − against).
    pub mean: f64,
    /// The standard error of that mean; NaN below two paired seeds.
    pub se: f64,
    /// How many seeds were paired.
    pub seeds: usize,
}

/// `row` − `against` over the seeds both have (`None`: a rule-based planner without seeds, a
/// constant subtracted from every seed of the other). A seed fixes the data order, and the
/// initial weights where two architectures agree, of every row it trains, so what a seed does
/// to all rows alike cancels in the per-seed differences: their spread is what tells an effect
/// from noise, not the rows' own spreads over seeds (which a seed moves together).
pub fn paired_difference(row: &[(Option<u64>, f64)], against: &[(Option<u64>, f64)]) -> Option<Difference> {
    let constant = |list: &[(Option<u64>, f64)]| match list {
        [(None, v)] => Some(*v),
        _ => None,
    };
    let diffs: Vec<f64> = match (constant(row), constant(against)) {
        (Some(a), Some(b)) => vec![a - b],
        (None, Some(b)) => row.iter().map(|(_, a)| a - b).collect(),
        (Some(a), None) => against.iter().map(|(_, b)| a - b).collect(),
        (None, None) => row
            .iter()
            .filter_map(|(seed, a)| {
                let (_, b) = against.iter().find(|(s, _)| s == seed)?;
                Some(a - b)
            })
            .collect(),
    };
    if diffs.is_empty() {
        return None;
    }
    let spread = Spread::of(&diffs);
    Some(Difference {
        mean: spread.mean,
        se: spread.sd / (diffs.len() as f64).sqrt(),
        seeds: diffs.len(),
    })
}

/// The two-sided 5 % critical value of Student's t with `df` degrees of freedom (1.96 beyond
/// the table).
pub fn t_critical(df: usize) -> f64 {
    const T975: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match df {
        0 => f64::INFINITY,
        1..=30 => T975[df - 1],
        _ => 1.96,
    }
}

/// Whether a difference confirms a claim of the given sign, by a paired t-test at 5 %: outside
/// the 95 % interval in the claimed direction holds, outside it against the claim is the
/// opposite, inside it cannot be told from these seeds. (With two seeds the interval is
/// ± 12.7 standard errors: two seeds tell almost nothing.)
pub fn verdict(d: Difference, claimed: f64) -> &'static str {
    if d.seeds < 2 || !d.se.is_finite() {
        return "cannot be told (fewer than two paired seeds)";
    }
    if d.mean.abs() <= t_critical(d.seeds - 1) * d.se || d.mean == 0.0 {
        return "cannot be told (inside the 95 % interval)";
    }
    if d.mean.signum() == claimed.signum() {
        "holds"
    } else {
        "does not hold: the opposite, outside the 95 % interval"
    }
}

/// One row's evaluations on both splits, over the seeds found.
#[derive(Debug, Clone)]
pub struct Measured {
    /// The seed of each evaluation (`None` for a rule-based planner).
    pub seeds: Vec<Option<u64>>,
    pub curated: Vec<Pdm>,
    pub full: Vec<Pdm>,
}

impl Measured {
    /// (seed, PDMS) of each evaluation on one split.
    fn by_seed(&self, curated: bool) -> Vec<(Option<u64>, f64)> {
        let list = if curated { &self.curated } else { &self.full };
        self.seeds.iter().copied().zip(list.iter().map(|p| p.pdms)).collect()
    }
    fn pdms(list: &[Pdm]) -> Option<Spread> {
        (!list.is_empty()).then(|| Spread::of(&list.iter().map(|p| p.pdms).collect::<Vec<_>>()))
    }
    fn mean_of(list: &[Pdm], f: impl Fn(&Pdm) -> f64) -> f64 {
        list.iter().map(f).sum::<f64>() / list.len() as f64
    }
}

/// Reads every seed of every row under `runs` (a seed counts once both splits are evaluated).
pub fn read_runs(runs: &Path) -> Result<Vec<(Row, Measured)>> {
    let mut out = Vec::new();
    for row in GRID {
        let dir = runs.join(row.id);
        let mut m = Measured {
            seeds: Vec::new(),
            curated: Vec::new(),
            full: Vec::new(),
        };
        let mut seeds: Vec<std::path::PathBuf> = match row.stage {
            Stage::Score { .. } => vec![dir.clone()],
            _ => match std::fs::read_dir(&dir) {
                Ok(entries) => entries
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| {
                        p.is_dir()
                            && p.file_name()
                                .and_then(|n| n.to_str())
                                .is_some_and(|n| n.starts_with("seed-"))
                    })
                    .collect(),
                Err(_) => Vec::new(),
            },
        };
        seeds.sort();
        for s in seeds {
            if let (Some(c), Some(f)) = (
                Pdm::read(&s.join("eval-curated.json"))?,
                Pdm::read(&s.join("eval-test.json"))?,
            ) {
                let seed = s
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.strip_prefix("seed-"))
                    .and_then(|n| n.parse().ok());
                m.seeds.push(seed);
                m.curated.push(c);
                m.full.push(f);
            }
        }
        out.push((*row, m));
    }
    Ok(out)
}

fn fmt_spread(s: Option<Spread>) -> String {
    match s {
        None => "–".into(),
        Some(s) if s.sd.is_finite() => format!("{:.3} ± {:.3}", s.mean, s.sd),
        Some(s) => format!("{:.3}", s.mean),
    }
}

fn fmt_diff(d: Difference) -> String {
    let seeds = if d.seeds == 1 {
        "1 seed".to_string()
    } else {
        format!("{} seeds", d.seeds)
    };
    if d.se.is_finite() {
        format!("{:+.3} ± {:.3} ({seeds})", d.mean, d.se)
    } else {
        format!("{:+.3} ({seeds})", d.mean)
    }
}

/// The table in Markdown: per section, each row's seeds, sub-scores (means) and PDMS (mean ±
/// sd over seeds) on the curated split, its difference from the row it is compared with
/// (paired by seed, ± the standard error), the same PDMS on the full split, and the paper's
/// figures; then the paper's claims and whether they hold here.
pub fn table(measured: &[(Row, Measured)], curated_name: &str, full_name: &str) -> String {
    let find = |id: &str| measured.iter().find(|(r, _)| r.id == id).map(|(_, m)| m);
    let diff = |row: &str, against: &str, curated: bool| {
        paired_difference(&find(row)?.by_seed(curated), &find(against)?.by_seed(curated))
    };
    let mut s = String::new();
    let mut section = None;
    for (row, m) in measured {
        if section != Some(row.section) {
            section = Some(row.section);
            let _ = write!(
                s,
                "\n**{}**\n\n| row | seeds | NC | DAC | TTC | EP | PDMS {curated_name} | Δ PDMS vs | PDMS {full_name} | Δ vs | paper NC / DAC / TTC / EP / PDMS |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
                row.section.title()
            );
        }
        let n = m.curated.len();
        let sub = |f: fn(&Pdm) -> f64| {
            if n == 0 {
                "–".into()
            } else {
                format!("{:.3}", Measured::mean_of(&m.curated, f))
            }
        };
        let against = |curated| match (row.against, row.against.and_then(|a| diff(row.id, a, curated))) {
            (Some(a), Some(d)) => format!("{} vs `{a}`", fmt_diff(d)),
            (Some(a), None) => format!("(vs `{a}`)"),
            (None, _) => String::new(),
        };
        let paper = row
            .paper
            .map(|p| {
                format!(
                    "{:.1} / {:.1} / {:.1} / {:.1} / **{:.1}**",
                    p[0], p[1], p[2], p[3], p[4]
                )
            })
            .unwrap_or_default();
        let seeds = match row.stage {
            Stage::Score { .. } if n > 0 => "–".to_string(),
            _ => n.to_string(),
        };
        let _ = writeln!(
            s,
            "| {} (`{}`) | {seeds} | {} | {} | {} | {} | {} | {} | {} | {} | {paper} |",
            row.label,
            row.id,
            sub(|p| p.nc),
            sub(|p| p.dac),
            sub(|p| p.ttc),
            sub(|p| p.ep),
            fmt_spread(Measured::pdms(&m.curated)),
            against(true),
            fmt_spread(Measured::pdms(&m.full)),
            against(false),
        );
    }
    let _ = write!(
        s,
        "\n**The paper's claims** (the difference paired by seed ± its standard error; a paired t-test at 5 %: outside the 95 % interval in the paper's direction holds)\n\n| claim | paper (PDMS points) | here, {curated_name} | verdict | here, {full_name} | verdict |\n| --- | --- | --- | --- | --- | --- |\n"
    );
    for c in CLAIMS {
        let cell = |curated| match diff(c.row, c.against, curated) {
            None => ("not run".to_string(), "cannot be told (not run)"),
            Some(d) if d.se.is_finite() => (
                format!("{:+.1} ± {:.1} ({} seeds)", 100.0 * d.mean, 100.0 * d.se, d.seeds),
                verdict(d, c.paper_points),
            ),
            Some(d) => (format!("{:+.1}", 100.0 * d.mean), verdict(d, c.paper_points)),
        };
        let ((cd, cv), (fd, fv)) = (cell(true), cell(false));
        let _ = writeln!(
            s,
            "| {} | {:+.1} | {cd} | {cv} | {fd} | {fv} |",
            c.claim, c.paper_points
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compared_rows_exist_and_a_dpo_row_starts_from_a_row_run_before_it() {
        for (i, r) in GRID.iter().enumerate() {
            let earlier = |id: &str| GRID[..i].iter().any(|e| e.id == id);
            if let Some(a) = r.against {
                assert!(
                    GRID.iter().any(|e| e.id == a),
                    "{} is compared with {a}, not in the grid",
                    r.id
                );
            }
            if let Stage::Dpo { from, .. } = r.stage {
                assert!(earlier(from), "{} starts from {from}, which is not run before it", r.id);
            }
        }
        for c in CLAIMS {
            assert!(GRID.iter().any(|r| r.id == c.row) && GRID.iter().any(|r| r.id == c.against));
        }
    }

    #[test]
    fn every_preset_of_the_grid_loads_and_rows_1_to_5_differ_from_small_paper_as_their_columns_say() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let load = |p: &str| {
            let path = root.join(p);
            let name = if path.is_file() {
                path.to_str().unwrap().to_string()
            } else {
                p.to_string()
            };
            crate::Preset::load(&name).unwrap_or_else(|e| panic!("{p}: {e}")).model
        };
        for r in GRID {
            if let Stage::Train { preset } = r.stage {
                let m = load(preset);
                if r.section == Section::TableIii {
                    assert!(
                        !m.cross_attention,
                        "{}: the paper's decoder has no cross-attention",
                        r.id
                    );
                    assert_eq!(m.detection, r.label.contains("OD ✓"), "{}", r.id);
                    assert_eq!(m.map_segmentation, r.label.contains("MS ✓"), "{}", r.id);
                    assert_eq!(m.tisa, r.label.contains("TISA ✓"), "{}", r.id);
                }
            }
        }
    }

    #[test]
    fn spreads_differences_and_verdicts() {
        let a = Spread::of(&[0.80, 0.82, 0.84]);
        assert!((a.mean - 0.82).abs() < 1e-12 && (a.sd - 0.02).abs() < 1e-12);
        assert!(Spread::of(&[0.8]).sd.is_nan());
        // Seeds move both rows together: paired, the per-seed differences (0.02, 0.024, 0.016)
        // have a spread of 0.004, where the rows' own spreads are 0.10.
        let row = [(Some(0), 0.62), (Some(1), 0.824), (Some(2), 0.716)];
        let against = [(Some(2), 0.70), (Some(0), 0.60), (Some(1), 0.80)];
        let d = paired_difference(&row, &against).unwrap();
        assert_eq!(d.seeds, 3);
        assert!((d.mean - 0.02).abs() < 1e-12);
        assert!((d.se - 0.004 / 3f64.sqrt()).abs() < 1e-12, "{d:?}");
        // t = 0.02 / 0.0023 = 8.7 > 4.30 (2 degrees of freedom).
        assert_eq!(verdict(d, 1.2), "holds");
        assert!(verdict(d, -1.7).starts_with("does not hold"));
        let within = Difference { mean: 0.009, ..d };
        assert!(verdict(within, 1.2).starts_with("cannot be told (inside"));
        // Two seeds: the same t is inside the interval of one degree of freedom (± 12.7 se).
        let two = Difference { seeds: 2, ..d };
        assert!(verdict(two, 1.2).starts_with("cannot be told (inside"));
        assert_eq!((t_critical(1), t_critical(2), t_critical(100)), (12.706, 4.303, 1.96));
        // Only the seeds both rows have are paired; one is not enough for an error.
        let d = paired_difference(&row, &against[1..2]).unwrap();
        assert_eq!((d.seeds, d.se.is_nan()), (1, true));
        assert!((d.mean - 0.02).abs() < 1e-12);
        assert!(verdict(d, 1.0).contains("fewer than two paired seeds"));
        assert_eq!(paired_difference(&row, &[(Some(7), 0.5)]), None);
        // A rule-based planner has no seeds: a constant subtracted from every seed.
        let d = paired_difference(&row, &[(None, 0.5)]).unwrap();
        assert_eq!(d.seeds, 3);
        assert!((d.mean - ((0.62 + 0.824 + 0.716) / 3.0 - 0.5)).abs() < 1e-12);
    }

    #[test]
    fn the_table_reads_trainer_eval_and_scenes_score_output_and_counts_only_seeds_with_both_splits() {
        let dir = std::env::temp_dir().join(format!("tisa-ablation-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let eval = |pdms: f64| {
            format!(r#"{{"step":1200,"pdm":{{"nc":0.9,"dac":0.9,"ttc":0.8,"c":1.0,"ep":0.7,"pdms":{pdms}}}}}"#)
        };
        let put = |rel: &str, text: &str| {
            let p = dir.join(rel);
            std::fs::create_dir_all(p.parent().unwrap()).unwrap();
            std::fs::write(p, text).unwrap();
        };
        for (s, v) in [(0, 0.70), (1, 0.72), (2, 0.74)] {
            put(&format!("row4-ms/seed-{s}/eval-curated.json"), &eval(v));
            put(&format!("row4-ms/seed-{s}/eval-test.json"), &eval(v + 0.05));
        }
        // Rows 5 (three seeds) and 4 (seeds 0–2) differ by 0.1 and a little noise per seed.
        for (s, v) in [(0, 0.80), (1, 0.83), (2, 0.83)] {
            put(&format!("row5-ms-tisa/seed-{s}/eval-curated.json"), &eval(v));
            put(&format!("row5-ms-tisa/seed-{s}/eval-test.json"), &eval(v + 0.05));
        }
        put("row1-bare/seed-0/eval-curated.json", &eval(0.6)); // the full split not evaluated yet
        put("row4-ms/seed-0.log", "the script's log beside the run"); // not a seed
        put(
            "constant-velocity/eval-curated.json",
            r#"{"c":1.0,"dac":0.82,"ep":0.2,"nc":0.34,"pdms":0.134,"planner":"constant-velocity","scenes":1393,"ttc":0.15}"#,
        );
        put(
            "constant-velocity/eval-test.json",
            r#"{"c":1.0,"dac":0.9,"ep":0.56,"nc":0.65,"pdms":0.539,"ttc":0.56}"#,
        );
        let runs = read_runs(&dir).unwrap();
        let get = |id: &str| &runs.iter().find(|(r, _)| r.id == id).unwrap().1;
        assert_eq!(get("row1-bare").curated.len(), 0);
        assert_eq!(get("row4-ms").curated.len(), 3);
        assert_eq!(get("row4-ms").seeds, [Some(0), Some(1), Some(2)]);
        assert_eq!(get("constant-velocity").seeds, [None]);
        assert_eq!(get("constant-velocity").full[0].pdms, 0.539);
        let t = table(&runs, "curated", "full");
        // Per-seed differences 0.10, 0.11, 0.09: ± 0.01 / √3 (unpaired it would be ± 0.016).
        assert!(
            t.contains("| 0.820 ± 0.017 | +0.100 ± 0.006 (3 seeds) vs `row4-ms` |"),
            "{t}"
        );
        assert!(t.contains("| 97.6 / 93.4 / 93.4 / 79.5 / **85.0** |"), "{t}");
        assert!(
            t.contains("| TISA helps (rows 5 vs 4) | +1.2 | +10.0 ± 0.6 (3 seeds) | holds |"),
            "{t}"
        );
        assert!(t.contains("| OD hurts (rows 2 vs 1) | -1.7 | not run |"), "{t}");
        put("row4-ms/seed-1/eval-test.json", "{not json");
        assert!(read_runs(&dir)
            .unwrap_err()
            .to_string()
            .contains("seed-1/eval-test.json"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
