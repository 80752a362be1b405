//! Dynamic batching end to end, over HTTP on loopback with the shipped model: batched answers are
//! the unbatched ones bit for bit, a bad request in a burst fails alone, a lone request waits no
//! more than the window, and no batch holds more rows than `max_rows`.

use serde_json::{json, Value};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::{Arc, Barrier};
use std::time::Duration;
use tisa_runtime::{ModelFiles, RuntimeKind, RuntimeOptions};
use tisa_server::config::{BatchConfig, ServerConfig};
use tisa_server::http::client::{self, HttpResponse};
use tisa_server::http::json_fields::encode_f32;
use tisa_server::http::local::LocalServer;
use tisa_server::http::response::PlanReply;
use tisa_server::http::App;

struct Server {
    addr: SocketAddr,
    _server: LocalServer,
}

impl Server {
    /// `None` when the runtime cannot be loaded here (ORT without its library).
    fn start(kind: RuntimeKind, batching: BatchConfig) -> Option<Server> {
        let model = ModelFiles::load(&model_dir()).expect("the shipped model");
        let config = ServerConfig {
            addr: SocketAddr::from(([127, 0, 0, 1], 0)),
            workers: 2,
            batching,
            ..ServerConfig::default()
        };
        let options = RuntimeOptions {
            kind,
            prepared: config.workers,
            ..Default::default()
        };
        let rt_model = match tisa_runtime::load(&model.graphs(), &options) {
            Ok(r) => r,
            Err(e) if kind == RuntimeKind::Ort => {
                eprintln!("skipping ort: {e}");
                return None;
            }
            Err(e) => panic!("{e}"),
        };
        let app = App::new(model, rt_model, config.clone());
        let server = LocalServer::start(app, config.addr).expect("serve on 127.0.0.1:0");
        Some(Server {
            addr: server.addr,
            _server: server,
        })
    }

    fn post(&self, body: &Value) -> HttpResponse {
        let body = body.to_string();
        client::request(
            self.addr,
            "POST",
            "/v1/plan",
            Some("application/json"),
            body.as_bytes(),
            Duration::from_secs(120),
        )
        .expect("POST /v1/plan")
    }

