//! The entry point: checkpoint → `encoder.onnx`, `step.onnx`, `decoder_full.onnx`,
//! `manifest.json`, parity-checked against the burn model before the manifest is written.

use crate::error::ExportError;
use crate::graphs::{build_graphs, GraphSet};
use crate::manifest::{build_manifest, manifest_json, model_id, MANIFEST_FILE, PRODUCER};
use crate::onnx::{ModelMeta, Opset, DEFAULT_OPSET};
use crate::parity::{self, ParityOptions, ServedRuntimes};
use crate::weights::from_burn::{batch_norm_eps, weights_of};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tisa_core::manifest::{config_hash, sha256_hex, Manifest};
use tisa_runtime::GraphBytes;
use tisa_trainer::infer::BurnRuntime;
use tisa_trainer::TisaPlanner;

/// How to export.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    /// ONNX opset (17 by default; 11..=21 are written, LayerNormalization decomposed before 17).
    pub opset: i64,
    pub parity: ParityOptions,
    /// Real scenes (test split of `tisa-scenes`) for the parity check; 0 for random inputs only.
    pub scene_cases: usize,
    /// Print progress lines on stderr.
    pub progress: bool,
    /// The ONNX Runtime library of the parity check (`--ort-lib`); else `ORT_DYLIB_PATH`, else
    /// a `.venv` at or above the working directory.
    pub ort_lib: Option<std::path::PathBuf>,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            opset: DEFAULT_OPSET,
            parity: ParityOptions::default(),
            scene_cases: 16,
            progress: false,
            ort_lib: None,
        }
    }
}

/// One written file.
#[derive(Debug, Clone, PartialEq)]
pub struct FileReport {
    pub file: String,
    pub bytes: u64,
    pub sha256: String,
}

/// Wall-clock seconds of each phase.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Timings {
    pub load_s: f64,
    pub build_s: f64,
    pub write_s: f64,
    pub parity_s: f64,
    pub total_s: f64,
}

/// What an export wrote and measured.
#[derive(Debug, Clone)]
pub struct ExportReport {
    pub out_dir: PathBuf,
    pub model_id: String,
    pub opset: i64,
    pub files: Vec<FileReport>,
    /// Number of parameter values in the checkpoint.
    pub parameters: usize,
    pub manifest: Manifest,
    pub timings: Timings,
}

struct Progress(bool);

