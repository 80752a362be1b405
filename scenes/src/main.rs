//! `scenes`: generate, inspect and score the synthetic driving world.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use tisa_scenes::shard::{self, Split};

#[derive(Parser)]
#[command(
    name = "scenes",
    about = "The synthetic driving world of the TISA toolkit: generate dataset shards, look at them, score baselines"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Generate `count` scenes of a split into checksummed shards (1000 scenes per file), on all cores.
    Generate(GenerateArgs),
    /// Counts by layout, command, speed, agents, classes and tags, and how many segments label inference filters.
    Stats(StatsArgs),
    /// PDM score (NAVSIM v1.1) of a baseline planner over a dataset: NC, DAC, TTC, C, EP, PDMS.
    Score(ScoreArgs),
    /// Reaction probes on a baseline planner: each family's reaction rate, false stops and how
    /// far the plan moves when the thing is removed.
    Probe(ProbeArgs),
    /// NAVSIM-style curation: keep the scenes constant velocity does not solve (PDMS < 0.8)
    /// and the expert does (≥ 0.8); writes curated shards and `curation.json` into `--out`.
    Curate(CurateArgs),
    /// Draw one scene: BEV map with agents and futures, LiDAR raster, camera image, side by side.
    Show(ShowArgs),
}

#[derive(Args)]
struct GenerateArgs {
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// train, val or test: each split draws from its own seed range.
    #[arg(long, value_parser = one_of::<Split>(&Split::NAMES))]
    split: Split,
    #[arg(long)]
    count: usize,
    /// User seed (0 ..= 16777215); the same seed gives byte-identical shards.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// World version: 4 (default) adds reaction scenes (stopped and braking leads) to 3; 5
    /// adds pedestrians who step onto a zebra without waiting, and stopped leads the expert
    /// noticed 1.5–3 s before t (so it is slow or standing behind them).
    #[arg(long, default_value_t = tisa_scenes::generate::WORLD_VERSION)]
    world: u8,
}

#[derive(Args)]
struct StatsArgs {
    #[arg(long)]
    data: PathBuf,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ScoreArgs {
    #[arg(long)]
    data: PathBuf,
    /// expert (the GT), pdm-closed, pdm-closed-oracle, constant-velocity or stop.
    #[arg(long, value_parser = one_of::<tisa_scenes::baselines::Planner>(&tisa_scenes::baselines::Planner::NAMES))]
    planner: tisa_scenes::baselines::Planner,
    /// Score only the first N scenes.
    #[arg(long)]
    limit: Option<usize>,
    /// The PDM-Closed that normalises EP: `pdm-closed` (NAVSIM's, constant-velocity
    /// forecasts) or `pdm-closed-oracle` (the true futures; this project's before).
    #[arg(long, value_enum, default_value = "pdm-closed")]
    reference: Reference,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ProbeArgs {
    /// pdm-closed, pdm-closed-oracle, constant-velocity or stop.
    #[arg(long, value_parser = one_of::<tisa_scenes::baselines::Planner>(&tisa_scenes::baselines::Planner::NAMES))]
    planner: tisa_scenes::baselines::Planner,
    /// The full set (the report's); by default the small one the tests run.
    #[arg(long)]
    full: bool,
    /// Print the families as one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct CurateArgs {
    #[arg(long)]
    data: PathBuf,
    /// An empty folder for the curated split.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, default_value_t = 0.8)]
    max_constant_velocity: f64,
    #[arg(long, default_value_t = 0.8)]
    min_expert: f64,
    /// Stop once this many scenes are kept (the first ones in the source's order).
    #[arg(long)]
    max_kept: Option<usize>,
    /// Keep only scenes carrying one of these tags (comma-separated, e.g.
    /// `stopped_lead,braking_lead`; `scenes stats` lists them).
    #[arg(long, value_delimiter = ',', value_parser = parse_tag)]
    tags: Vec<tisa_scenes::SceneTag>,
}

#[derive(Args)]
struct ShowArgs {
    /// Dataset directory (shards); without it, `--seed` generates the scene on the fly.
    #[arg(long)]
    data: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    index: usize,
    /// Generator seed of a scene to draw instead of one from `--data`.
    #[arg(long)]
    seed: Option<u64>,
    #[arg(long)]
    out: PathBuf,
}

/// A parser that lists `names` in the help and parses the chosen one with `T`'s `FromStr`.
fn one_of<T>(names: &'static [&'static str]) -> impl clap::builder::TypedValueParser<Value = T>
where
    T: std::str::FromStr<Err = String> + Clone + Send + Sync + 'static,
{
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(names).try_map(|s| s.parse::<T>())
}

/// A scene tag by its name (`stopped_lead`).
fn parse_tag(name: &str) -> Result<tisa_scenes::SceneTag, String> {
    use tisa_scenes::SceneTag;
    SceneTag::ALL.iter().copied().find(|t| t.name() == name).ok_or_else(|| {
        let names: Vec<&str> = SceneTag::ALL.iter().map(|t| t.name()).collect();
        format!("unknown scene tag `{name}`; the tags are {}", names.join(", "))
    })
}

fn load_scene(data: &Option<PathBuf>, index: usize, seed: Option<u64>) -> Result<tisa_scenes::Scene> {
    match (data, seed) {
        (Some(dir), None) => Ok(tisa_scenes::Dataset::open(dir)?.get(index)?),
        (None, Some(seed)) => Ok(tisa_scenes::generate(seed)),
        _ => bail!("give exactly one of --data DIR (with --index) or --seed S"),
    }
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Generate(args) => run_generate(args),
        Cmd::Stats(args) => run_stats(args),
        Cmd::Score(args) => run_score(args),
        Cmd::Probe(args) => run_probe(args),
        Cmd::Curate(args) => run_curate(args),
        Cmd::Show(args) => run_show(args),
    }
}

