//! Prometheus metrics: requests by route and status, in-flight requests, latency histograms per
//! stage. Rendered as the Prometheus text format (0.0.4) by `GET /metrics`.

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
    Encoder,
    /// One decoder step (observed T times per plan).
    Step,
    /// Choosing actions and kinematics.
    Sampling,
    /// The whole plan request, from body to reply.
    Request,
}

impl Stage {
    pub const ALL: [Stage; 7] = [
        Stage::Decode,
        Stage::Features,
        Stage::Queue,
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

struct Histogram {
    counts: [AtomicU64; BUCKETS.len()],
    count: AtomicU64,
    sum_ns: AtomicU64,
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
    model_id: String,
    runtime: String,
}

impl Metrics {
    pub fn new(model_id: &str, runtime: &str) -> Metrics {
        Metrics {
            requests: Mutex::new(BTreeMap::new()),
            in_flight: AtomicI64::new(0),
            stages: Stage::ALL.iter().map(|_| Histogram::new()).collect(),
            model_id: model_id.to_string(),
            runtime: runtime.to_string(),
        }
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
    }
}
