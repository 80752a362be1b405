//! The app served from a tokio runtime of its own, for callers that have none: the end-to-end
//! tests, the importer's evaluation of a served model. Started and stopped from blocking code;
//! dropping it shuts it down gracefully.

use super::app::App;
use super::serve::RunningServer;
use std::net::SocketAddr;
use std::sync::Arc;

pub struct LocalServer {
    /// The bound address (the ephemeral port where `addr`'s was 0).
    pub addr: SocketAddr,
    pub app: Arc<App>,
    server: Option<RunningServer>,
    rt: tokio::runtime::Runtime,
}

impl LocalServer {
    /// Binds `addr` and serves `app` from two worker threads.
    pub fn start(app: Arc<App>, addr: SocketAddr) -> std::io::Result<LocalServer> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()?;
        let server = rt.block_on(RunningServer::start(app.clone(), addr))?;
        Ok(LocalServer {
            addr: server.addr,
            app,
            server: Some(server),
            rt,
        })
    }

    /// Graceful shutdown: stops accepting and waits for the requests in flight.
    pub fn shutdown(mut self) -> std::io::Result<()> {
        self.stop()
    }

    fn stop(&mut self) -> std::io::Result<()> {
        match self.server.take() {
            Some(s) => self.rt.block_on(s.shutdown()),
            None => Ok(()),
        }
    }
}

impl Drop for LocalServer {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}
