//! Prometheus metrics: requests by route and status, in-flight requests, latency histograms per
//! stage, and the sizes of the batches planned. Rendered as the Prometheus text format (0.0.4) by
//! `GET /metrics`.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};
use std::sync::Mutex;

/// The stages timed for every plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Parsing and validating the body.
    Decode,
    /// Building the encoder inputs (BEV, camera, scene rendering).
    Features,
    /// Waiting for a planning worker.
    Queue,
    /// Waiting for the batch to close (dynamic batching only).
    Window,
    /// One encoder call (once per batch when batching).
    Encoder,
    /// One decoder step (observed T times per plan, or per batch when batching).
    Step,
    /// Choosing actions and kinematics.
    Sampling,
    /// The whole plan request, from body to reply.
    Request,
}

impl Stage {
    pub const ALL: [Stage; 8] = [
        Stage::Decode,
        Stage::Features,
        Stage::Queue,
        Stage::Window,
        Stage::Encoder,
        Stage::Step,
        Stage::Sampling,
        Stage::Request,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Decode => "decode",
            Stage::Features => "features",
            Stage::Queue => "queue",
            Stage::Window => "window",
            Stage::Encoder => "encoder",
            Stage::Step => "step",
            Stage::Sampling => "sampling",
            Stage::Request => "request",
        }
    }
}

