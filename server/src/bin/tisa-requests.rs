//! `tisa-requests --out examples [--seed 3] [--model DIR]`: writes example `POST /v1/plan`
//! bodies for a generated scene of the world: `plan_scene.json` (structured scene, any model),
//! `plan_sensors.json` (its LiDAR sweep as points; with `--model` a model with the past-sweep
//! channel also gets the earlier sweep as `past_lidar`), `plan_sampled.json` (the scene,
//! 8 samples) and, with `--model`, `plan_features.json` (its BEV at that model's raster).

use clap::Parser;
use serde_json::json;
use std::path::PathBuf;
use tisa_server::http::json_fields::{encode_f32, encode_points};

#[derive(Debug, Parser)]
#[command(name = "tisa-requests")]
struct Cli {
    #[arg(long, default_value = "examples")]
    out: PathBuf,
    /// The generator seed of the scene.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// A model directory, for the features request (BEV at its raster).
    #[arg(long)]
    model: Option<PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    std::fs::create_dir_all(&cli.out)?;
    // What a caller has at serving time: no futures.
    let scene = tisa_scenes::forecast::present_only(&tisa_scenes::generate(cli.seed));
    let status = tisa_scenes::example::status(&scene);
    let ego =
        json!({"velocity": status.velocity, "acceleration": status.acceleration, "command": status.command.name()});
    let write = |name: &str, v: &serde_json::Value| -> anyhow::Result<()> {
        let p = cli.out.join(name);
        std::fs::write(&p, serde_json::to_string_pretty(v)? + "\n")?;
        eprintln!("wrote {}", p.display());
        Ok(())
    };
    write("plan_scene.json", &json!({"scene": scene}))?;
    write(
        "plan_sampled.json",
        &json!({"scene": scene, "samples": 8, "temperature": 1.0, "top_k": 64, "seed": 7}),
    )?;
    let model = match &cli.model {
        Some(dir) => Some(tisa_runtime::ModelFiles::load(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?),
        None => None,
    };
    let lidar_cfg = tisa_scenes::lidar::LidarConfig::default();
    let lidar = tisa_scenes::lidar::render(&scene, &lidar_cfg);
    let mut sensors = json!({"lidar": encode_points(&lidar)});
    // A model whose BEV has the past-sweep channel also takes the earlier sweep.
    if let Some(age) = model.as_ref().and_then(|m| m.manifest.config.bev.past_sweep) {
        let past = tisa_scenes::lidar::render_past_obstacles(&scene, &lidar_cfg, age);
        sensors["past_lidar"] = encode_points(&past);
    }
    write("plan_sensors.json", &json!({"sensors": sensors, "ego": ego}))?;
    if let Some(model) = &model {
        let cfg = tisa_server::inputs::scene::example_config(model);
        let bev = tisa_scenes::example::lidar_bev(&scene, &cfg);
        write(
            "plan_features.json",
            &json!({"features": {"lidar_bev": {"shape": [bev.channels, bev.size, bev.size], "data": encode_f32(&bev.data)}}, "ego": ego}),
        )?;
    }
    Ok(())
}
