//! `tisa-bench-report [--model DIR] [--tisa-off DIR] [--out bench/RESULTS-<preset>.md] [--reps N]
//! [--load-seconds S]`: measures, side by side in one run, per-step latency (tract, ORT and burn,
//! batch 1/16/128, past 0…T-1) against the step's floor, TISA on vs off per step, the KV cache
//! against `decoder_full` recompute, the encoder, whole plans at 1/16/128 samples, and
//! `/v1/plan` throughput at 16 loopback clients; writes a Markdown report with the machine and
//! the date.

use clap::Parser;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tisa_bench::floor::{floor_seconds, peak_flops, read_bandwidth, step_cost};
use tisa_bench::latency::{
    cached_decode, encode_batch, encoder, median_of, one_step, plan, plan_sharing, recomputed_decode, samples_spec,
};
use tisa_bench::load::{mean_batch, percentile, run, LoadConfig};
use tisa_core::actions::JOINT_ACTIONS;
use tisa_core::manifest::ModelConfig;
use tisa_core::status::StatusVector;
use tisa_runtime::{EncoderInput, ModelFiles, Planner, RowSharing, Runtime, RuntimeKind, RuntimeOptions, SceneTask};
use tisa_server::config::{BatchConfig, ServerConfig};
use tisa_server::http::serve::RunningServer;
use tisa_server::http::App;
use tisa_trainer::infer::BurnRuntime;

#[derive(Debug, Parser)]
#[command(name = "tisa-bench-report")]
struct Cli {
    /// The model directory (default: TISA_BENCH_MODEL, else models/default).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Where the report goes (default: bench/RESULTS-<preset>.md; bench/RESULTS.md is the
    /// hand-written summary over those).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Repetitions per measurement (the median is reported).
    #[arg(long, default_value_t = 15)]
    reps: usize,
    /// Seconds of the HTTP load per runtime (0: skip).
    #[arg(long, default_value_t = 5.0)]
    load_seconds: f64,
    /// The same preset exported with `tisa: false`, for TISA on vs off per step (e.g. from
    /// `tisa-export-untrained --preset trainer/presets/ablations/small-tisa-off.json`).
    #[arg(long)]
    tisa_off: Option<PathBuf>,
    /// Also run the HTTP load with dynamic batching at each of these windows, µs (comma list).
    #[arg(long, value_delimiter = ',')]
    batch_windows_us: Vec<u64>,
    /// Decoder rows of a batch at most, for --batch-windows-us.
    #[arg(long, default_value_t = 16)]
    max_batch: usize,
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    format!(
        "{cpu}, {cores} logical cores available, {} {}",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

/// Today's date (UTC) from the system clock.
fn today() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let days = secs.div_euclid(86_400);
    // Civil from days (H. Hinnant).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    let hms = secs.rem_euclid(86_400);
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02} UTC", hms / 3600, hms % 3600 / 60)
}

fn load_runtime(model: &ModelFiles, kind: RuntimeKind, prepared: usize) -> Option<Box<dyn Runtime>> {
    match tisa_runtime::load(
        &model.graphs(),
        &RuntimeOptions {
            kind,
            prepared,
            ..Default::default()
        },
    ) {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("{}: {e}", kind.name());
            None
        }
    }
}

