//! `tisa-import`: Argoverse 2 logs and scenarios → scene shards; scores and plans on them.

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tisa_import::evaluate::{evaluate, Sampling};
use tisa_import::served_model::{scene_request, ServedModel};
use tisa_import::{ImportReport, SceneOptions};
use tisa_runtime::RuntimeKind;
use tisa_scenes::{Dataset, Scene};

#[derive(Parser)]
#[command(
    name = "tisa-import",
    about = "Real driving data for the TISA toolkit: import Argoverse 2 logs and scenarios as scene shards, score baselines and a served model on them"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Args)]
#[group(required = true, multiple = false)]
struct Av2Source {
    /// A sensor-dataset log folder (annotations, city_SE3_egovehicle, map/, sensors/lidar/).
    #[arg(long)]
    log: Option<PathBuf>,
    /// A motion-forecasting scenario folder (scenario_*.parquet, log_map_archive_*.json).
    #[arg(long)]
    scenario: Option<PathBuf>,
}

#[derive(Args)]
struct ServedArgs {
    /// The exported model folder to serve.
    #[arg(long, default_value = "models/default")]
    model: PathBuf,
    /// tract (pure Rust) or ort (ONNX Runtime).
    #[arg(long, default_value = "tract")]
    runtime: RuntimeKind,
}

#[derive(Subcommand)]
enum Cmd {
    /// Import an Argoverse 2 log or scenario: a scene every 0.5 s where 1.5 s of past and the
    /// future asked for are recorded, one shard, a report, and the LiDAR sweeps' `sensors` requests.
    Av2 {
        #[command(flatten)]
        source: Av2Source,
        /// Output folder (created if missing).
        #[arg(long)]
        out: PathBuf,
        /// Future steps of 0.1 s a scene needs: 50 (the format's 5 s) or down to 40 (the
        /// 4 s the PDM score reads).
        #[arg(long, default_value_t = tisa_scenes::scene::FUTURE_STEPS)]
        min_future: usize,
    },
    /// Score the human log, PDM-Closed and constant velocity, and (unless --no-model) a served
    /// model greedy and best-of-N by likelihood, on every scene of a folder of shards.
    Eval {
        #[arg(long)]
        data: PathBuf,
        #[command(flatten)]
        served: ServedArgs,
        /// Score the baselines only.
        #[arg(long)]
        no_model: bool,
        /// Candidates of the sampled request (temperature 1); 1 plans greedily only.
        #[arg(long, default_value_t = 16)]
        samples: usize,
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// Also print each scene's PDMS per planner, with the sub-metrics that failed.
        #[arg(long)]
        per_scene: bool,
    },
    /// The recorded LiDAR sweep against the sensor model on the same scene: BEV agreement,
    /// point counts and the model's plans from each; a PNG of both rasters.
    Lidar {
        /// The folder `av2 --log` wrote (its `lidar/` holds the sweep's scene and request).
        #[arg(long)]
        data: PathBuf,
        #[command(flatten)]
        served: ServedArgs,
        /// Where to write the raster picture (PNG).
        #[arg(long)]
        out: PathBuf,
    },
    /// Draw imported scenes with the human's future and the model's greedy plan (PNG mosaic).
    Picture {
        #[arg(long)]
        data: PathBuf,
        #[command(flatten)]
        served: ServedArgs,
        /// Scene indices in the folder's dataset order.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        index: Vec<usize>,
        /// Pixels per scene and half the side in metres.
        #[arg(long, default_value_t = 320)]
        size: usize,
        #[arg(long, default_value_t = 40.0)]
        range: f64,
        #[arg(long, default_value_t = 2)]
        columns: usize,
        #[arg(long)]
        out: PathBuf,
    },
}

