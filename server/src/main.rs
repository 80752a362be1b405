//! `tisa-server --model DIR [--runtime tract|ort] [--addr 127.0.0.1:8080] [--ort-lib PATH]
//! [--max-batch ROWS --batch-window-us US]`

use clap::Parser;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use tisa_runtime::{InputShapes, ModelFiles, Planner, Runtime, RuntimeKind, RuntimeOptions};
use tisa_server::config::{BatchConfig, ServerConfig};
use tisa_server::http::App;
use tisa_server::planning::invariance;

/// Serves a TISA planner: POST /v1/plan, GET /healthz, /v1/model, /metrics, /openapi.json.
#[derive(Debug, Parser)]
#[command(name = "tisa-server", version)]
struct Cli {
    /// The model directory (encoder.onnx, step.onnx, decoder_full.onnx, manifest.json).
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// tract (pure Rust) or ort (ONNX Runtime).
    #[arg(long, default_value = "tract")]
    runtime: RuntimeKind,
    #[arg(long, default_value = "127.0.0.1:8080")]
    addr: SocketAddr,
    /// The ONNX Runtime shared library; else ORT_DYLIB_PATH, else the project's .venv.
    #[arg(long)]
    ort_lib: Option<PathBuf>,
    /// Plans computed at once (default: the CPU count, at most 16).
    #[arg(long)]
    workers: Option<usize>,
    /// Plan requests admitted at once; more are answered 503 with Retry-After.
    #[arg(long, default_value_t = 64)]
    max_in_flight: usize,
    /// Per-request timeout, milliseconds (answered 504).
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
    /// Largest request body, bytes (default: what the largest legitimate request needs, two
    /// LiDAR sweeps of the most points and a camera image).
    #[arg(long)]
    max_body_bytes: Option<usize>,
    /// Largest `samples` of a request.
    #[arg(long, default_value_t = 256)]
    max_samples: usize,
    /// Threads inside one graph run (ORT only; tract runs a graph on one thread).
    #[arg(long, default_value_t = 1)]
    intra_threads: usize,
    /// Dynamic batching: plan requests arriving close together share one encoder call and one
    /// step loop, up to this many decoder rows (the samples of all of them). 1: off. Default: 16
    /// with ort (where it pays, if the start-up probe finds it exact), off with tract.
    #[arg(long)]
    max_batch: Option<usize>,
    /// With batching: how long the first request of a batch waits for others, microseconds
    /// (0: batch only the requests already waiting for a worker, delaying none).
    #[arg(long, default_value_t = 0)]
    batch_window_us: u64,
    /// Batch even when the runtime's answers depend on the batch (the start-up probe found a
    /// request whose plan changed in its last bits when batched; tract does this).
    #[arg(long)]
    batch_inexact: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()))
        .init();
    let cli = Cli::parse();
    let defaults = ServerConfig::default();
    let mut config = ServerConfig {
        addr: cli.addr,
        workers: cli.workers.map(|w| w.max(1)).unwrap_or(defaults.workers),
        max_in_flight: cli.max_in_flight.max(1),
        request_timeout: Duration::from_millis(cli.timeout_ms.max(1)),
        max_body_bytes: cli.max_body_bytes.unwrap_or(defaults.max_body_bytes),
        ..defaults
    };
    config.limits.max_samples = cli.max_samples.max(1);
    config.batching = match cli.max_batch {
        Some(rows) => BatchConfig {
            window: Duration::from_micros(cli.batch_window_us),
            max_rows: rows.max(1),
        },
        None => BatchConfig {
            window: Duration::from_micros(cli.batch_window_us),
            ..BatchConfig::default_for(cli.runtime)
        },
    };

    let model =
        ModelFiles::load(&cli.model).map_err(|e| anyhow::anyhow!("refusing model {}: {e}", cli.model.display()))?;
    let options = RuntimeOptions {
        kind: cli.runtime,
        intra_threads: cli.intra_threads.max(1),
        prepared: config.workers,
        ort_lib: cli.ort_lib.clone(),
    };
    let started = std::time::Instant::now();
    let rt = tisa_runtime::load(&model.graphs(), &options)
        .map_err(|e| anyhow::anyhow!("cannot load the model into {}: {e}", cli.runtime.name()))?;
    tracing::info!(
        model = %model.model_id(),
        runtime = cli.runtime.name(),
        workers = config.workers,
        "graphs loaded and optimised in {:.0} ms",
        started.elapsed().as_secs_f64() * 1e3
    );
    config.batching = settle_batching(&cli, &model, &*rt, config.batching)?;
    if config.batching.enabled() {
        tracing::info!(
            "batching: up to {} rows, window {} µs",
            config.batching.max_rows,
            config.batching.window.as_micros()
        );
    }
    let app = App::new(model, rt, config.clone());
    let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(config.addr).await?;
        tracing::info!("listening on http://{}", listener.local_addr()?);
        tisa_server::http::serve::serve(app, listener, tisa_server::http::serve::shutdown_signal()).await?;
        tracing::info!("stopped");
        Ok::<_, anyhow::Error>(())
    })
}

/// Batching only where it is exact (the probe of `invariance`), unless `--batch-inexact`; when it
/// is not and batching was not asked for, it is turned off rather than refused.
fn settle_batching(
    cli: &Cli,
    model: &ModelFiles,
    rt: &dyn Runtime,
    batching: BatchConfig,
) -> anyhow::Result<BatchConfig> {
    if !batching.enabled() {
        return Ok(batching);
    }
    let planner = Planner::of(&model.manifest);
    let name = cli.runtime.name();
    let probe = invariance::probe_requests(&InputShapes::of(&model.manifest.config));
    match invariance::check(&planner, rt, &probe) {
        Ok(()) => {
            tracing::info!("batching is exact with {name}: batched answers are bit-identical");
            Ok(batching)
        }
        Err(e) if cli.batch_inexact => {
            tracing::warn!("batching with {name} is not exact ({e}): a batched answer may differ from the unbatched one in its last bits");
            Ok(batching)
        }
        Err(e) if cli.max_batch.is_none() => {
            tracing::warn!("not batching: with {name} it would change answers ({e})");
            Ok(BatchConfig::OFF)
        }
        Err(e) => anyhow::bail!(
            "batching would change answers with {name}: {e}; serve without --max-batch, with --runtime ort, or pass --batch-inexact"
        ),
    }
}
