//! `closed-loop`: drives planners through the world's scenes (`simulate`) and puts the runs
//! side by side (`compare`).

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tisa_closed_loop::http_planner::HttpPlanner;
use tisa_closed_loop::model_sampling::Sampling;
use tisa_closed_loop::runtime_planner::RuntimePlanner;
use tisa_runtime::{ModelFiles, RuntimeKind, RuntimeOptions};
use tisa_scenes::closed_loop::animation::{write_gif, AnimationConfig};
use tisa_scenes::closed_loop::baseline_planners::{ConstantVelocityPlanner, IdmLaneFollower, PdmClosedPlanner};
use tisa_scenes::closed_loop::metrics::metrics;
use tisa_scenes::closed_loop::report::{comparison, EpisodeReport, Summary};
use tisa_scenes::closed_loop::{run, AgentMode, EpisodeConfig, EpisodeStart, PlanCall, Planner};
use tisa_scenes::forecast::present_only;
use tisa_scenes::{Dataset, PdmScorer};

#[derive(Parser)]
#[command(
    name = "closed-loop",
    about = "Closed-loop episodes of the TISA world: a planner drives, the world answers"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Drives one planner through scenes of a dataset, reactive or not: a report per episode
    /// (a rerun keeps the finished ones), GIFs of chosen episodes, and the run's summary.
    Simulate(Simulate),
    /// Finished runs side by side (markdown): the scores, what ended the episodes, the score
    /// per scenario tag, and open-loop PDMS against the closed-loop score.
    Compare {
        /// A `simulate --out` folder; give one per run.
        #[arg(long = "run", required = true)]
        runs: Vec<PathBuf>,
        /// A row for a planner that cannot run yet: `NAME=WHY`.
        #[arg(long = "missing")]
        missing: Vec<String>,
        /// Also write the table to this file.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum PlannerKind {
    /// PDM-Closed, the road users forecast at constant velocity.
    PdmClosed,
    /// Straight ahead at the current speed.
    ConstantVelocity,
    /// IDM along the route centreline.
    Idm,
    /// The model served by tisa-server at `--url`.
    Model,
    /// The model of `--model` in process, through `--runtime` (the server's path without HTTP).
    ModelInProcess,
}

#[derive(clap::Args)]
struct Simulate {
    /// A shard folder of generated scenes (e.g. the test split).
    #[arg(long)]
    data: PathBuf,
    /// The first scene's index.
    #[arg(long, default_value_t = 0)]
    start: usize,
    /// How many scenes (default: to the end of the dataset).
    #[arg(long)]
    count: Option<usize>,
    #[arg(long, value_enum)]
    planner: PlannerKind,
    /// The server of `--planner model`.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    url: String,
    /// The model directory of `--planner model-in-process`.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// The runtime of `--planner model-in-process`: tract or ort.
    #[arg(long, default_value = "tract")]
    runtime: RuntimeKind,
    /// The ONNX Runtime shared library (`--runtime ort`); else ORT_DYLIB_PATH, else the .venv.
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// Sampled plans (`--planner model`): this many samples at `--temperature` over
    /// `--top-k`; the server answers the most likely (or `--select` chooses). Greedy without
    /// them.
    #[arg(long)]
    samples: Option<usize>,
    #[arg(long)]
    temperature: Option<f64>,
    #[arg(long)]
    top_k: Option<usize>,
    /// With `--samples`: the server scores the greedy plan and the samples at t with the PDM
    /// scorer against the present (`"select": "score"`) and the best is driven.
    #[arg(long, requires = "samples")]
    select: bool,
    /// The seed of the sampled plans.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The other road users react to the ego (the default).
    #[arg(long, conflicts_with = "non_reactive")]
    reactive: bool,
    /// The other road users replay the log.
    #[arg(long)]
    non_reactive: bool,
    /// Simulated seconds per episode.
    #[arg(long, default_value_t = 15.0)]
    duration: f64,
    /// Output folder: `episodes/NNNNN.json`, `gif/`, `run.json`, `summary.json`, `summary.md`.
    #[arg(long)]
    out: PathBuf,
    /// Draw the episode of this scene index as a GIF (repeatable).
    #[arg(long = "gif")]
    gifs: Vec<usize>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Skip the open-loop PDMS of each scene's first plan.
    #[arg(long)]
    no_open_loop: bool,
}