/// Per-step latency of the model against the same preset with TISA off, batch 1/16/128, the
/// mean over every past length, measured interleaved.
fn tisa_on_off(
    md: &mut String,
    on: &ModelFiles,
    off_dir: &std::path::Path,
    input: &tisa_runtime::EncoderInput,
    reps: usize,
) -> anyhow::Result<()> {
    let off = ModelFiles::load(off_dir).map_err(|e| anyhow::anyhow!("{}: {e}", off_dir.display()))?;
    let (a, b) = (&on.manifest.config, &off.manifest.config);
    if !a.tisa || b.tisa || a.d_model != b.d_model || a.decoder_layers != b.decoder_layers {
        anyhow::bail!(
            "--tisa-off {} must be the same preset with TISA off (here: TISA {} vs {}, d {} vs {}, {} vs {} layers)",
            off_dir.display(),
            a.tisa,
            b.tisa,
            a.d_model,
            b.d_model,
            a.decoder_layers,
            b.decoder_layers
        );
    }
    let steps = on.manifest.horizon.steps;
    writeln!(
        md,
        "\n## TISA on vs off per step (µs, mean over past 0…{}), `{}` vs `{}`\n",
        steps - 1,
        on.model_id(),
        off.model_id()
    )?;
    writeln!(
        md,
        "| runtime | batch | TISA on | TISA off | on/off |\n|---|---|---|---|---|"
    )?;
    for kind in [RuntimeKind::Tract, RuntimeKind::Ort] {
        let (Some(r_on), Some(r_off)) = (load_runtime(on, kind, 1), load_runtime(&off, kind, 1)) else {
            continue;
        };
        for batch in [1usize, 16, 128] {
            let e_on = encode_batch(&*r_on, input, batch)?;
            let e_off = encode_batch(&*r_off, input, batch)?;
            let (mut t_on, mut t_off) = (0.0, 0.0);
            for past in 0..steps {
                t_on += us(median_of(reps, || one_step(&*r_on, &e_on, past))?);
                t_off += us(median_of(reps, || one_step(&*r_off, &e_off, past))?);
            }
            let (t_on, t_off) = (t_on / steps as f64, t_off / steps as f64);
            writeln!(
                md,
                "| {} | {batch} | {t_on:.1} | {t_off:.1} | {:.3} (goal ≤ 1.05) |",
                kind.name(),
                t_on / t_off
            )?;
        }
    }
    Ok(())
}

/// What every table of the report measures: the model, its runtimes and one scene's input.
struct Bench {
    cli: Cli,
    dir: PathBuf,
    model: ModelFiles,
    runtimes: Vec<Box<dyn Runtime>>,
    input: EncoderInput,
    status: StatusVector,
}

impl Bench {
    fn cfg(&self) -> &ModelConfig {
        &self.model.manifest.config
    }

    fn steps(&self) -> usize {
        self.model.manifest.horizon.steps
    }

    fn planner_of_model(&self) -> Planner {
        Planner::of(&self.model.manifest)
    }
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let dir = cli.model.clone().unwrap_or_else(tisa_bench::model_dir);
    let model = ModelFiles::load(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let (input, status) = tisa_bench::inputs::encoder_input(&model, 0);
    let runtimes: Vec<Box<dyn Runtime>> = [RuntimeKind::Tract, RuntimeKind::Ort]
        .into_iter()
        .filter_map(|k| load_runtime(&model, k, 1))
        .collect();
    let bench = Bench {
        cli,
        dir,
        model,
        runtimes,
        input,
        status,
    };
    let names: Vec<&str> = bench.runtimes.iter().map(|r| r.name()).collect();
    eprintln!(
        "measuring {} ({}) in {names:?}",
        bench.model.model_id(),
        bench.cfg().preset
    );

    let peak = peak_flops();
    let mut md = header(&bench, peak)?;
    per_step_latency(&mut md, &bench, peak)?;
    if let Some(off_dir) = &bench.cli.tisa_off {
        tisa_on_off(&mut md, &bench.model, off_dir, &bench.input, bench.cli.reps)?;
    }
    cache_vs_recompute(&mut md, &bench)?;
    encoder_and_plans(&mut md, &bench)?;
    if bench.cli.load_seconds > 0.0 {
        http_load(&mut md, &bench)?;
    }
    if bench.cli.batch_windows_us.is_empty() {
        writeln!(md, "\n## Not measured here\n\n- dynamic batching (give `--batch-windows-us`; tract batches inexactly: see `tisa_server::planning::invariance`).")?;
    }
    let out = bench
        .cli
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("bench/RESULTS-{}.md", bench.cfg().preset)));
    if let Some(parent) = out.parent() {
        std::fs::create_dir_all(parent)?;
    }
    std::fs::write(&out, &md)?;
    println!("{md}");
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// The report's title and how it was measured: date, machine, model, command, probes, profile.
fn header(bench: &Bench, peak: f64) -> anyhow::Result<String> {
    let (cli, model, cfg) = (&bench.cli, &bench.model, bench.cfg());
    let mut md = String::new();
    writeln!(md, "# tisa-bench results: preset `{}`\n", cfg.preset)?;
    writeln!(md, "- date: {}\n- machine: {}\n- model: `{}` (preset `{}`, d = {}, {} layers, cross-attention {}, TISA {}, {} env tokens) from `{}`", today(), machine(), model.model_id(), cfg.preset, cfg.d_model, cfg.decoder_layers, cfg.cross_attention, cfg.tisa, cfg.env_tokens(), bench.dir.display())?;
    writeln!(
        md,
        "- command: `cargo run --release -p tisa-bench --bin tisa-bench-report -- {}`",
        std::env::args().skip(1).collect::<Vec<_>>().join(" ")
    )?;
    writeln!(md, "- medians of {} runs after a warm-up; one thread per graph run (tract is built single-threaded; ORT with 1 intra-op thread)", cli.reps)?;
    writeln!(
        md,
        "- probes (one thread, upper bounds of what a kernel can reach): f32 FMA peak {:.1} GFLOP/s (registers only, widest vectors); read bandwidth at the working-set size of each batch's first step (cache-resident where it fits; later steps read a little more, no faster) {:.1} GB/s at 1 MiB, {:.1} GB/s at 256 MiB",
        peak / 1e9,
        read_bandwidth(1 << 20) / 1e9,
        read_bandwidth(256 << 20) / 1e9
    )?;
    writeln!(md, "- burn: the trainer's model at the preset's initial weights on burn's `flex` CPU backend, logits read back to the host")?;
    let profile = if cfg!(debug_assertions) {
        "dev (dependencies at opt-level 3, workspace crates at opt-level 1: sampling, kinematics and the probes run slower than in release)"
    } else {
        "release"
    };
    writeln!(
        md,
        "- profile: {profile}; other builds may have shared the 2 cores during the run\n"
    )?;
    Ok(md)
}

