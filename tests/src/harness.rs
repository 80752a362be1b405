//! A server on an ephemeral 127.0.0.1 port, in its own tokio runtime (`tisa_server::http::local`),
//! driven by the blocking loopback client of `tisa_server::http::client` from the test thread.

use serde_json::Value;
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tisa_runtime::{ModelFiles, RuntimeKind, RuntimeOptions};
use tisa_server::config::ServerConfig;
use tisa_server::http::client::{self, HttpResponse};
use tisa_server::http::local::LocalServer;
use tisa_server::http::App;

pub struct TestServer {
    pub addr: SocketAddr,
    pub app: Arc<App>,
    server: LocalServer,
}

/// A config for tests: loopback, ephemeral port.
pub fn test_config() -> ServerConfig {
    ServerConfig {
        addr: SocketAddr::from(([127, 0, 0, 1], 0)),
        workers: 2,
        ..ServerConfig::default()
    }
}

impl TestServer {
    pub fn start(model_dir: &Path, kind: RuntimeKind, config: ServerConfig) -> TestServer {
        let model = ModelFiles::load(model_dir).unwrap_or_else(|e| panic!("model {}: {e}", model_dir.display()));
        let opts = RuntimeOptions {
            kind,
            prepared: config.workers,
            ..Default::default()
        };
        let rt_model =
            tisa_runtime::load(&model.graphs(), &opts).unwrap_or_else(|e| panic!("runtime {}: {e}", kind.name()));
        let app = App::new(model, rt_model, config.clone());
        let server = LocalServer::start(app.clone(), config.addr).expect("serve on 127.0.0.1:0");
        TestServer {
            addr: server.addr,
            app,
            server,
        }
    }

    pub fn post(&self, body: &Value) -> HttpResponse {
        self.post_raw("/v1/plan", Some("application/json"), body.to_string().as_bytes())
    }

    pub fn post_raw(&self, path: &str, content_type: Option<&str>, body: &[u8]) -> HttpResponse {
        client::request(self.addr, "POST", path, content_type, body, Duration::from_secs(120))
            .unwrap_or_else(|e| panic!("POST {path}: {e}"))
    }

    pub fn get(&self, path: &str) -> HttpResponse {
        client::get(self.addr, path).unwrap_or_else(|e| panic!("GET {path}: {e}"))
    }

    /// Graceful shutdown: stops accepting and waits for the requests in flight.
    pub fn shutdown(self) -> std::io::Result<()> {
        self.server.shutdown()
    }
}
