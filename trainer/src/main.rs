//! `trainer`: imitation training, evaluation, preference data and DPO of the TISA planner.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tisa_core::ModelConfig;
use tisa_trainer::checkpoint::{read_run_config, RunConfig};
use tisa_trainer::data::ExampleSource;
use tisa_trainer::dpo::{train_dpo, DpoConfig, DpoOptions, Pairing};
use tisa_trainer::eval::{evaluate, EvalOptions};
use tisa_trainer::prefs::select::SelectConfig;
use tisa_trainer::prefs::store::{read_prefs, DataInfo};
use tisa_trainer::prefs::{generate_prefs, PrefsOptions, PrefsSummary};
use tisa_trainer::scenes_source::ScenesSource;
use tisa_trainer::train::{train, TrainOptions};
use tisa_trainer::watch::Watcher;
use tisa_trainer::Preset;

mod cli;
use cli::bars::Bars;
use cli::dpo_curves::plot_comparison;

#[derive(Parser)]
#[command(
    name = "trainer",
    about = "Train and evaluate the TISA planner (burn, CPU): imitation, preference data, multi-objective DPO"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Imitation training; resumes from the run's last checkpoint by itself.
    Train(TrainArgs),
    /// Measures how fast examples are rendered from a scenes directory (one thread).
    DataRate(DataRateArgs),
    /// Closed-form evaluation of a run's latest checkpoint on a scenes split.
    Eval(EvalArgs),
    /// Preference data for DPO: sample candidates from a run's latest checkpoint for each scene,
    /// score each with every PDM sub-metric, store them (resumes an interrupted run).
    Prefs(PrefsArgs),
    /// Multi-objective DPO (paper Eq. 3) from an imitation run on stored preferences; resumes
    /// from the run's last checkpoint by itself.
    Dpo(DpoArgs),
    /// The paper's Fig. 3: validation PDMS and DPO loss vs iteration of named DPO runs.
    DpoCurves(DpoCurvesArgs),
    /// A picture of what the policy considers in one scene: N sampled plans coloured by PDMS
    /// (red 0 → green 1) beneath the greedy plan (cyan), over the BEV scene.
    Candidates(CandidatesArgs),
    /// Is the TISA token used? Evaluates the latest checkpoint as trained and with TISA's
    /// attended term removed (Ego_{t+k} = p_k) on the same scenes.
    ProbeTisa(ProbeTisaArgs),
    /// Reaction probes (stopped car, braking lead, pedestrian, parked car, crossing traffic,
    /// lane end), each with and without the thing: reaction rate, false stops, how far the
    /// plan moves when the thing is removed.
    Probe(ProbeArgs),
    /// What a preference directory holds and which pairs it gives.
    PrefsStats(PrefsStatsArgs),
    /// The paper's ablation table with seeds: `--grid` prints the runs `scripts/ablation`
    /// makes; `--runs DIR` prints the table of what it has made so far (Markdown).
    Ablation(AblationArgs),
}

#[derive(Args)]
struct AblationArgs {
    /// Print the grid, one run per line (tab-separated), for scripts/ablation.
    #[arg(long, conflicts_with = "runs")]
    grid: bool,
    /// The runs directory of scripts/ablation.
    #[arg(long, required_unless_present = "grid")]
    runs: Option<PathBuf>,
    /// What the curated and the full test split are called in the table.
    #[arg(long, default_value = "curated")]
    curated_name: String,
    #[arg(long, default_value = "full")]
    full_name: String,
}

