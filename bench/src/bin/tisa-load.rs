//! `tisa-load --addr 127.0.0.1:8080 [--concurrency 16] [--duration-s 10] [--max-requests N]
//! [--body FILE]... [--samples N]`: a bounded, loopback-only load on `POST /v1/plan`. Without
//! `--body` it builds a `features` request of the served model's shapes from `GET /v1/model`.

use clap::Parser;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tisa_bench::load::{run, LoadConfig};

#[derive(Debug, Parser)]
#[command(name = "tisa-load")]
struct Cli {
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    #[arg(long, default_value = "/v1/plan")]
    path: String,
    /// Client threads, each with one request at a time.
    #[arg(long, default_value_t = 16)]
    concurrency: usize,
    /// Stop after this many seconds (at most 300).
    #[arg(long, default_value_t = 10.0)]
    duration_s: f64,
    /// Stop after this many requests.
    #[arg(long, default_value_t = 100_000)]
    max_requests: usize,
    /// Request files, sent in turn (the mix); default: a features request for the served model.
    #[arg(long)]
    body: Vec<PathBuf>,
    /// `samples` of the generated request.
    #[arg(long, default_value_t = 1)]
    samples: usize,
    /// Print one JSON object as the last line.
    #[arg(long)]
    json: bool,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let mut bodies = Vec::new();
    for p in &cli.body {
        bodies.push(std::fs::read(p).map_err(|e| anyhow::anyhow!("{}: {e}", p.display()))?);
    }
    if bodies.is_empty() {
        if !cli.addr.ip().is_loopback() {
            anyhow::bail!("{} is not a loopback address", cli.addr);
        }
        let r =
            tisa_server::http::client::get(cli.addr, "/v1/model").map_err(|e| anyhow::anyhow!("GET /v1/model: {e}"))?;
        let manifest: tisa_core::Manifest =
            serde_json::from_slice(&r.body).map_err(|e| anyhow::anyhow!("GET /v1/model: {e}"))?;
        bodies.push(serde_json::to_vec(&tisa_bench::inputs::features_request(
            &manifest,
            cli.samples,
            0,
        ))?);
    }
    let cfg = LoadConfig {
        addr: cli.addr,
        path: cli.path.clone(),
        concurrency: cli.concurrency,
        duration: Duration::from_secs_f64(cli.duration_s.max(0.0)),
        max_requests: cli.max_requests,
        bodies,
    }
    .checked()
    .map_err(|e| anyhow::anyhow!(e))?;
    eprintln!(
        "{} clients for up to {:.1} s / {} requests against http://{}{}",
        cfg.concurrency,
        cfg.duration.as_secs_f64(),
        cfg.max_requests,
        cfg.addr,
        cfg.path
    );
    let metrics = || {
        tisa_server::http::client::get(cfg.addr, "/metrics")
            .map(|r| r.text())
            .unwrap_or_default()
    };
    let before = metrics();
    let report = run(&cfg);
    let batch = tisa_bench::load::mean_batch(&before, &metrics());
    println!(
        "{}{}",
        report.summary(),
        batch
            .map(|b| format!(" | mean batch {b:.2} requests"))
            .unwrap_or_default()
    );
    if cli.json {
        let mut l = report.latencies.clone();
        l.sort();
        let ms = |p| tisa_bench::load::percentile(&l, p).as_secs_f64() * 1e3;
        println!(
            "{}",
            serde_json::json!({"concurrency": cfg.concurrency, "ok": report.ok(), "failed": report.failed(), "transport_errors": report.errors,
                "seconds": report.elapsed.as_secs_f64(), "throughput": report.throughput(), "p50_ms": ms(50.0), "p95_ms": ms(95.0), "p99_ms": ms(99.0),
                "statuses": report.statuses, "mean_batch": batch})
        );
    }
    Ok(())
}