/// What a run folder holds: a rerun must be the same run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct RunConfig {
    planner: String,
    /// The served model's id and runtime, for the model.
    model: Option<(String, String)>,
    data: PathBuf,
    world: u8,
    episode: EpisodeConfig,
}

/// The planner a worker drives with.
#[derive(Clone)]
enum Chosen {
    Baseline(PlannerKind),
    Model(HttpPlanner),
    InProcess(RuntimePlanner),
}

impl Chosen {
    fn planner(&self) -> Box<dyn Planner> {
        match self {
            Chosen::Baseline(PlannerKind::PdmClosed) => Box::new(PdmClosedPlanner),
            Chosen::Baseline(PlannerKind::ConstantVelocity) => Box::new(ConstantVelocityPlanner),
            Chosen::Baseline(_) => Box::new(IdmLaneFollower),
            Chosen::Model(p) => Box::new(p.clone()),
            Chosen::InProcess(p) => Box::new(p.clone()),
        }
    }

    /// The served model's id and runtime, for the model.
    fn model(&self) -> Option<(String, String)> {
        let served = match self {
            Chosen::Model(p) => p,
            Chosen::InProcess(p) => {
                let (id, runtime) = p.model();
                return Some((id.to_string(), runtime.to_string()));
            }
            Chosen::Baseline(_) => return None,
        };
        Some((served.model().0.to_string(), served.model().1.to_string()))
    }
}

fn choose(a: &Simulate) -> Result<Chosen> {
    let sampled = a.samples.is_some() || a.temperature.is_some() || a.top_k.is_some();
    if !matches!(a.planner, PlannerKind::Model | PlannerKind::ModelInProcess) {
        if sampled {
            bail!("--samples, --temperature and --top-k are for --planner model and model-in-process");
        }
        return Ok(Chosen::Baseline(a.planner));
    }
    let (samples, temperature) = (a.samples.unwrap_or(1), a.temperature.unwrap_or(1.0));
    let sampling = if sampled {
        Sampling::Sampled {
            samples,
            temperature,
            top_k: a.top_k,
            scored: a.select,
        }
    } else {
        Sampling::Greedy
    };
    if a.planner == PlannerKind::ModelInProcess {
        let model = ModelFiles::load(&a.model).with_context(|| format!("loading {}", a.model.display()))?;
        let options = RuntimeOptions {
            kind: a.runtime,
            prepared: a.threads.unwrap_or(1).max(1),
            ort_lib: a.ort_lib.clone(),
            ..RuntimeOptions::default()
        };
        let runtime = tisa_runtime::load(&model.graphs(), &options).context("loading the runtime")?;
        let planner = RuntimePlanner::new(Arc::new(model), Arc::from(runtime), sampling, a.seed);
        return Ok(Chosen::InProcess(planner));
    }
    let server = HttpPlanner::connect(&a.url, sampling, a.seed).map_err(anyhow::Error::msg)?;
    Ok(Chosen::Model(server))
}

fn write_json(path: &Path, value: &impl Serialize) -> Result<()> {
    // Written whole and renamed, so that an interrupted run leaves no half file to resume from.
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_vec_pretty(value)?).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("parsing {}", path.display()))
}

/// One episode's report: read back when a finished one is there (and no GIF is wanted of it),
/// simulated otherwise.
fn episode(
    data: &Dataset,
    index: usize,
    planner: &mut dyn Planner,
    cfg: &EpisodeConfig,
    out: &Path,
    gif: bool,
    open_loop: bool,
) -> Result<EpisodeReport> {
    let path = out.join("episodes").join(format!("{index:05}.json"));
    let gif_path = out.join("gif").join(format!("{index:05}.gif"));
    let gif_missing = gif && !gif_path.exists();
    if path.exists() && !gif_missing {
        return read_json(&path);
    }
    let start = EpisodeStart::from_dataset(data, index)?;
    let done = run(&start, planner, cfg)?;
    let m = metrics(&done.episode, &start.scene, &done.expert)?;
    let expert = metrics(&done.expert, &start.scene, &done.expert)?;
    let open_loop_pdms = if open_loop {
        let call = PlanCall {
            episode: start.scene.id,
            index: 0,
            tick: 0,
        };
        let plan = planner
            .plan(&present_only(&start.scene), call)
            .map_err(|e| anyhow!("open-loop plan of scene {index} (id {}): {e}", start.scene.id))?;
        Some(PdmScorer::default().score(&start.scene, &plan)?.pdms)
    } else {
        None
    };
    let report = EpisodeReport {
        index,
        id: start.scene.id,
        layout: start.scene.layout,
        tags: start.scene.tags.clone(),
        planner: done.episode.planner.clone(),
        agents: done.episode.agents,
        end: done.episode.end,
        seconds: done.episode.seconds(),
        metrics: m,
        expert,
        open_loop_pdms,
        timing: done.timing,
        path: EpisodeReport::path_of(&done.episode),
    };
    write_json(&path, &report)?;
    if gif {
        write_gif(
            &done.episode,
            &done.expert,
            &start.scene,
            &AnimationConfig::default(),
            &gif_path,
        )?;
    }
    Ok(report)
}