#[derive(Args)]
struct TrainArgs {
    /// tiny, small, small-paper, paper, paper-strict, ego-mlp, or the path of a preset JSON file.
    #[arg(long)]
    preset: String,
    /// A `scenes generate` output directory (the train split).
    #[arg(long)]
    data: PathBuf,
    /// The run directory (created; resumed when it has a checkpoint).
    #[arg(long)]
    out: PathBuf,
    /// Total optimiser steps of the run (default: the preset's).
    #[arg(long)]
    steps: Option<usize>,
    /// Compute threads (default: the preset's).
    #[arg(long)]
    threads: Option<usize>,
    /// The seed of the initial weights and the data order (default: the preset's): another
    /// seed is another run of the same recipe.
    #[arg(long)]
    seed: Option<u64>,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct DataRateArgs {
    #[arg(long)]
    preset: String,
    #[arg(long)]
    data: PathBuf,
    #[arg(long, default_value_t = 100)]
    count: usize,
}

#[derive(Args)]
struct EvalArgs {
    #[arg(long)]
    checkpoint: PathBuf,
    #[arg(long)]
    data: PathBuf,
    /// The split the data directory must hold.
    #[arg(long, default_value = "test")]
    split: String,
    /// Evaluate only the first N scenes.
    #[arg(long)]
    limit: Option<usize>,
    /// Scenes per forward pass.
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Write plan-vs-GT pictures of the first scenes here.
    #[arg(long)]
    pictures: Option<PathBuf>,
    /// How many scenes get a picture.
    #[arg(long, default_value_t = 8)]
    picture_count: usize,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct PrefsArgs {
    /// The imitation run to sample from (it becomes the DPO reference policy).
    #[arg(long)]
    checkpoint: PathBuf,
    /// A `scenes generate` directory (the train split).
    #[arg(long)]
    data: PathBuf,
    /// The preference directory to write.
    #[arg(long)]
    out: PathBuf,
    /// Candidates per scene (paper: 128).
    #[arg(long, default_value_t = 128)]
    samples: usize,
    #[arg(long, default_value_t = 1.0)]
    temperature: f32,
    /// Sample from the k most likely actions only (0: all 8192).
    #[arg(long, default_value_t = 0)]
    top_k: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Use only the first N scenes.
    #[arg(long)]
    limit: Option<usize>,
    /// Scenes sampled at once, one per thread.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Also store the greedy plan (first), so that it can be a winner or a loser.
    #[arg(long)]
    include_greedy: bool,
    /// Also store the expert's plan (its action labels, after the greedy plan), so that a
    /// reaction the policy never samples can still be a winner.
    #[arg(long)]
    include_expert: bool,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct DpoArgs {
    /// The imitation run: the initial policy and the frozen reference.
    #[arg(long)]
    from: PathBuf,
    /// A `trainer prefs` directory sampled from that run.
    #[arg(long)]
    prefs: PathBuf,
    /// The scenes the preferences index (the `--data` given to `trainer prefs`; default: the
    /// directory recorded in the preferences).
    #[arg(long)]
    data: Option<PathBuf>,
    /// The DPO run directory.
    #[arg(long)]
    out: PathBuf,
    /// The naive baseline: one best-vs-worst pair per scene.
    #[arg(long)]
    naive: bool,
    /// A DPO config JSON file (default: the paper's settings, see `DpoConfig`).
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long)]
    steps: Option<usize>,
    #[arg(long)]
    beta: Option<f64>,
    /// The seed of the scene order (default: the config's): another seed of the imitation run
    /// it starts from is best paired with its own.
    #[arg(long)]
    seed: Option<u64>,
    /// Validation scenes for the PDMS curve (a val split directory).
    #[arg(long)]
    val_data: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct DpoCurvesArgs {
    /// NAME=RUN_DIR, repeated (e.g. multi-pair=runs/dpo naive=runs/dpo-naive).
    #[arg(long = "run", required = true)]
    runs: Vec<String>,
    /// Writes dpo-val-pdms.png and dpo-loss.png here.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct CandidatesArgs {
    #[arg(long)]
    checkpoint: PathBuf,
    #[arg(long)]
    data: PathBuf,
    #[arg(long, default_value_t = 0)]
    index: usize,
    #[arg(long, default_value_t = 128)]
    samples: usize,
    #[arg(long, default_value_t = 1.0)]
    temperature: f32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct ProbeTisaArgs {
    #[arg(long)]
    checkpoint: PathBuf,
    #[arg(long)]
    data: PathBuf,
    #[arg(long)]
    limit: Option<usize>,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct ProbeArgs {
    #[arg(long)]
    checkpoint: PathBuf,
    /// The full set (the report's); by default the small one the tests run.
    #[arg(long)]
    full: bool,
    /// Write every case's result as JSON here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Draw decisive cases (failures first, up to 3 per family) into this folder: the plan
    /// with the thing in cyan, without it in magenta.
    #[arg(long)]
    pictures: Option<PathBuf>,
    /// Also follow each thing through the encoder (raster, tokens, segmentation head) to see
    /// where it is lost; with `--out`, every case's figures go to `<out>.signal.json`.
    #[arg(long)]
    signal: bool,
    /// Also plan each case from only Ego_t, or only Env_t, of the scene with the thing (the other
    /// from the scene without it): which of the decoder's two inputs carries the reaction.
    #[arg(long)]
    paths: bool,
    /// Print the report as one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct PrefsStatsArgs {
    #[arg(long)]
    prefs: PathBuf,
    #[arg(long)]
    json: bool,
}

/// The scenes in `dir` as the inputs `model` takes; with `split`, another split is refused.
fn open_scenes(dir: &Path, model: &ModelConfig, split: Option<&str>) -> Result<ScenesSource> {
    let source = ScenesSource::open(dir, model).with_context(|| format!("opening {}", dir.display()))?;
    let found = source.dataset().split().name();
    if let Some(split) = split.filter(|s| *s != found) {
        bail!("{} holds the {found} split, not {split}", dir.display());
    }
    Ok(source)
}

/// The config of the run in `run` and the scenes in `dir` opened for its model.
fn run_and_scenes(run: &Path, dir: &Path, split: Option<&str>) -> Result<(RunConfig, ScenesSource)> {
    let config = read_run_config(run)?;
    let source = open_scenes(dir, &config.model, split)?;
    Ok((config, source))
}

/// The watcher of a job: progress bars when stderr is a terminal (status lines when not), curves
/// at each checkpoint.
fn bars() -> Watcher {
    Watcher::new(Bars::new(std::io::stderr().is_terminal()))
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Cmd::Train(args) => run_train(args),
        Cmd::DataRate(args) => run_data_rate(args),
        Cmd::Eval(args) => run_eval(args),
        Cmd::Prefs(args) => run_prefs(args),
        Cmd::Candidates(args) => run_candidates(args),
        Cmd::ProbeTisa(args) => run_probe_tisa(args),
        Cmd::Probe(args) => run_probe(args),
        Cmd::PrefsStats(args) => run_prefs_stats(args),
        Cmd::Dpo(args) => run_dpo(args),
        Cmd::DpoCurves(args) => run_dpo_curves(args),
        Cmd::Ablation(args) => run_ablation(args),
    }
}

/// `trainer train`.
fn run_train(
    TrainArgs {
        preset,
        data,
        out,
        steps,
        threads,
        seed,
        json,
    }: TrainArgs,
) -> Result<()> {
    let mut preset = Preset::load(&preset)?;
    if let Some(seed) = seed {
        preset.train.seed = seed;
    }
    let source = open_scenes(&data, &preset.model, None)?;
    eprintln!(
        "training {} on {} scenes of {} ({}), run {}",
        preset.model.preset,
        source.len(),
        data.display(),
        source.dataset().split().name(),
        out.display()
    );
    let opts = TrainOptions {
        steps,
        stop_after: None,
        watch: bars(),
        threads,
    };
    let report = train(&out, &preset, &data.display().to_string(), Arc::new(source), &opts)?;
    eprintln!(
        "{} steps{} in {:.1} s: {:.1} samples/s, final loss {:.4}, {} examples seen, {} filtered skipped",
        report.steps_done,
        report
            .resumed_from
            .map(|s| format!(" (resumed at step {s})"))
            .unwrap_or_default(),
        report.elapsed_s,
        report.samples_per_s,
        report.final_loss,
        report.examples_seen,
        report.filtered_skipped
    );
    if json {
        println!(
            "{}",
            serde_json::json!({
                "run": report.run_dir.display().to_string(),
                "resumed_from": report.resumed_from,
                "steps_done": report.steps_done,
                "total_steps": report.total_steps,
                "final_loss": report.final_loss,
                "samples_per_s": report.samples_per_s,
                "elapsed_s": report.elapsed_s,
                "examples_seen": report.examples_seen,
                "filtered_skipped": report.filtered_skipped,
            })
        );
    }
    Ok(())
}

/// `trainer data-rate`.
fn run_data_rate(DataRateArgs { preset, data, count }: DataRateArgs) -> Result<()> {
    let preset = Preset::load(&preset)?;
    let source = open_scenes(&data, &preset.model, None)?;
    let n = count.min(source.len());
    let t0 = std::time::Instant::now();
    let mut filtered = 0;
    for i in 0..n {
        filtered += usize::from(source.example(i)?.labels.is_filtered());
    }
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "{n} examples in {dt:.2} s: {:.1} examples/s on one thread ({filtered} filtered)",
        n as f64 / dt
    );
    Ok(())
}

/// `trainer eval`.
fn run_eval(
    EvalArgs {
        checkpoint,
        data,
        split,
        limit,
        batch,
        pictures,
        picture_count,
        json,
    }: EvalArgs,
) -> Result<()> {
    let (_, source) = run_and_scenes(&checkpoint, &data, Some(&split))?;
    let report = evaluate(
        &checkpoint,
        &source,
        &EvalOptions {
            limit,
            batch,
            watch: bars(),
            pictures: pictures.map(|p| (p, picture_count)),
            imitation_metrics: true,
        },
    )?;
    eprintln!("{}", report.table());
    if json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

/// `trainer prefs`.
fn run_prefs(
    PrefsArgs {
        checkpoint,
        data,
        out,
        samples,
        temperature,
        top_k,
        seed,
        limit,
        threads,
        include_greedy,
        include_expert,
        json,
    }: PrefsArgs,
) -> Result<()> {
    let (_, source) = run_and_scenes(&checkpoint, &data, None)?;
    let info = DataInfo {
        dir: data.display().to_string(),
        split: source.dataset().split().name().to_string(),
        scenes: source.len(),
    };
    let opts = PrefsOptions {
        samples,
        temperature,
        top_k,
        seed,
        limit,
        threads,
        include_greedy,
        include_expert,
        watch: bars(),
    };
    let report = generate_prefs(&checkpoint, &source, info, &out, &opts)?;
    let (meta, records) = read_prefs(&out)?;
    let summary = PrefsSummary::of(&records, &SelectConfig::default(), meta.sampling.expert_index());
    eprintln!(
        "{} scenes ({} resumed) in {:.1} s: {:.2} scenes/s\n\n{}",
        report.scenes,
        report.resumed_at,
        report.elapsed_s,
        report.scenes_per_s,
        summary.table()
    );
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    if json {
        println!("{}", serde_json::json!({ "report": report, "summary": summary }));
    }
    Ok(())
}

/// `trainer candidates`.
fn run_candidates(
    CandidatesArgs {
        checkpoint,
        data,
        index,
        samples,
        temperature,
        seed,
        out,
    }: CandidatesArgs,
) -> Result<()> {
    let (config, model) = tisa_trainer::checkpoint::load_model(&checkpoint)?;
    let source = open_scenes(&data, &config, None)?;
    if index >= source.len() {
        bail!("--index {index}: {} holds {} scenes", data.display(), source.len());
    }
    let (img, stats) = tisa_trainer::candidates::scene_candidates_figure(
        &model,
        &source,
        index,
        samples,
        temperature,
        seed,
        (640, 40.0),
    )?;
    img.save(&out).with_context(|| format!("writing {}", out.display()))?;
    eprintln!(
        "scene {index}: greedy PDMS {:.3}; {} samples: best {:.3}, mean {:.3}, {:.0} % with NC = DAC = 1 → {}",
        stats.greedy_pdms,
        stats.samples,
        stats.best_pdms,
        stats.mean_pdms,
        100.0 * stats.safe_fraction,
        out.display()
    );
    Ok(())
}

/// `trainer probe-tisa`.
fn run_probe_tisa(
    ProbeTisaArgs {
        checkpoint,
        data,
        limit,
        json,
    }: ProbeTisaArgs,
) -> Result<()> {
    let (config, model) = tisa_trainer::checkpoint::load_model(&checkpoint)?;
    let source = open_scenes(&data, &config, None)?;
    let opts = EvalOptions {
        limit,
        watch: bars(),
        ..Default::default()
    };
    let label = checkpoint.display().to_string();
    let Some(probe) = tisa_trainer::probe::probe_tisa(&model, &label, 0, &source, &opts)? else {
        bail!("{label} has no residual TISA to probe (TISA off, or the literal reading)");
    };
    eprintln!(
        "as trained:\n{}\nwithout TISA's attended term:\n{}",
        probe.with_tisa.table(),
        probe.without_attended_term.table()
    );
    if json {
        println!("{}", serde_json::to_string(&probe)?);
    }
    Ok(())
}

/// `trainer probe`.
fn run_probe(
    ProbeArgs {
        checkpoint,
        full,
        out,
        pictures,
        signal,
        paths,
        json,
    }: ProbeArgs,
) -> Result<()> {
    use tisa_scenes::probe::{probe_set, Size};
    use tisa_trainer::reaction_probes::{probe_model, write_pictures};
    let (_, model) = tisa_trainer::checkpoint::load_model(&checkpoint)?;
    let cases = probe_set(if full { Size::Full } else { Size::Small });
    let start = std::time::Instant::now();
    let (report, plans) = probe_model(&model, &cases, 32)?;
    if let Some(dir) = &pictures {
        let written = write_pictures(dir, &cases, &report, &plans, 3)?;
        eprintln!("{} pictures in {}", written.len(), dir.display());
    }
    eprintln!(
        "{}: {} probe cases, {} plans in {:.1} s\n\n{}",
        checkpoint.display(),
        cases.len(),
        2 * cases.len(),
        start.elapsed().as_secs_f64(),
        report.tables()
    );
    if let Some(path) = &out {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if signal {
        probe_signal(&model, &cases, &report, out.as_deref())?;
    }
    if paths {
        probe_paths(&model, &cases, &report, &plans.without)?;
    }
    if json {
        println!("{}", serde_json::to_string(&report.families)?);
    }
    Ok(())
}

/// `trainer probe --signal`: each thing followed through the encoder.
fn probe_signal(
    model: &tisa_trainer::model::TisaPlanner,
    cases: &[tisa_scenes::probe::ProbeCase],
    report: &tisa_scenes::probe::ProbeReport,
    out: Option<&std::path::Path>,
) -> Result<()> {
    use tisa_trainer::signal_chain::{signal_chain, table};
    let start = std::time::Instant::now();
    let signals = signal_chain(model, cases, 32)?;
    eprintln!(
        "where the thing is lost ({} comparable cases, {:.1} s):\n\n{}",
        signals.len(),
        start.elapsed().as_secs_f64(),
        table(&signals, report)
    );
    if let Some(path) = out {
        let path = path.with_extension("signal.json");
        let cases: Vec<_> = signals.iter().map(|(_, s)| s).collect();
        std::fs::write(&path, serde_json::to_string_pretty(&cases)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// `trainer probe --paths`: each case planned again from only Ego_t, or only Env_t, of the scene
/// with the thing.
fn probe_paths(
    model: &tisa_trainer::model::TisaPlanner,
    cases: &[tisa_scenes::probe::ProbeCase],
    report: &tisa_scenes::probe::ProbeReport,
    without: &[tisa_core::Trajectory],
) -> Result<()> {
    use tisa_trainer::reaction_paths::{reaction_paths, table};
    let start = std::time::Instant::now();
    let paths = reaction_paths(model, cases, without, 32)?;
    eprintln!(
        "which path carries the reaction ({} cases, {:.1} s):\n\n{}",
        cases.len(),
        start.elapsed().as_secs_f64(),
        table(report, &paths)
    );
    Ok(())
}

/// `trainer prefs-stats`.
fn run_prefs_stats(PrefsStatsArgs { prefs, json }: PrefsStatsArgs) -> Result<()> {
    let (meta, records) = read_prefs(&prefs)?;
    let summary = PrefsSummary::of(&records, &SelectConfig::default(), meta.sampling.expert_index());
    eprintln!("{}", summary.table());
    if json {
        println!("{}", serde_json::to_string(&summary)?);
    }
    Ok(())
}

/// `trainer ablation`.
fn run_ablation(args: AblationArgs) -> Result<()> {
    use tisa_trainer::ablation;
    match args.runs {
        None => print!("{}", ablation::grid_lines()),
        Some(runs) => {
            let measured = ablation::read_runs(&runs)?;
            print!("{}", ablation::table(&measured, &args.curated_name, &args.full_name));
        }
    }
    Ok(())
}

/// `trainer dpo`.
fn run_dpo(
    DpoArgs {
        from,
        prefs,
        data,
        out,
        naive,
        config,
        steps,
        beta,
        seed,
        val_data,
        json,
    }: DpoArgs,
) -> Result<()> {
    let mut cfg = match &config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            serde_json::from_str::<DpoConfig>(&text).with_context(|| format!("parsing {}", path.display()))?
        }
        None => DpoConfig::default(),
    };
    if naive {
        cfg.pairing = Pairing::Naive;
    }
    if let Some(s) = steps {
        cfg.steps = s;
    }
    if let Some(b) = beta {
        cfg.beta = b;
    }
    if let Some(s) = seed {
        cfg.seed = s;
    }
    let data = match data {
        Some(d) => d,
        None => PathBuf::from(tisa_trainer::prefs::store::read_meta(&prefs)?.data.dir),
    };
    let (run, source) = run_and_scenes(&from, &data, None)?;
    let val = match &val_data {
        Some(dir) => {
            let v = open_scenes(dir, &run.model, Some("val")).context("--val-data")?;
            let v: Arc<dyn ExampleSource> = Arc::new(v);
            Some((dir.display().to_string(), v))
        }
        None => {
            eprintln!("no --val-data: the run will have no validation PDMS curve");
            None
        }
    };
    eprintln!(
        "DPO ({}, β {}) from {} on {}, run {}",
        cfg.pairing.name(),
        cfg.beta,
        from.display(),
        prefs.display(),
        out.display()
    );
    let opts = DpoOptions {
        val,
        stop_after: None,
        watch: bars(),
    };
    let report = train_dpo(&out, &from, &prefs, Arc::new(source), &cfg, &opts)?;
    eprintln!(
        "{} steps{} in {:.1} s ({:.1} scenes/s), {} of {} scenes paired {:?}, final loss {:.4}{}",
        report.steps_done,
        report
            .resumed_from
            .map(|s| format!(" (resumed at step {s})"))
            .unwrap_or_default(),
        report.elapsed_s,
        report.scenes_per_s,
        report.pairing.used,
        report.pairing.scenes,
        report.pairing.losers,
        report.final_loss,
        report
            .last_val
            .map(|v| format!(", val PDMS {:.3}", v.pdms))
            .unwrap_or_default()
    );
    if json {
        println!("{}", serde_json::to_string(&report)?);
    }
    Ok(())
}

/// `trainer dpo-curves`.
fn run_dpo_curves(DpoCurvesArgs { runs, out }: DpoCurvesArgs) -> Result<()> {
    let runs = runs
        .iter()
        .map(|r| match r.split_once('=') {
            Some((name, dir)) if !name.is_empty() && !dir.is_empty() => Ok((name.to_string(), PathBuf::from(dir))),
            _ => Err(anyhow::anyhow!("--run {r:?}: expected NAME=RUN_DIR")),
        })
        .collect::<Result<Vec<_>>>()?;
    plot_comparison(&runs, &out)?;
    eprintln!(
        "wrote {} and {}",
        out.join("dpo-val-pdms.png").display(),
        out.join("dpo-loss.png").display()
    );
    Ok(())
}