    /// Posts all `bodies` at once, one thread each; the responses in the same order.
    fn burst(&self, bodies: &[Value]) -> Vec<HttpResponse> {
        let barrier = Arc::new(Barrier::new(bodies.len()));
        std::thread::scope(|s| {
            let handles: Vec<_> = bodies
                .iter()
                .map(|b| {
                    let barrier = barrier.clone();
                    s.spawn(move || {
                        barrier.wait();
                        self.post(b)
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().expect("client thread")).collect()
        })
    }

    fn get(&self, path: &str) -> String {
        client::get(self.addr, path).expect("GET").text()
    }
}

fn model_dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/default")
}

fn on(window_ms: u64, max_rows: usize) -> BatchConfig {
    BatchConfig {
        window: Duration::from_millis(window_ms),
        max_rows,
    }
}

/// A features request of the shipped model's shapes; `k` varies the scene.
fn request(k: usize, extra: Value) -> Value {
    let model = ModelFiles::load(&model_dir()).expect("the shipped model");
    let shape = tisa_runtime::InputShapes::of(&model.manifest.config).lidar_bev;
    let n: usize = shape.iter().product();
    let bev: Vec<f32> = (0..n)
        .map(|i| if (i * 7 + k * 13).is_multiple_of(19) { 1.0 } else { 0.0 })
        .collect();
    let mut body = json!({
        "features": {"lidar_bev": {"shape": shape, "data": encode_f32(&bev)}},
        "ego": {"velocity": [4.0 + k as f64, 0.0], "acceleration": [0.0, 0.0], "command": "straight"},
    });
    if let (Some(b), Some(e)) = (body.as_object_mut(), extra.as_object()) {
        b.extend(e.clone());
    }
    body
}

fn reply(r: &HttpResponse) -> PlanReply {
    assert_eq!(r.status, 200, "{}", r.text());
    serde_json::from_slice(&r.body).unwrap_or_else(|e| panic!("{e}: {}", r.text()))
}

/// The answer without what depends on the serving: timings and batch.
fn answer(r: &PlanReply) -> Value {
    let mut v = serde_json::to_value(r).expect("reply");
    if let Some(o) = v.as_object_mut() {
        o.remove("timing_ms");
        o.remove("batch");
    }
    v
}

fn mix() -> Vec<Value> {
    vec![
        request(0, json!({})),
        request(1, json!({"samples": 3, "seed": 11})),
        request(2, json!({})),
        request(3, json!({"samples": 4, "temperature": 0.7, "top_k": 20, "seed": 5})),
        request(4, json!({"samples": 2, "temperature": 1.5, "seed": 5})),
    ]
}

#[test]
fn batched_answers_are_bit_identical_to_unbatched() {
    // ONNX Runtime batches exactly (see `invariance`); tract is not batch-invariant.
    let Some(alone) = Server::start(RuntimeKind::Ort, BatchConfig::OFF) else {
        return;
    };
    let Some(batched) = Server::start(RuntimeKind::Ort, on(300, 64)) else {
        return;
    };
    let bodies = mix();
    let together = batched.burst(&bodies);
    let mut largest = 0;
    for (body, r) in bodies.iter().zip(&together) {
        let b = reply(r);
        let a = reply(&alone.post(body));
        assert_eq!(answer(&b), answer(&a), "{body}");
        assert!(a.batch.is_none(), "no batch info with batching off");
        let share = b.batch.expect("batch info with batching on");
        largest = largest.max(share.requests);
    }
    assert!(largest >= 2, "a burst within 300 ms was never batched");
    let metrics = batched.get("/metrics");
    assert!(metrics.contains("tisa_batch_max_rows 64"), "{metrics}");
    assert!(metrics.contains("tisa_batch_window_seconds 0.3"), "{metrics}");
    assert!(alone.get("/metrics").contains("tisa_batch_max_rows 1"));
    let health: Value = serde_json::from_str(&batched.get("/healthz")).expect("json");
    assert_eq!(health["batching"], json!({"window_us": 300_000, "max_rows": 64}));
}

#[test]
fn a_bad_request_in_a_burst_fails_alone() {
    let server = Server::start(RuntimeKind::Tract, on(300, 64)).expect("tract");
    let mut bodies = mix();
    let mut bad = request(9, json!({}));
    bad["features"]["lidar_bev"]["shape"] = json!([2, 8, 8]);
    bodies.insert(2, bad);
    bodies.push(request(10, json!({"samples": 0})));
    let out = server.burst(&bodies);
    for (i, r) in out.iter().enumerate() {
        match i {
            2 | 6 => {
                assert_eq!(r.status, 422, "{}", r.text());
                let field = if i == 2 { "features.lidar_bev.shape" } else { "samples" };
                assert_eq!(r.json().expect("json")["error"]["field"], field);
            }
            _ => {
                let p = reply(r);
                assert_eq!(p.plan.poses.len(), 8);
            }
        }
    }
}

#[test]
fn a_lone_request_waits_the_window_and_no_more() {
    let server = Server::start(RuntimeKind::Tract, on(100, 64)).expect("tract");
    let p = reply(&server.post(&request(0, json!({}))));
    let b = p.batch.expect("batch info");
    assert_eq!((b.requests, b.rows), (1, 1));
    // Waited for company until the window closed; the upper bound leaves room for a busy machine.
    assert!(b.window_ms >= 99.0 && b.window_ms < 100.0 + 2000.0, "{}", b.window_ms);
}

#[test]
fn no_batch_holds_more_rows_than_max_rows() {
    let server = Server::start(RuntimeKind::Tract, on(300, 4)).expect("tract");
    let mut bodies: Vec<Value> = (0..6).map(|k| request(k, json!({"samples": 2, "seed": k}))).collect();
    bodies.push(request(6, json!({"samples": 6})));
    let out = server.burst(&bodies);
    for (i, r) in out.iter().enumerate() {
        let b = reply(r).batch.expect("batch info");
        if i == 6 {
            // More samples than a batch holds: planned alone.
            assert_eq!((b.requests, b.rows), (1, 6));
        } else {
            assert!(b.rows <= 4 && b.requests <= 2, "{b:?}");
        }
    }
    let metrics = server.get("/metrics");
    assert!(metrics.contains("tisa_batch_rows_count"), "{metrics}");
}