fn simulate(a: Simulate) -> Result<()> {
    if let Some(t) = a.threads {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global()
            .context("setting up the thread pool")?;
    }
    if !(a.duration > 0.0 && a.duration.is_finite()) {
        bail!("--duration must be a positive number of seconds, got {}", a.duration);
    }
    let data = Dataset::open(&a.data)?;
    if a.start >= data.len() {
        bail!(
            "--start {} is past the {} scenes of {}",
            a.start,
            data.len(),
            a.data.display()
        );
    }
    let n = a.count.unwrap_or(data.len() - a.start).min(data.len() - a.start);
    let chosen = choose(&a)?;
    let cfg = EpisodeConfig {
        duration: a.duration,
        agents: if a.non_reactive {
            AgentMode::NonReactive
        } else {
            AgentMode::Reactive
        },
        ..EpisodeConfig::default()
    };
    let config = RunConfig {
        planner: chosen.planner().name(),
        model: chosen.model(),
        data: a.data.canonicalize().unwrap_or_else(|_| a.data.clone()),
        world: data.world(),
        episode: cfg,
    };
    for dir in ["episodes", "gif"] {
        std::fs::create_dir_all(a.out.join(dir)).with_context(|| format!("creating {}", a.out.join(dir).display()))?;
    }
    let run_file = a.out.join("run.json");
    if run_file.exists() {
        let before: RunConfig = read_json(&run_file)?;
        if before != config {
            bail!(
                "{} holds another run ({before:?}); this one is {config:?}: give another --out",
                a.out.display()
            );
        }
    }
    write_json(&run_file, &config)?;
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})")
            .context("progress style")?,
    );
    let clock = std::time::Instant::now();
    let reports = (a.start..a.start + n)
        .into_par_iter()
        .map_init(
            || chosen.planner(),
            |planner, index| {
                let r = episode(
                    &data,
                    index,
                    planner.as_mut(),
                    &cfg,
                    &a.out,
                    a.gifs.contains(&index),
                    !a.no_open_loop,
                );
                bar.inc(1);
                r.with_context(|| format!("scene {index} of {}", a.data.display()))
            },
        )
        .collect::<Result<Vec<_>>>()?;
    bar.finish_and_clear();
    let summary = Summary::of(&reports).map_err(anyhow::Error::msg)?;
    write_json(&a.out.join("summary.json"), &summary)?;
    let text = summary.text();
    std::fs::write(a.out.join("summary.md"), &text).with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{n} episodes of {} from scene {} in {:.1} s, {} thread(s), into {}\n\n{text}",
        a.data.display(),
        a.start,
        clock.elapsed().as_secs_f64(),
        rayon::current_num_threads(),
        a.out.display()
    );
    Ok(())
}

fn compare(runs: &[PathBuf], missing: &[String], out: Option<&Path>) -> Result<()> {
    let summaries = runs
        .iter()
        .map(|r| read_json::<Summary>(&r.join("summary.json")))
        .collect::<Result<Vec<_>>>()?;
    let missing: Vec<(&str, &str)> = missing
        .iter()
        .map(|m| {
            m.split_once('=')
                .ok_or_else(|| anyhow!("--missing {m:?}: give NAME=WHY"))
        })
        .collect::<Result<_>>()?;
    let table = comparison(&summaries, &missing);
    if let Some(path) = out {
        std::fs::write(path, &table).with_context(|| format!("writing {}", path.display()))?;
    }
    println!("{table}");
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Simulate(a) => simulate(a),
        Cmd::Compare { runs, missing, out } => compare(&runs, &missing, out.as_deref()),
    }
}
