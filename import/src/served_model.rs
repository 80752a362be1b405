//! A model served by `tisa-server` inside this process on an ephemeral loopback port, planned
//! with over HTTP by the blocking client of `tisa_server::http::client`: the whole request path
//! (JSON, validation, scene rendering, the runtime) exactly as a remote caller meets it.

use crate::error::{ImportError, Result};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tisa_runtime::{ModelFiles, RuntimeKind, RuntimeOptions};
use tisa_scenes::Scene;
use tisa_server::config::ServerConfig;
use tisa_server::http::local::LocalServer;
use tisa_server::http::response::PlanReply;
use tisa_server::http::App;

pub struct ServedModel {
    pub addr: SocketAddr,
    pub app: Arc<App>,
    _server: LocalServer,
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
        let runtime = tisa_runtime::load(&model.graphs(), &opts).map_err(|e| fail(kind.name(), &e))?;
        let app = App::new(model, runtime, config.clone());
        let server = LocalServer::start(app.clone(), config.addr).map_err(|e| fail("serving on 127.0.0.1", &e))?;
        Ok(ServedModel {
            addr: server.addr,
            app,
            _server: server,
        })
    }

    pub fn model_id(&self) -> String {
        self.app.model.model_id().to_string()
    }

    /// `POST /v1/plan`; a refusal is an error carrying the server's message.
    pub fn plan(&self, body: &Value) -> Result<PlanReply> {
        let resp = tisa_server::http::client::request(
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

/// The scene as a caller has it at t: everything but the futures.
pub fn scene_request(scene: &Scene, samples: usize, seed: u64) -> Value {
    let s = tisa_scenes::forecast::present_only(scene);
    if samples > 1 {
        serde_json::json!({"scene": s, "samples": samples, "temperature": 1.0, "seed": seed})
    } else {
        serde_json::json!({"scene": s})
    }
}