/// Table 1: per-step latency of the step graph with the KV cache, batch 1/16/128, every past
/// length, against the step's floor and burn's step.
fn per_step_latency(md: &mut String, bench: &Bench, peak: f64) -> anyhow::Result<()> {
    let (cli, cfg, rts, input, steps) = (&bench.cli, bench.cfg(), &bench.runtimes, &bench.input, bench.steps());
    let names: Vec<&str> = rts.iter().map(|r| r.name()).collect();
    let burn_model = tisa_bench::burn_model(cfg).map_err(|e| anyhow::anyhow!(e))?;
    let burn = BurnRuntime::new(&burn_model);
    writeln!(md, "## Per-step latency of step.onnx (µs), KV cache\n")?;
    let mut head = String::from("| batch | past |");
    let mut rule = String::from("|---|---|");
    for n in &names {
        head += &format!(" {n} |");
        rule += "---|";
    }
    head += " burn | floor | tract/ORT | tract/floor | ORT/floor | tract GFLOP/s |";
    rule += "---|---|---|---|---|---|";
    writeln!(md, "{head}\n{rule}")?;
    let mut batch1: Vec<(f64, f64)> = Vec::new();
    for batch in [1usize, 16, 128] {
        let encoded: Vec<_> = rts
            .iter()
            .map(|r| encode_batch(&**r, input, batch))
            .collect::<Result<_, _>>()?;
        let burn_encoded = encode_batch(&burn, input, batch)?;
        // One bandwidth probe per batch, at the smallest working set of its rows (past 0): a
        // larger set reads no faster, so the floor stays a lower bound for every row.
        let bandwidth = read_bandwidth(step_cost(cfg, batch, 0).bytes as usize);
        for past in 0..steps {
            let t: Vec<f64> = rts
                .iter()
                .zip(&encoded)
                .map(|(r, e)| median_of(cli.reps, || one_step(&**r, e, past)).map(us))
                .collect::<Result<_, _>>()?;
            let burn_us = us(median_of(cli.reps, || one_step(&burn, &burn_encoded, past))?);
            let cost = step_cost(cfg, batch, past);
            // The slower of doing the FLOPs at the FMA peak and reading the bytes at the
            // bandwidth measured above.
            let floor = floor_seconds(cost, peak, bandwidth) * 1e6;
            let mut row = format!("| {batch} | {past} |");
            for x in &t {
                row += &format!(" {x:.1} |");
            }
            let ratio = if t.len() == 2 {
                format!("{:.2}", t[0] / t[1])
            } else {
                "–".into()
            };
            let ort_floor = t
                .get(1)
                .map(|o| format!("{:.1}", o / floor))
                .unwrap_or_else(|| "–".into());
            row += &format!(
                " {burn_us:.1} | {floor:.1} | {ratio} | {:.1} | {ort_floor} | {:.2} |",
                t[0] / floor,
                cost.flops / t[0] / 1e3
            );
            writeln!(md, "{row}")?;
            if batch == 1 && t.len() == 2 {
                batch1.push((t[0], t[1]));
            }
        }
    }
    if !batch1.is_empty() {
        let (a, b): (f64, f64) = batch1.iter().fold((0.0, 0.0), |(x, y), (p, q)| (x + p, y + q));
        writeln!(
            md,
            "\nBatch 1, mean over past 0…{}: tract {:.1} µs, ORT {:.1} µs, tract/ORT = {:.2} (goal ≤ 1.0).",
            steps - 1,
            a / batch1.len() as f64,
            b / batch1.len() as f64,
            a / b
        )?;
    }
    Ok(())
}