impl Progress {
    fn say(&self, msg: &str) {
        if self.0 {
            eprintln!("[exporter] {msg}");
        }
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ExportError> {
    let tmp = path.with_extension("tmp-export");
    std::fs::write(&tmp, bytes).map_err(|e| ExportError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| ExportError::io(path, e))
}

/// Exports the newest checkpoint of the run in `run_dir` into `out_dir`.
pub fn export(run_dir: &Path, out_dir: &Path, opts: &ExportOptions) -> Result<ExportReport, ExportError> {
    let started = Instant::now();
    // Refuse an unwritable opset before the (slow) load.
    Opset::new(opts.opset)?;
    let progress = Progress(opts.progress);
    progress.say(&format!("loading the checkpoint of {}", run_dir.display()));
    let (_, model) = tisa_trainer::checkpoint::load_model(run_dir).map_err(|e| ExportError::Checkpoint {
        path: run_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let load_s = started.elapsed().as_secs_f64();
    let mut report = export_model(&model, out_dir, opts)?;
    report.timings.load_s = load_s;
    report.timings.total_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Builds the three graphs of `model` (no files).
pub fn graphs_of(model: &TisaPlanner, opset: i64) -> Result<(GraphSet, String, usize), ExportError> {
    let opset = Opset::new(opset)?;
    let cfg = model.config();
    let mut weights = weights_of(model)?;
    let bn_eps = batch_norm_eps(model)?;
    let id = model_id(cfg, &weights.sha256());
    let meta = ModelMeta {
        producer_name: PRODUCER.into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: format!("TISA planner ({} preset): see docs/architecture.md", cfg.preset),
        props: vec![
            ("model_id".into(), id.clone()),
            ("config_hash".into(), config_hash(cfg)),
            ("preset".into(), cfg.preset.clone()),
            ("opset".into(), opset.version().to_string()),
        ],
    };
    let graphs = build_graphs(cfg, &mut weights, opset, bn_eps, &meta)?;
    Ok((graphs, id, weights.numel()))
}

/// Exports an in-memory model into `out_dir` (what [`export`] does after loading).
pub fn export_model(model: &TisaPlanner, out_dir: &Path, opts: &ExportOptions) -> Result<ExportReport, ExportError> {
    let started = Instant::now();
    let progress = Progress(opts.progress);
    let cfg = model.config().clone();
    if cfg.status_only {
        return Err(ExportError::Config(
            "a status-only model is the evaluation baseline that sees no sensors; it is scored with \
             `trainer eval`, and has no graphs to serve"
                .into(),
        ));
    }
    progress.say(&format!(
        "building the graphs ({} preset, opset {})",
        cfg.preset, opts.opset
    ));
    let (graphs, id, parameters) = graphs_of(model, opts.opset)?;
    let build_s = started.elapsed().as_secs_f64();
    for g in graphs.all() {
        progress.say(&format!("  {}: {} nodes, {} bytes", g.file, g.nodes, g.bytes.len()));
    }

    let t = Instant::now();
    let manifest_path = write_graphs(out_dir, &graphs)?;
    let write_s = t.elapsed().as_secs_f64();

    let t = Instant::now();
    let run = check_written(model, out_dir, &graphs, opts, &progress)?;
    if let Err(e) = parity::enforce(&run) {
        for g in graphs.all() {
            let _ = std::fs::remove_file(out_dir.join(g.file));
        }
        return Err(e);
    }
    let parity_s = t.elapsed().as_secs_f64();

    let manifest = build_manifest(&cfg, &id, opts.opset, &graphs, run.parity);
    manifest.check().map_err(ExportError::Config)?;
    let text = manifest_json(&manifest)?;
    write_atomic(&manifest_path, text.as_bytes())?;
    progress.say(&format!("wrote {} ({})", manifest_path.display(), id));

    let mut files: Vec<FileReport> = graphs.all().iter().map(|g| file_report(g.file, &g.bytes)).collect();
    files.push(file_report(MANIFEST_FILE, text.as_bytes()));
    let total_s = started.elapsed().as_secs_f64();
    Ok(ExportReport {
        out_dir: out_dir.to_path_buf(),
        model_id: id,
        opset: opts.opset,
        files,
        parameters,
        manifest,
        timings: Timings {
            load_s: 0.0,
            build_s,
            write_s,
            parity_s,
            total_s,
        },
    })
}

/// Writes the graphs into `out_dir` (each atomically), first removing a manifest there so that
/// a stale one never describes the new graphs while they are checked; returns the manifest's
/// path.
fn write_graphs(out_dir: &Path, graphs: &GraphSet) -> Result<PathBuf, ExportError> {
    std::fs::create_dir_all(out_dir).map_err(|e| ExportError::io(out_dir, e))?;
    let manifest_path = out_dir.join(MANIFEST_FILE);
    if manifest_path.exists() {
        std::fs::remove_file(&manifest_path).map_err(|e| ExportError::io(&manifest_path, e))?;
    }
    for g in graphs.all() {
        write_atomic(&out_dir.join(g.file), &g.bytes)?;
    }
    Ok(manifest_path)
}

/// The parity check of the graphs as written in `out_dir`, read back and loaded as the server
/// loads them (tract and ONNX Runtime), against `model` in burn: random inputs, greedy plans
/// and rendered test scenes.
fn check_written(
    model: &TisaPlanner,
    out_dir: &Path,
    graphs: &GraphSet,
    opts: &ExportOptions,
    progress: &Progress,
) -> Result<parity::ParityRun, ExportError> {
    let cfg = model.config();
    progress.say("parity: loading the written graphs in tract and onnxruntime");
    let read = |f: &str| std::fs::read(out_dir.join(f)).map_err(|e| ExportError::io(&out_dir.join(f), e));
    let (enc, step, full) = (
        read(graphs.encoder.file)?,
        read(graphs.step.file)?,
        read(graphs.decoder_full.file)?,
    );
    // The runtimes as the server builds them, over the bytes just written.
    let bytes = GraphBytes {
        config: cfg,
        encoder: &enc,
        step: &step,
        decoder_full: &full,
    };
    let served = ServedRuntimes::load(&bytes, opts.ort_lib.as_deref())?;
    let scenes = if opts.scene_cases > 0 {
        progress.say(&format!("parity: rendering {} test scenes", opts.scene_cases));
        crate::scenes::scene_batches(cfg, opts.scene_cases, opts.parity.seed, opts.parity.batch)?
    } else {
        Vec::new()
    };
    progress.say(&format!(
        "parity: {} random cases, {} random greedy plans, {} scenes, in burn, tract and onnxruntime",
        opts.parity.random_cases, opts.parity.plan_cases, opts.scene_cases
    ));
    let run = parity::check(&BurnRuntime::new(model), &served.checked(), cfg, &opts.parity, &scenes)?;
    for r in &run.parity.records {
        progress.say(&format!(
            "  {:<22} {:<12} {:<7} {:>4} cases  max |Δ| {:.2e}  max |ref| {:.2e}  rel {:.2e}",
            r.graph, r.runtime, r.inputs, r.cases, r.max_abs_diff, r.max_abs_reference, r.max_rel_diff
        ));
    }
    progress.say(&format!(
        "  greedy plans agreeing: {}/{}",
        run.parity.plans_agreeing, run.parity.plans_compared
    ));
    Ok(run)
}

fn file_report(file: &str, bytes: &[u8]) -> FileReport {
    FileReport {
        file: file.to_string(),
        bytes: bytes.len() as u64,
        sha256: sha256_hex(bytes),
    }
}
