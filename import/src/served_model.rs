//! A model served by `tisa-server` inside this process on an ephemeral loopback port, planned
//! with over HTTP by the blocking client of `tisa_server::client`: the whole request path
//! (JSON, validation, scene rendering, the runtime) exactly as a remote caller meets it.

use crate::error::{ImportError, Result};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tisa_core::kinematics::EgoState;
use tisa_core::{Pose2, Trajectory};
use tisa_scenes::Scene;
use tisa_server::app::App;
use tisa_server::config::ServerConfig;
use tisa_server::model::ModelFiles;
use tisa_server::response::{PlanReply, TrajectoryReply};
use tisa_server::runtime::{self, RuntimeKind, RuntimeOptions};
use tisa_server::serve::RunningServer;

pub struct ServedModel {
    pub addr: SocketAddr,
    pub app: Arc<App>,
    server: Option<RunningServer>,
    rt: tokio::runtime::Runtime,
}

impl ServedModel {
    /// Loads `model_dir` into `kind` and starts serving it on 127.0.0.1.
    pub fn start(model_dir: &Path, kind: RuntimeKind) -> Result<ServedModel> {
        let fail =
            |what: &str, e: &dyn std::fmt::Display| ImportError::Server(format!("{what} {}: {e}", model_dir.display()));
        let model = ModelFiles::load(model_dir).map_err(|e| fail("loading", &e))?;
        let config = ServerConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            workers: 1,
            ..ServerConfig::default()
        };
        let opts = RuntimeOptions {
            kind,
            prepared: config.workers,
            ..Default::default()
        };
        let runtime = runtime::load(&model, &opts).map_err(|e| fail(kind.name(), &e))?;
        let app = App::new(model, runtime, config.clone());
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(|e| fail("tokio runtime for", &e))?;
        let server = rt
            .block_on(RunningServer::start(app.clone(), config.addr))
            .map_err(|e| fail("binding 127.0.0.1 for", &e))?;
        Ok(ServedModel {
            addr: server.addr,
            app,
            server: Some(server),
            rt,
        })
    }

    pub fn model_id(&self) -> String {
        self.app.model.model_id().to_string()
    }

    /// `POST /v1/plan`; a refusal is an error carrying the server's message.
    pub fn plan(&self, body: &Value) -> Result<PlanReply> {
        let resp = tisa_server::client::request(
            self.addr,
            "POST",
            "/v1/plan",
            Some("application/json"),
            body.to_string().as_bytes(),
            Duration::from_secs(120),
        )
        .map_err(ImportError::Server)?;
        if resp.status != 200 {
            return Err(ImportError::Server(format!("HTTP {}: {}", resp.status, resp.text())));
        }
        serde_json::from_slice(&resp.body).map_err(|e| ImportError::Server(format!("not a plan reply: {e}")))
    }
}

impl Drop for ServedModel {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            let _ = self.rt.block_on(s.shutdown());
        }
    }
}

/// The scene as a caller has it at t: everything but the futures.
pub fn scene_request(scene: &Scene, samples: usize, seed: u64) -> Value {
    let mut s = scene.clone();
    s.ego.future.clear();
    s.agents.iter_mut().for_each(|a| a.future.clear());
    if samples > 1 {
        serde_json::json!({"scene": s, "samples": samples, "temperature": 1.0, "seed": seed})
    } else {
        serde_json::json!({"scene": s})
    }
}

/// A reply's trajectory as the scorer reads it: the state at t, then the T poses at Δt.
pub fn trajectory(reply: &TrajectoryReply, dt: f64, speed_at_t: f64) -> Trajectory {
    let mut plan = Trajectory::from_states(&EgoState::initial(speed_at_t), &[], dt, Vec::new());
    for (k, (p, v)) in reply.poses.iter().zip(&reply.speeds).enumerate() {
        plan.timestamps.push((k + 1) as f64 * dt);
        plan.poses.push(Pose2::new(p[0], p[1], p[2]));
        plan.speeds.push(*v);
    }
    plan
}