/// Table 2: the decoder work of a plan with the KV cache against recomputing with `decoder_full`.
fn cache_vs_recompute(md: &mut String, bench: &Bench) -> anyhow::Result<()> {
    let (cli, steps) = (&bench.cli, bench.steps());
    writeln!(
        md,
        "\n## The decoder work of a plan: KV cache vs recomputing with decoder_full (µs)\n"
    )?;
    writeln!(md, "| runtime | batch | cache ({steps} steps) | recompute ({steps} decoder_full runs) | cache/recompute |\n|---|---|---|---|---|")?;
    for r in &bench.runtimes {
        for batch in [1usize, 16] {
            let e = encode_batch(&**r, &bench.input, batch)?;
            let c = us(median_of(cli.reps, || cached_decode(&**r, &e, steps))?);
            let f = us(median_of(cli.reps, || recomputed_decode(&**r, &e, steps))?);
            writeln!(
                md,
                "| {} | {batch} | {c:.0} | {f:.0} | {:.2} (goal ≤ 0.5) |",
                r.name(),
                c / f
            )?;
        }
    }
    Ok(())
}

/// Table 3: the encoder alone and whole plans of 1, 16 and 128 samples; 128 samples also with a
/// decoder row per sample (samples sharing a prefix share one in the loop).
fn encoder_and_plans(md: &mut String, bench: &Bench) -> anyhow::Result<()> {
    let (cli, input) = (&bench.cli, &bench.input);
    writeln!(md, "\n## Encoder and whole plans (ms)\n")?;
    writeln!(
        md,
        "Samples whose actions so far agree share a decoder row (the loop's way); the last columns plan the \
         same 128 samples with a row each, the same candidates.\n"
    )?;
    writeln!(md, "| runtime | encoder | plan, 1 sample (greedy) | plan, 16 samples | plan, 128 samples | 128 / 1 | 128 samples, a row each | shared / a row each |\n|---|---|---|---|---|---|---|---|")?;
    let planner = bench.planner_of_model();
    let reps = cli.reps.min(7);
    for r in &bench.runtimes {
        let enc = median_of(cli.reps, || encoder(&**r, input))?.as_secs_f64() * 1e3;
        let mut row = format!("| {} | {enc:.2} |", r.name());
        let mut plans = Vec::new();
        for samples in [1usize, 16, 128] {
            let spec = samples_spec(samples, bench.status.speed());
            let p = median_of(reps, || plan(&**r, &planner, input, &spec))
                .map_err(|e| anyhow::anyhow!(e))?
                .as_secs_f64()
                * 1e3;
            plans.push(p);
            row += &format!(" {p:.2} |");
        }
        let spec = samples_spec(128, bench.status.speed());
        let own = median_of(reps, || {
            plan_sharing(&**r, &planner, input, &spec, RowSharing::PerSample)
        })
        .map_err(|e| anyhow::anyhow!(e))?
        .as_secs_f64()
            * 1e3;
        writeln!(
            md,
            "{row} {:.1} (goal ≤ 8) | {own:.2} | {:.2} |",
            plans[2] / plans[0],
            plans[2] / own
        )?;
    }
    if let Some(r) = bench.runtimes.first() {
        let spec = samples_spec(128, bench.status.speed());
        let mut rows = Vec::new();
        bench
            .planner_of_model()
            .plan_scenes_observed(
                &**r,
                input,
                &[SceneTask::new(&spec)],
                RowSharing::ByPrefix,
                &mut |_, l| rows.push((l.len() / JOINT_ACTIONS).to_string()),
            )
            .map_err(|e| anyhow::anyhow!(e))?;
        writeln!(
            md,
            "\nThe 128-sample plan ran {} decoder rows at its {} steps ({}).",
            rows.join(", "),
            rows.len(),
            r.name()
        )?;
    }
    Ok(())
}