fn print_report(r: &ImportReport, seconds: f64) {
    println!(
        "{} ({}, {:.1} s at 0.1 s = {} steps): {} scenes{} in {:.2} s",
        r.source,
        r.kind,
        r.duration_s,
        r.steps,
        r.scenes.len(),
        r.shard
            .as_ref()
            .map(|p| format!(" → {}", p.display()))
            .unwrap_or_default(),
        seconds
    );
    if let (Some(a), Some(b)) = (r.scenes.first(), r.scenes.last()) {
        println!("  scenes at t = {:.1} … {:.1} s", a.time_s, b.time_s);
    }
    let mut reasons: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    for d in &r.dropped {
        reasons.entry(d.reason.as_str()).or_default().push(d.time_s);
    }
    for (why, times) in reasons {
        let list: Vec<String> = times.iter().map(|t| format!("{t:.1}")).collect();
        println!("  dropped {} (t = {} s): {why}", times.len(), list.join(", "));
    }
    for l in &r.lidar {
        println!(
            "  LiDAR sweep {} (t = {:.1} s, {} points, ground at {:.2} m): scene {}, request {}",
            l.timestamp_ns,
            l.time_s,
            l.points,
            l.ground_height,
            l.shard.display(),
            l.request.display()
        );
    }
    for n in &r.notes {
        println!("  {n}");
    }
}

fn load_scenes(data: &Path) -> Result<Vec<Scene>> {
    let ds = Dataset::open(data)?;
    Ok(ds.iter().collect::<Result<Vec<_>, _>>()?)
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Av2 {
            source,
            out,
            min_future,
        } => {
            if !(40..=tisa_scenes::scene::FUTURE_STEPS).contains(&min_future) {
                bail!("--min-future must be 40 ..= {}", tisa_scenes::scene::FUTURE_STEPS);
            }
            let opts = SceneOptions {
                min_future,
                ..Default::default()
            };
            let start = Instant::now();
            let report = match (&source.log, &source.scenario) {
                (Some(dir), _) => tisa_import::import_log(dir, &out, &opts)?,
                (_, Some(dir)) => tisa_import::import_scenario(dir, &out, &opts)?,
                _ => bail!("give --log DIR or --scenario DIR"),
            };
            print_report(&report, start.elapsed().as_secs_f64());
        }
        Cmd::Eval {
            data,
            served,
            no_model,
            samples,
            seed,
            per_scene,
        } => {
            let scenes = load_scenes(&data)?;
            let model = match no_model {
                true => None,
                false => Some(ServedModel::start(&served.model, served.runtime)?),
            };
            let bar = ProgressBar::new(scenes.len() as u64);
            bar.set_style(
                ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} scenes")
                    .context("progress style")?,
            );
            let start = Instant::now();
            let ev = evaluate(&scenes, model.as_ref(), Sampling { samples, seed }, &|n| {
                bar.set_position(n as u64)
            })?;
            bar.finish_and_clear();
            println!(
                "{} scenes of {} ({}, {:.1} s)",
                scenes.len(),
                data.display(),
                model
                    .as_ref()
                    .map(|m| format!("{} on {}", served.model.display(), m.app.runtime_name()))
                    .unwrap_or("baselines only".into()),
                start.elapsed().as_secs_f64()
            );
            print!("{}", ev.table());
            if per_scene {
                print!("\n{}", ev.per_scene());
            }
        }
        Cmd::Lidar { data, served, out } => lidar(&data, &served, &out)?,
        Cmd::Picture {
            data,
            served,
            index,
            size,
            range,
            columns,
            out,
        } => {
            let ds = Dataset::open(&data)?;
            let model = ServedModel::start(&served.model, served.runtime)?;
            let mut images = Vec::new();
            for i in index {
                let scene = ds.get(i)?;
                let reply = model.plan(&scene_request(&scene, 1, 0))?;
                images.push(tisa_import::picture::plan_picture(
                    &scene,
                    &reply.plan.poses,
                    size,
                    range,
                ));
            }
            let img = tisa_import::picture::mosaic(&images, columns);
            img.save(&out).with_context(|| format!("writing {}", out.display()))?;
            println!(
                "{} scenes drawn to {} ({}×{})",
                images.len(),
                out.display(),
                img.width(),
                img.height()
            );
        }
    }
    Ok(())
}