/// `scenes generate`.
fn run_generate(
    GenerateArgs {
        out,
        split,
        count,
        seed,
        threads,
        world,
    }: GenerateArgs,
) -> Result<()> {
    if let Some(t) = threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting up the thread pool")?;
    }
    if count == 0 {
        bail!("--count must be at least 1");
    }
    let bar = ProgressBar::new(count as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} scenes ({per_sec}, eta {eta})")
            .context("progress style")?,
    );
    let start = std::time::Instant::now();
    let cfg = tisa_scenes::GenConfig::for_version(world).map_err(anyhow::Error::msg)?;
    let generated = shard::generate_shards(&out, split, count, seed, &cfg, &|n| bar.set_position(n))?;
    bar.finish();
    let files = &generated.files;
    let bytes: u64 = files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum();
    let kept = match generated.kept {
        0 => String::new(),
        k => format!(", {k} of them kept from an earlier run"),
    };
    println!(
        "wrote {count} {} scenes in {} shard(s){kept} to {} ({:.1} MB) in {:.1} s",
        split.name(),
        files.len(),
        out.display(),
        bytes as f64 / 1e6,
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// `scenes stats`.
fn run_stats(StatsArgs { data, json }: StatsArgs) -> Result<()> {
    let ds = tisa_scenes::Dataset::open(&data)?;
    let (h, l, b) = (
        tisa_core::Horizon::default(),
        tisa_core::LabelConfig::default(),
        tisa_core::ActionBins::default(),
    );
    let mut stats = tisa_scenes::stats::Stats::default();
    for scene in ds.iter() {
        stats.add(&scene?, &h, &l, &b);
    }
    stats.finish();
    println!("{} scenes ({}) in {}", stats.scenes, ds.split().name(), data.display());
    for (name, map) in [
        ("layout", &stats.layouts),
        ("command", &stats.commands),
        ("speed m/s", &stats.speeds),
        ("agents", &stats.agents),
        ("classes", &stats.classes),
        ("tags", &stats.tags),
    ] {
        let parts: Vec<String> = map.iter().map(|(k, v)| format!("{k}: {v}")).collect();
        println!("  {name:<10} {}", parts.join(", "));
    }
    println!(
        "  mean speed {:.2} m/s, mean agents {:.1}",
        stats.mean_speed, stats.mean_agents
    );
    println!(
        "  label inference: {} of {} segments filtered ({:.2}%) {:?}, mean error {:.3} m, max {:.3} m",
        stats.label_filtered,
        stats.scenes - stats.unusable,
        100.0 * stats.label_filtered_fraction,
        stats.label_filtered_reasons,
        stats.mean_label_error,
        stats.max_label_error
    );
    if json {
        println!("{}", serde_json::to_string(&stats)?);
    }
    Ok(())
}

/// `scenes score`.
fn run_score(
    ScoreArgs {
        data,
        planner,
        limit,
        reference,
        json,
    }: ScoreArgs,
) -> Result<()> {
    score(&data, planner, limit, reference.forecast(), json)
}

/// `scenes probe`.
fn run_probe(ProbeArgs { planner, full, json }: ProbeArgs) -> Result<()> {
    probe(planner, full, json)
}

/// `scenes curate`.
fn run_curate(
    CurateArgs {
        data,
        out,
        max_constant_velocity,
        min_expert,
        max_kept,
        tags,
    }: CurateArgs,
) -> Result<()> {
    let ds = tisa_scenes::Dataset::open(&data)?;
    let rule = tisa_scenes::curate::CurationRule {
        max_constant_velocity,
        min_expert,
        max_kept,
        tags,
    };
    let bar = ProgressBar::new(ds.len() as u64);
    let start = std::time::Instant::now();
    let report = tisa_scenes::curate::curate(&ds, &out, &rule, &|n| bar.set_position(n))?;
    bar.finish_and_clear();
    println!(
        "curated {} ({} scenes) into {} in {:.1} s\n\n{}",
        data.display(),
        report.scenes,
        out.display(),
        start.elapsed().as_secs_f64(),
        report.table()
    );
    Ok(())
}

/// `scenes show`.
fn run_show(ShowArgs { data, index, seed, out }: ShowArgs) -> Result<()> {
    let scene = load_scene(&data, index, seed)?;
    let cfg = tisa_scenes::ExampleConfig {
        bev: tisa_core::BevConfig {
            intensity_channel: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let img = tisa_scenes::picture::show(&scene, &cfg);
    img.save(&out).with_context(|| format!("writing {}", out.display()))?;
    println!(
        "scene {} ({}, command {}, {} agents) drawn to {}",
        scene.id,
        scene.layout.name(),
        scene.ego.command.name(),
        scene.agents.len(),
        out.display()
    );
    Ok(())
}

/// `scenes probe`: a baseline's plans of every probe case, with and without the thing.
fn probe(planner: tisa_scenes::baselines::Planner, full: bool, json: bool) -> Result<()> {
    use rayon::prelude::*;
    use tisa_scenes::baselines::Planner;
    use tisa_scenes::probe::{evaluate, probe_set, Size, HORIZON};
    if planner == Planner::Expert {
        bail!("probe scenes have no recorded future: the expert has no plan for them");
    }
    let cases = probe_set(if full { Size::Full } else { Size::Small });
    let scorer = tisa_scenes::PdmScorer::default();
    let plan = |scene: &tisa_scenes::Scene| -> Result<tisa_core::Trajectory> {
        let prepared = scorer.prepare(scene)?;
        Ok(tisa_scenes::baselines::plan(planner, scene, &prepared, HORIZON)?)
    };
    let start = std::time::Instant::now();
    let with = cases.par_iter().map(|c| plan(&c.with)).collect::<Result<Vec<_>>>()?;
    let without = cases.par_iter().map(|c| plan(&c.without)).collect::<Result<Vec<_>>>()?;
    let report = evaluate(&cases, &with, &without).map_err(anyhow::Error::msg)?;
    println!(
        "{} on {} probe cases ({:.1} s)\n\n{}",
        planner.name(),
        cases.len(),
        start.elapsed().as_secs_f64(),
        report.tables()
    );
    if json {
        println!("{}", serde_json::to_string(&report.families)?);
    }
    Ok(())
}

/// The EP reference, as the command line names it.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Reference {
    PdmClosed,
    PdmClosedOracle,
}

impl Reference {
    fn forecast(self) -> tisa_scenes::forecast::Forecast {
        match self {
            Reference::PdmClosed => tisa_scenes::forecast::Forecast::ConstantVelocity,
            Reference::PdmClosedOracle => tisa_scenes::forecast::Forecast::Oracle,
        }
    }
}

fn score(
    data: &std::path::Path,
    planner: tisa_scenes::baselines::Planner,
    limit: Option<usize>,
    reference: tisa_scenes::forecast::Forecast,
    json: bool,
) -> Result<()> {
    use rayon::prelude::*;
    let ds = tisa_scenes::Dataset::open(data)?;
    let n = limit.unwrap_or(ds.len()).min(ds.len());
    let scorer = tisa_scenes::PdmScorer::new(tisa_scenes::score::PdmConfig {
        reference,
        ..Default::default()
    });
    let bar = ProgressBar::new(n as u64);
    let start = std::time::Instant::now();
    let results: Vec<tisa_scenes::PdmResult> = (0..n)
        .into_par_iter()
        .map(|i| {
            let scene = ds.get(i)?;
            let prepared = scorer.prepare(&scene)?;
            let plan = tisa_scenes::baselines::plan(planner, &scene, &prepared, scorer.config.horizon)?;
            bar.inc(1);
            Ok(prepared.score(&plan)?)
        })
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    let s = tisa_scenes::PdmSummary::of(&results);
    println!(
        "{} on {} scenes of {} ({:.1} s), EP reference {:?} PDM-Closed",
        planner.name(),
        s.scenes,
        data.display(),
        start.elapsed().as_secs_f64(),
        reference
    );
    println!("| planner | NC | DAC | TTC | C | EP | PDMS |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    println!(
        "| {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
        planner.name(),
        s.nc,
        s.dac,
        s.ttc,
        s.c,
        s.ep,
        s.pdms
    );
    if json {
        let obj = serde_json::json!({
            "planner": planner.name(), "scenes": s.scenes, "nc": s.nc, "dac": s.dac, "ttc": s.ttc, "c": s.c, "ep": s.ep, "pdms": s.pdms
        });
        println!("{obj}");
    }
    Ok(())
}