/// Table 4: `POST /v1/plan` throughput and latency at 16 loopback clients, each runtime with
/// batching off and at each of `--batch-windows-us`.
fn http_load(md: &mut String, bench: &Bench) -> anyhow::Result<()> {
    let (cli, model) = (&bench.cli, &bench.model);
    writeln!(
        md,
        "\n## `POST /v1/plan` at 16 concurrent loopback clients ({:.0} s each, features input, greedy)\n",
        cli.load_seconds
    )?;
    writeln!(
        md,
        "| runtime | workers | batching | plans/s | p50 ms | p95 ms | p99 ms | errors | mean batch |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    let tokio_rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    let mut batchings = vec![BatchConfig::OFF];
    batchings.extend(cli.batch_windows_us.iter().map(|&w| BatchConfig {
        window: Duration::from_micros(w),
        max_rows: cli.max_batch.max(2),
    }));
    for (kind, batching) in [RuntimeKind::Tract, RuntimeKind::Ort]
        .into_iter()
        .flat_map(|k| batchings.iter().map(move |b| (k, *b)))
    {
        let config = ServerConfig {
            addr: "127.0.0.1:0".parse()?,
            batching,
            ..ServerConfig::default()
        };
        let Some(rt) = load_runtime(model, kind, config.workers) else {
            continue;
        };
        let app = App::new(model.clone(), rt, config.clone());
        let server = tokio_rt.block_on(RunningServer::start(Arc::clone(&app), config.addr))?;
        let body = serde_json::to_vec(&tisa_bench::inputs::features_request(&model.manifest, 1, 0))?;
        let load = LoadConfig {
            addr: server.addr,
            path: "/v1/plan".into(),
            concurrency: 16,
            duration: Duration::from_secs_f64(cli.load_seconds),
            max_requests: 1_000_000,
            bodies: vec![body],
        }
        .checked()
        .map_err(|e| anyhow::anyhow!(e))?;
        let metrics = || {
            tisa_server::http::client::get(server.addr, "/metrics")
                .map(|r| r.text())
                .unwrap_or_default()
        };
        let before = metrics();
        let rep = run(&load);
        let batch = mean_batch(&before, &metrics()).map_or("–".into(), |b| format!("{b:.2}"));
        let label = if batching.enabled() {
            format!("≤ {} rows, {} µs", batching.max_rows, batching.window.as_micros())
        } else {
            "off".into()
        };
        let mut l = rep.latencies.clone();
        l.sort();
        let ms = |p| percentile(&l, p).as_secs_f64() * 1e3;
        writeln!(
            md,
            "| {} | {} | {label} | {:.1} | {:.2} | {:.2} | {:.2} | {} | {batch} |",
            kind.name(),
            config.workers,
            rep.throughput(),
            ms(50.0),
            ms(95.0),
            ms(99.0),
            rep.failed()
        )?;
        tokio_rt.block_on(server.shutdown())?;
    }
    Ok(())
}