/// `tisa-import lidar`: every sweep scene of `data/lidar/`, planned from the real sweep and
/// from the sensor model, with the rasters compared.
fn lidar(data: &Path, served: &ServedArgs, out: &Path) -> Result<()> {
    let dir = data.join("lidar");
    let requests = tisa_import::folder::matching(&dir, "", ".sensors.json")?;
    if requests.is_empty() {
        bail!(
            "{}: no *.sensors.json (import a log that has a LiDAR sweep with `tisa-import av2 --log`)",
            dir.display()
        );
    }
    let model = ServedModel::start(&served.model, served.runtime)?;
    let cfg = tisa_server::inputs::scene::example_config(&model.app.model);
    for request_path in requests {
        let name = request_path
            .to_string_lossy()
            .trim_end_matches(".sensors.json")
            .to_string();
        let shard = PathBuf::from(format!("{name}.{}", tisa_scenes::shard::EXTENSION));
        let scene = tisa_scenes::ShardReader::open(&shard)?.get(0)?;
        let body: serde_json::Value = serde_json::from_slice(
            &std::fs::read(&request_path).with_context(|| format!("reading {}", request_path.display()))?,
        )
        .with_context(|| format!("{} is not JSON", request_path.display()))?;
        let body = tisa_import::lidar_sweep::with_past_sweep(body, &scene, &cfg);
        let real_points =
            tisa_server::http::request::parse(body.to_string().as_bytes(), &model.app.shapes, &Default::default())
                .map_err(|e| anyhow::anyhow!("{}: {}: {}", request_path.display(), e.field, e.message))?;
        let tisa_server::inputs::Input::Sensors { points, .. } = real_points.input else {
            bail!("{} holds no `sensors` input", request_path.display());
        };
        let synthetic = tisa_scenes::lidar::render(&scene, &cfg.lidar);
        let (cmp, real_bev, synth_bev) = tisa_import::lidar_compare::compare(&points, &synthetic, &cfg.bev);
        let from_real = model.plan(&body)?;
        let from_model = model.plan(&scene_request(&scene, 1, 0))?;
        let (mean, last) = tisa_import::lidar_compare::plan_distance(&from_real.plan.poses, &from_model.plan.poses);
        println!(
            "scene {} ({}), BEV {} px at {} m:",
            scene.id,
            shard.display(),
            cfg.bev.size,
            cfg.bev.resolution
        );
        println!("| | real sweep | sensor model |\n| --- | --- | --- |");
        println!("| points | {} | {} |", cmp.real_points, cmp.synthetic_points);
        println!(
            "| points in the raster | {} | {} |",
            cmp.real_in_raster, cmp.synthetic_in_raster
        );
        for c in &cmp.channels {
            println!("| {} cells | {} | {} |", c.name, c.real_cells, c.synthetic_cells);
        }
        println!("\n| channel | occupancy IoU | mean abs difference |\n| --- | --- | --- |");
        for c in &cmp.channels {
            println!("| {} | {:.3} | {:.3} |", c.name, c.iou, c.mean_abs_difference);
        }
        let fmt = |p: &[[f64; 3]]| {
            p.iter()
                .map(|q| format!("({:.1}, {:.1})", q[0], q[1]))
                .collect::<Vec<_>>()
                .join(" ")
        };
        println!("\nplan from the real sweep:   {}", fmt(&from_real.plan.poses));
        println!("plan from the sensor model: {}", fmt(&from_model.plan.poses));
        println!(
            "L2 between the plans: mean {mean:.2} m over the {} poses, {last:.2} m at {:.1} s",
            from_real.plan.poses.len(),
            from_real.horizon.duration()
        );
        let pdm = tisa_scenes::PdmScorer::default();
        let scorer = pdm.prepare(&scene)?;
        let v0 = scene.ego.velocity[0];
        for (what, plan) in [
            (
                "the plan from the real sweep",
                from_real.plan.trajectory(from_real.horizon.dt, v0),
            ),
            (
                "the plan from the sensor model",
                from_model.plan.trajectory(from_model.horizon.dt, v0),
            ),
            (
                "the human's recorded future",
                tisa_scenes::baselines::expert(&scene, pdm.config.horizon)?,
            ),
        ] {
            let r = scorer.score(&plan)?;
            println!(
                "PDMS of {what}: {:.3} (NC {} DAC {} TTC {} C {} EP {:.3})",
                r.pdms, r.nc, r.dac, r.ttc, r.comfort, r.ep
            );
        }
        let img = tisa_import::lidar_compare::picture(&real_bev, &synth_bev, 2);
        img.save(out).with_context(|| format!("writing {}", out.display()))?;
        println!(
            "rasters (real | sensor model | real only magenta, model only cyan, both white) → {}",
            out.display()
        );
    }
    Ok(())
}
