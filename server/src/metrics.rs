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
    /// Scoring the candidates against the scene (`"select": "score"` only).
    Scoring,
    /// The whole plan request, from body to reply.
    Request,
}

impl Stage {
    pub const ALL: [Stage; 9] = [
        Stage::Decode,
        Stage::Features,
        Stage::Queue,
        Stage::Window,
        Stage::Encoder,
        Stage::Step,
        Stage::Sampling,
        Stage::Scoring,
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
            Stage::Scoring => "scoring",
            Stage::Request => "request",
        }
    }
}

/// Bucket upper bounds, seconds: 50 µs … 10 s.
const BUCKETS: [f64; 18] = [
    5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
];

/// Bucket upper bounds of the batch sizes (requests, or decoder rows).
const SIZE_BUCKETS: [f64; 10] = [1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0, 128.0, 256.0, 512.0];

/// A Prometheus histogram: a count per bucket upper bound, the count and the sum. The sum is
/// kept in whole units of `1 / sum_scale` (nanoseconds for seconds, 1 for sizes) so that it can
/// be an atomic integer.
struct Histogram {
    bounds: &'static [f64],
    counts: Vec<AtomicU64>,
    count: AtomicU64,
    sum: AtomicU64,
    sum_scale: f64,
}

impl Histogram {
    fn new(bounds: &'static [f64], sum_scale: f64) -> Self {
        Histogram {
            bounds,
            counts: bounds.iter().map(|_| AtomicU64::new(0)).collect(),
            count: AtomicU64::new(0),
            sum: AtomicU64::new(0),
            sum_scale,
        }
    }

    fn observe(&self, value: f64) {
        let v = if value.is_finite() { value.max(0.0) } else { 0.0 };
        if let Some(i) = self.bounds.iter().position(|&b| v <= b) {
            self.counts[i].fetch_add(1, Ordering::Relaxed);
        }
        self.count.fetch_add(1, Ordering::Relaxed);
        self.sum.fetch_add((v * self.sum_scale) as u64, Ordering::Relaxed);
    }

    /// The `_bucket`, `_sum` and `_count` lines of `name`, with `labels` (`key="value",…`, or
    /// empty) on each.
    fn render(&self, out: &mut String, name: &str, labels: &str) {
        let sep = if labels.is_empty() { "" } else { "," };
        let mut cumulative = 0;
        for (b, c) in self.bounds.iter().zip(&self.counts) {
            cumulative += c.load(Ordering::Relaxed);
            let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"{b}\"}} {cumulative}");
        }
        let count = self.count.load(Ordering::Relaxed);
        let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {count}");
        let braced = if labels.is_empty() {
            String::new()
        } else {
            format!("{{{labels}}}")
        };
        let sum = self.sum.load(Ordering::Relaxed) as f64 / self.sum_scale;
        let _ = writeln!(out, "{name}_sum{braced} {sum}");
        let _ = writeln!(out, "{name}_count{braced} {count}");
    }
}

/// The batching settings, as `/metrics` shows them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchingInfo {
    pub window_seconds: f64,
    /// 1: batching is off.
    pub max_rows: usize,
}

pub struct Metrics {
    requests: Mutex<BTreeMap<(String, u16), u64>>,
    in_flight: AtomicI64,
    stages: Vec<Histogram>,
    batch_requests: Histogram,
    batch_rows: Histogram,
    batching: BatchingInfo,
    model_id: String,
    runtime: String,
}

impl Metrics {
    pub fn new(model_id: &str, runtime: &str) -> Metrics {
        Metrics {
            requests: Mutex::new(BTreeMap::new()),
            in_flight: AtomicI64::new(0),
            stages: Stage::ALL.iter().map(|_| Histogram::new(&BUCKETS, 1e9)).collect(),
            batch_requests: Histogram::new(&SIZE_BUCKETS, 1.0),
            batch_rows: Histogram::new(&SIZE_BUCKETS, 1.0),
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
        self.batch_requests.observe(requests as f64);
        self.batch_rows.observe(rows as f64);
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
            h.render(&mut out, "tisa_stage_seconds", &format!("stage=\"{}\"", stage.name()));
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
        let sizes = [
            (
                &self.batch_requests,
                "tisa_batch_requests",
                "Plan requests served by one encoder call and step loop.",
            ),
            (
                &self.batch_rows,
                "tisa_batch_rows",
                "Decoder rows of one step loop (samples of all its requests).",
            ),
        ];
        for (h, name, help) in sizes {
            let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
            h.render(&mut out, name, "");
        }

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
