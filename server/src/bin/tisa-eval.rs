//! `tisa-eval`: an exported model planned as the server plans it, offline.
//!
//! - `tisa-eval scenes --model DIR --scenes STORE [--samples 8,32,128] [--out FILE.jsonl]`:
//!   every scene of a store planned greedily and, for each N, as the most likely and as the
//!   best-scored of N (`"select": "score"`), each chosen plan scored by the ground-truth PDM
//!   scorer; a table of the means. The per-scene records go to `--out` as they are made, and a
//!   run that is stopped resumes from them.
//! - `tisa-eval probes --model DIR [--size small|full] [--select greedy|likelihood|score]`: the
//!   reaction probes (`tisa_scenes::probe`) with the plan a rule chooses.

use anyhow::{bail, Context};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use tisa_runtime::{ModelFiles, RuntimeKind, RuntimeOptions};
use tisa_scenes::forecast::SeenForecast;
use tisa_scenes::probe::{evaluate, probe_set, Size};
use tisa_scenes::Dataset;
use tisa_server::evaluate::{summarise, table, Evaluator, Rule, Sampled, SceneRecord};

#[derive(Debug, Parser)]
#[command(name = "tisa-eval", version)]
struct Cli {
    /// The model directory (graphs and manifest).
    #[arg(long, default_value = "models/default", global = true)]
    model: PathBuf,
    /// tract or ort.
    #[arg(long, default_value = "tract", global = true)]
    runtime: RuntimeKind,
    /// The ONNX Runtime shared library; else ORT_DYLIB_PATH, else the project's .venv.
    #[arg(long, global = true)]
    ort_lib: Option<PathBuf>,
    /// Sampling temperature of the candidates.
    #[arg(long, default_value_t = 1.0, global = true)]
    temperature: f32,
    #[arg(long, default_value_t = 0, global = true)]
    seed: u64,
    /// How scoring forecasts the road users: constant-velocity, constant-acceleration, or
    /// cautious (the lower score of the two).
    #[arg(long, value_enum, default_value = "cautious", global = true)]
    forecast: ForecastArg,
    /// Scenes planned at once (each a plan loop on one core).
    #[arg(long, default_value_t = 2, global = true)]
    jobs: usize,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Greedy, likelihood-best and score-best of N over a scene store.
    Scenes {
        /// A scene store (`scenes generate` or `scenes curate`).
        #[arg(long)]
        scenes: PathBuf,
        /// The N to sample, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "8,32,128")]
        samples: Vec<usize>,
        /// The first scenes only.
        #[arg(long)]
        limit: Option<usize>,
        /// Per-scene records (JSON lines), appended as they are made; read back on a rerun.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The reaction probes with the plan a rule chooses.
    Probes {
        #[arg(long, value_enum, default_value = "small")]
        size: ProbeSize,
        #[arg(long, value_enum, default_value = "score")]
        select: SelectArg,
        /// Candidates for likelihood and score.
        #[arg(long, default_value_t = 32)]
        samples: usize,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ProbeSize {
    Small,
    Full,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ForecastArg {
    ConstantVelocity,
    ConstantAcceleration,
    Cautious,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SelectArg {
    Greedy,
    Likelihood,
    Score,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if cli.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let model = ModelFiles::load(&cli.model).with_context(|| format!("loading {}", cli.model.display()))?;
    let options = RuntimeOptions {
        kind: cli.runtime,
        prepared: cli.jobs,
        ort_lib: cli.ort_lib.clone(),
        ..RuntimeOptions::default()
    };
    let runtime = tisa_runtime::load(&model.graphs(), &options).context("loading the runtime")?;
    let sampled = Sampled {
        temperature: cli.temperature,
        seed: cli.seed,
        forecast: match cli.forecast {
            ForecastArg::ConstantVelocity => SeenForecast::ConstantVelocity,
            ForecastArg::ConstantAcceleration => SeenForecast::ConstantAcceleration,
            ForecastArg::Cautious => SeenForecast::Cautious,
        },
    };
    let eval = Evaluator::new(&model, &*runtime, sampled);
    println!(
        "model {} on {}, temperature {}, seed {}, scoring forecast {:?}",
        model.model_id(),
        runtime.name(),
        cli.temperature,
        cli.seed,
        cli.forecast
    );
    match cli.command {
        Command::Scenes {
            scenes,
            samples,
            limit,
            out,
        } => run_scenes(&eval, &scenes, &samples, limit, out.as_deref(), cli.jobs),
        Command::Probes { size, select, samples } => {
            let rule = match select {
                SelectArg::Greedy => Rule::Greedy,
                SelectArg::Likelihood => Rule::Likelihood { samples },
                SelectArg::Score => Rule::Score { samples },
            };
            let size = match size {
                ProbeSize::Small => Size::Small,
                ProbeSize::Full => Size::Full,
            };
            run_probes(&eval, size, rule, cli.jobs)
        }
    }
}

fn progress(len: usize, what: &str) -> anyhow::Result<ProgressBar> {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{elapsed_precise}} [{{bar:40}}] {{pos}}/{{len}} {what} (eta {{eta}})"
        ))
        .context("progress style")?,
    );
    Ok(bar)
}

/// Runs `work(i)` for every i in `todo` on `jobs` threads, handing each result to `done` on
/// this thread as it comes.
fn parallel<T: Send>(
    todo: &[usize],
    jobs: usize,
    work: &(dyn Fn(usize) -> T + Sync),
    done: &mut dyn FnMut(usize, T) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let next = AtomicUsize::new(0);
    let (send, receive) = mpsc::channel();
    std::thread::scope(|s| {
        for _ in 0..jobs.min(todo.len()).max(1) {
            let send = send.clone();
            let next = &next;
            s.spawn(move || loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&i) = todo.get(k) else { break };
                if send.send((i, work(i))).is_err() {
                    break;
                }
            });
        }
        drop(send);
        for (i, result) in receive {
            if let Err(e) = done(i, result) {
                // Stop handing out work; the threads finish their current item.
                next.store(todo.len(), Ordering::Relaxed);
                return Err(e);
            }
        }
        Ok(())
    })
}