/// Bucket upper bounds, seconds: 50 µs … 10 s.
const BUCKETS: [f64; 18] = [
    5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

/// Bucket upper bounds of the batch sizes (requests, or decoder rows).
const SIZE_BUCKETS: [usize; 10] = [1, 2, 4, 8, 16, 32, 64, 128, 256, 512];

struct Histogram {
    counts: [AtomicU64; BUCKETS.len()],
    count: AtomicU64,
    sum_ns: AtomicU64,
}

/// A histogram of whole numbers (batch sizes).
struct SizeHistogram {
    counts: [AtomicU64; SIZE_BUCKETS.len()],
    count: AtomicU64,
    sum: AtomicU64,
}

impl SizeHistogram {
    fn new() -> Self {
        SizeHistogram {
            counts: std::array::from_fn(|_| AtomicU64::new(0)),
            count: AtomicU64::new(0),
            sum: AtomicU64::new(0),
        }
    }

    fn observe(&self, n: usize) {
        if let Some(i) = SIZE_BUCKETS.iter().position(|&b| n <= b) {
            self.counts[i].fetch_add(1, Ordering::Relaxed);
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum.fetch_add(n as u64, Ordering::Relaxed);
    }

    fn render(&self, out: &mut String, name: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        let mut cumulative = 0;
        for (b, c) in SIZE_BUCKETS.iter().zip(&self.counts) {
            cumulative += c.load(Ordering::Relaxed);
            let _ = writeln!(out, "{name}_bucket{{le=\"{b}\"}} {cumulative}");
        }
        let count = self.count.load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {count}");
        let _ = writeln!(out, "{name}_sum {}", self.sum.load(Ordering::Relaxed));
        let _ = writeln!(out, "{name}_count {count}");
    }
}

/// The batching settings, as `/metrics` shows them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchingInfo {
    pub window_seconds: f64,
    /// 1: batching is off.
    pub max_rows: usize,
}

impl Histogram {
    fn new() -> Self {
        Histogram {
            counts: std::array::from_fn(|_| AtomicU64::new(0)),
            count: AtomicU64::new(0),
            sum_ns: AtomicU64::new(0),
        }
    }

    fn observe(&self, seconds: f64) {
        let s = if seconds.is_finite() { seconds.max(0.0) } else { 0.0 };
        if let Some(i) = BUCKETS.iter().position(|&b| s <= b) {
            self.counts[i].fetch_add(1, Ordering::Relaxed);
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum_ns.fetch_add((s * 1e9) as u64, Ordering::Relaxed);
    }
}

pub struct Metrics {
    requests: Mutex<BTreeMap<(String, u16), u64>>,
    in_flight: AtomicI64,
    stages: Vec<Histogram>,
    batch_requests: SizeHistogram,
    batch_rows: SizeHistogram,
    batching: BatchingInfo,
    model_id: String,
    runtime: String,
}

impl Metrics {
    pub fn new(model_id: &str, runtime: &str) -> Metrics {
        Metrics {
            requests: Mutex::new(BTreeMap::new()),
            in_flight: AtomicI64::new(0),
            stages: Stage::ALL.iter().map(|_| Histogram::new()).collect(),
            batch_requests: SizeHistogram::new(),
            batch_rows: SizeHistogram::new(),
            batching: BatchingInfo {
                window_seconds: 0.0,
                max_rows: 1,
            },
            model_id: model_id.to_string(),
            runtime: runtime.to_string(),
        }
    }

    /// The batching settings to report.
    pub fn with_batching(mut self, batching: BatchingInfo) -> Metrics {
        self.batching = batching;
        self
    }

    /// One planning call: how many requests it served, how many decoder rows it ran.
    pub fn observe_batch(&self, requests: usize, rows: usize) {
        self.batch_requests.observe(requests);
        self.batch_rows.observe(rows);
    }

    pub fn count_request(&self, route: &str, status: u16) {
        let mut m = self.requests.lock().unwrap_or_else(|p| p.into_inner());
        *m.entry((route.to_string(), status)).or_insert(0) += 1;
    }

    pub fn requests(&self, route: &str, status: u16) -> u64 {
        let m = self.requests.lock().unwrap_or_else(|p| p.into_inner());
        m.get(&(route.to_string(), status)).copied().unwrap_or(0)
    }

    pub fn observe(&self, stage: Stage, seconds: f64) {
        if let Some(i) = Stage::ALL.iter().position(|&s| s == stage) {
            self.stages[i].observe(seconds);
        }
    }

    pub fn enter(&self) {
        self.in_flight.fetch_add(1, Ordering::SeqCst);
    }

    pub fn leave(&self) {
        self.in_flight.fetch_sub(1, Ordering::SeqCst);
    }

    pub fn in_flight(&self) -> i64 {
        self.in_flight.load(Ordering::SeqCst)
    }

    pub fn render(&self) -> String {
        let mut out = String::new();
        let esc = |s: &str| s.replace('\\', "\\\\").replace('"', "\\\"").replace('\n', "\\n");
        let _ = writeln!(
            out,
            "# HELP tisa_model_info The model being served.\n# TYPE tisa_model_info gauge"
        );
        let _ = writeln!(
            out,
            "tisa_model_info{{model_id=\"{}\",runtime=\"{}\"}} 1",
            esc(&self.model_id),
            esc(&self.runtime)
        );
        let _ = writeln!(
            out,
            "# HELP tisa_requests_total HTTP requests by route and status.\n# TYPE tisa_requests_total counter"
        );
        for ((route, status), n) in self.requests.lock().unwrap_or_else(|p| p.into_inner()).iter() {
            let _ = writeln!(
                out,
                "tisa_requests_total{{route=\"{}\",status=\"{status}\"}} {n}",
                esc(route)
            );
        }
        let _ = writeln!(
            out,
            "# HELP tisa_in_flight Requests being served now.\n# TYPE tisa_in_flight gauge"
        );
        let _ = writeln!(out, "tisa_in_flight {}", self.in_flight());
        let _ = writeln!(
            out,
            "# HELP tisa_stage_seconds Latency of each planning stage.\n# TYPE tisa_stage_seconds histogram"
        );
        for (stage, h) in Stage::ALL.iter().zip(&self.stages) {
            let name = stage.name();
            let mut cumulative = 0;
            for (b, c) in BUCKETS.iter().zip(&h.counts) {
                cumulative += c.load(Ordering::Relaxed);
                let _ = writeln!(
                    out,
                    "tisa_stage_seconds_bucket{{stage=\"{name}\",le=\"{b}\"}} {cumulative}"
                );
            }
            let count = h.count.load(Ordering::Relaxed);
            let _ = writeln!(out, "tisa_stage_seconds_bucket{{stage=\"{name}\",le=\"+Inf\"}} {count}");
            let _ = writeln!(
                out,
                "tisa_stage_seconds_sum{{stage=\"{name}\"}} {}",
                h.sum_ns.load(Ordering::Relaxed) as f64 / 1e9
            );
            let _ = writeln!(out, "tisa_stage_seconds_count{{stage=\"{name}\"}} {count}");
        }
        let _ = writeln!(
            out,
            "# HELP tisa_batch_window_seconds How long a plan request waits for others to batch with.\n# TYPE tisa_batch_window_seconds gauge\ntisa_batch_window_seconds {}",
            self.batching.window_seconds
        );
        let _ = writeln!(
            out,
            "# HELP tisa_batch_max_rows Decoder rows of a batch at most (1: batching off).\n# TYPE tisa_batch_max_rows gauge\ntisa_batch_max_rows {}",
            self.batching.max_rows
        );
        self.batch_requests.render(
            &mut out,
            "tisa_batch_requests",
            "Plan requests served by one encoder call and step loop.",
        );
        self.batch_rows.render(
            &mut out,
            "tisa_batch_rows",
            "Decoder rows of one step loop (samples of all its requests).",
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn renders_prometheus_text() {
        let m = Metrics::new("tiny-1", "tract");
        m.count_request("/v1/plan", 200);
        m.count_request("/v1/plan", 200);
        m.count_request("/v1/plan", 422);
        m.observe(Stage::Encoder, 0.003);
        m.observe(Stage::Encoder, 100.0);
        m.enter();
        let text = m.render();
        assert!(text.contains("tisa_requests_total{route=\"/v1/plan\",status=\"200\"} 2"));
        assert!(text.contains("tisa_requests_total{route=\"/v1/plan\",status=\"422\"} 1"));
        assert!(text.contains("tisa_in_flight 1"));
        assert!(text.contains("tisa_stage_seconds_bucket{stage=\"encoder\",le=\"0.0025\"} 0"));
        assert!(text.contains("tisa_stage_seconds_bucket{stage=\"encoder\",le=\"0.005\"} 1"));
        assert!(text.contains("tisa_stage_seconds_bucket{stage=\"encoder\",le=\"+Inf\"} 2"));
        assert!(text.contains("tisa_stage_seconds_count{stage=\"step\"} 0"));
        assert!(text.contains("tisa_model_info{model_id=\"tiny-1\",runtime=\"tract\"} 1"));
        assert_eq!(m.requests("/v1/plan", 200), 2);
        assert!(text.contains("tisa_batch_max_rows 1"));
        assert!(text.contains("tisa_batch_requests_count 0"));
    }

    #[test]
    fn batch_sizes_are_counted() {
        let m = Metrics::new("m", "ort").with_batching(BatchingInfo {
            window_seconds: 0.001,
            max_rows: 16,
        });
        m.observe_batch(1, 1);
        m.observe_batch(3, 10);
        m.observe(Stage::Window, 0.0005);
        let text = m.render();
        assert!(text.contains("tisa_batch_window_seconds 0.001"));
        assert!(text.contains("tisa_batch_max_rows 16"));
        assert!(text.contains("tisa_batch_requests_bucket{le=\"2\"} 1"));
        assert!(text.contains("tisa_batch_requests_bucket{le=\"4\"} 2"));
        assert!(text.contains("tisa_batch_requests_sum 4"));
        assert!(text.contains("tisa_batch_rows_bucket{le=\"8\"} 1"));
        assert!(text.contains("tisa_batch_rows_bucket{le=\"16\"} 2"));
        assert!(text.contains("tisa_stage_seconds_count{stage=\"window\"} 1"));
    }
}
