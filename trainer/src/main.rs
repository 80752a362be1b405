//! `trainer`: imitation training and evaluation of the TISA planner.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use tisa_trainer::checkpoint::read_run_config;
use tisa_trainer::data::ExampleSource;
use tisa_trainer::eval::{evaluate, EvalOptions};
use tisa_trainer::scenes_source::ScenesSource;
use tisa_trainer::train::{train, TrainOptions};
use tisa_trainer::Preset;

#[derive(Parser)]
#[command(name = "trainer", about = "Train and evaluate the TISA planner (burn, CPU)")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Imitation training; resumes from the run's last checkpoint by itself.
    Train {
        /// tiny, small, paper, or the path of a preset JSON file.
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
        /// Print one JSON object as the last line.
        #[arg(long)]
        json: bool,
    },
    /// Measures how fast examples are rendered from a scenes directory (one thread).
    DataRate {
        #[arg(long)]
        preset: String,
        #[arg(long)]
        data: PathBuf,
        #[arg(long, default_value_t = 100)]
        count: usize,
    },
    /// Closed-form evaluation of a run's latest checkpoint on a scenes split.
    Eval {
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
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Cmd::Train {
            preset,
            data,
            out,
            steps,
            threads,
            json,
        } => {
            let preset = Preset::load(&preset)?;
            let source =
                ScenesSource::open(&data, &preset.model).with_context(|| format!("opening {}", data.display()))?;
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
                progress: std::io::stderr().is_terminal(),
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
        }
        Cmd::DataRate { preset, data, count } => {
            let preset = Preset::load(&preset)?;
            let source = ScenesSource::open(&data, &preset.model)?;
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
        }
        Cmd::Eval {
            checkpoint,
            data,
            split,
            limit,
            batch,
            pictures,
            picture_count,
            json,
        } => {
            let run = read_run_config(&checkpoint)?;
            let source =
                ScenesSource::open(&data, &run.model).with_context(|| format!("opening {}", data.display()))?;
            let found = source.dataset().split().name();
            if found != split {
                bail!("{} holds the {found} split, not {split}", data.display());
            }
            let report = evaluate(
                &checkpoint,
                &source,
                &EvalOptions {
                    limit,
                    batch,
                    progress: std::io::stderr().is_terminal(),
                    pictures: pictures.map(|p| (p, picture_count)),
                },
            )?;
            eprintln!("{}", report.table());
            if json {
                println!("{}", serde_json::to_string(&report)?);
            }
        }
    }
    Ok(())
}