/// The records already in `out`, by scene index (a line that does not parse is an error:
/// the file is not one this command wrote).
fn read_records(out: &Path) -> anyhow::Result<BTreeMap<usize, SceneRecord>> {
    let mut records = BTreeMap::new();
    let Ok(file) = std::fs::File::open(out) else {
        return Ok(records);
    };
    for (n, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.with_context(|| format!("reading {}", out.display()))?;
        if line.trim().is_empty() {
            continue;
        }
        let r: SceneRecord = serde_json::from_str(&line)
            .with_context(|| format!("{} line {}: not a scene record", out.display(), n + 1))?;
        records.insert(r.index, r);
    }
    Ok(records)
}

fn run_scenes(
    eval: &Evaluator<'_>,
    store: &Path,
    samples: &[usize],
    limit: Option<usize>,
    out: Option<&Path>,
    jobs: usize,
) -> anyhow::Result<()> {
    if samples.contains(&0) {
        bail!("--samples: every N must be at least 1");
    }
    let dataset = Dataset::open(store).with_context(|| format!("opening {}", store.display()))?;
    let count = limit.map_or(dataset.len(), |l| l.min(dataset.len()));
    let mut records = match out {
        Some(p) => read_records(p)?,
        None => BTreeMap::new(),
    };
    if let Some(r) = records
        .values()
        .find(|r| r.sampled.iter().map(|s| s.samples).ne(samples.iter().copied()))
    {
        bail!(
            "{} holds scene {} evaluated with other N; give another --out",
            out.map_or(String::new(), |p| p.display().to_string()),
            r.index
        );
    }
    let todo: Vec<usize> = (0..count).filter(|i| !records.contains_key(i)).collect();
    println!(
        "{}: {count} scenes, {} already done, N = {samples:?}",
        store.display(),
        count - todo.len()
    );
    let mut writer = match out {
        Some(p) => Some(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)
                .with_context(|| format!("opening {}", p.display()))?,
        ),
        None => None,
    };
    let bar = progress(todo.len(), "scenes")?;
    let work = |i: usize| -> anyhow::Result<SceneRecord> {
        let scene = dataset.get(i).with_context(|| format!("scene {i}"))?;
        eval.scene(i, &scene, samples).with_context(|| format!("scene {i}"))
    };
    parallel(&todo, jobs, &work, &mut |_, record| {
        let record = record?;
        if let Some(w) = writer.as_mut() {
            writeln!(w, "{}", serde_json::to_string(&record)?).context("writing a record")?;
        }
        records.insert(record.index, record);
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    let all: Vec<SceneRecord> = records.into_values().filter(|r| r.index < count).collect();
    print!("{}", table(&summarise(&all)));
    Ok(())
}

fn run_probes(eval: &Evaluator<'_>, size: Size, rule: Rule, jobs: usize) -> anyhow::Result<()> {
    let cases = probe_set(size);
    // Case i's scene with the thing (2i) and without it (2i + 1).
    let todo: Vec<usize> = (0..2 * cases.len()).collect();
    let bar = progress(todo.len(), "plans")?;
    let work = |k: usize| {
        let case = &cases[k / 2];
        let scene = if k.is_multiple_of(2) { &case.with } else { &case.without };
        eval.plan(scene, rule)
    };
    let mut plans = vec![None; todo.len()];
    parallel(&todo, jobs, &work, &mut |k, plan| {
        plans[k] = Some(plan.with_context(|| format!("probe case {}", k / 2))?);
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    let plans: Vec<_> = plans.into_iter().flatten().collect();
    let (with, without): (Vec<_>, Vec<_>) = plans.chunks_exact(2).map(|p| (p[0].clone(), p[1].clone())).unzip();
    let report = evaluate(&cases, &with, &without).map_err(anyhow::Error::msg)?;
    println!("{}: {} cases", rule.name(), cases.len());
    print!("{}", report.tables());
    Ok(())
}
