//! A bounded load generator for a local server: N client threads for at most a given time and
//! request count, loopback only; latency percentiles, throughput, statuses and errors.

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tisa_server::http::client;

pub const MAX_CONCURRENCY: usize = 256;
pub const MAX_DURATION: Duration = Duration::from_secs(300);
pub const MAX_REQUESTS: usize = 1_000_000;

#[derive(Debug, Clone)]
pub struct LoadConfig {
    pub addr: SocketAddr,
    pub path: String,
    pub concurrency: usize,
    pub duration: Duration,
    pub max_requests: usize,
    /// Request bodies, sent in turn.
    pub bodies: Vec<Vec<u8>>,
}

#[derive(Debug, Clone, Default)]
pub struct LoadReport {
    /// Latencies of the 2xx answers.
    pub latencies: Vec<Duration>,
    pub statuses: BTreeMap<u16, usize>,
    /// Transport failures (connect, read, parse).
    pub errors: usize,
    pub elapsed: Duration,
    pub first_error: Option<String>,
}

impl LoadConfig {
    /// Refuses anything but loopback and clamps the bounds.
    pub fn checked(mut self) -> Result<LoadConfig, String> {
        if !self.addr.ip().is_loopback() {
            return Err(format!(
                "{} is not a loopback address: the load generator only targets 127.0.0.1 / ::1",
                self.addr
            ));
        }
        if self.bodies.is_empty() {
            return Err("no request body".into());
        }
        self.concurrency = self.concurrency.clamp(1, MAX_CONCURRENCY);
        self.duration = self.duration.min(MAX_DURATION);
        self.max_requests = self.max_requests.clamp(1, MAX_REQUESTS);
        Ok(self)
    }
}

pub fn percentile(sorted: &[Duration], p: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

impl LoadReport {
    pub fn ok(&self) -> usize {
        self.latencies.len()
    }

    pub fn failed(&self) -> usize {
        self.errors
            + self
                .statuses
                .iter()
                .filter(|(s, _)| !(200..300).contains(*s))
                .map(|(_, n)| n)
                .sum::<usize>()
    }

    pub fn throughput(&self) -> f64 {
        self.ok() as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }

    pub fn summary(&self) -> String {
        let mut l = self.latencies.clone();
        l.sort();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        format!(
            "requests {} ok {} failed {} in {:.2} s | throughput {:.1} plans/s | latency ms p50 {:.2} p95 {:.2} p99 {:.2} max {:.2} | statuses {:?} | transport errors {}{}",
            self.ok() + self.failed(),
            self.ok(),
            self.failed(),
            self.elapsed.as_secs_f64(),
            self.throughput(),
            ms(percentile(&l, 50.0)),
            ms(percentile(&l, 95.0)),
            ms(percentile(&l, 99.0)),
            ms(l.last().copied().unwrap_or_default()),
            self.statuses,
            self.errors,
            self.first_error.as_ref().map(|e| format!(" (first: {e})")).unwrap_or_default()
        )
    }
}

/// Batches served, and plan requests in them, from a server's `/metrics` text (cumulative since
/// its start; `None` for a server without the batch histogram).
pub fn batch_counts(metrics: &str) -> Option<(u64, u64)> {
    let value = |name: &str| {
        metrics
            .lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.trim().parse::<u64>().ok())
    };
    Some((value("tisa_batch_requests_count")?, value("tisa_batch_requests_sum")?))
}

/// The mean requests per batch between two `/metrics` readings.
pub fn mean_batch(before: &str, after: &str) -> Option<f64> {
    let (b0, r0) = batch_counts(before)?;
    let (b1, r1) = batch_counts(after)?;
    (b1 > b0).then(|| (r1 - r0) as f64 / (b1 - b0) as f64)
}

/// Runs the load and waits for every client thread.
pub fn run(cfg: &LoadConfig) -> LoadReport {
    let issued = Arc::new(AtomicUsize::new(0));
    let report = Arc::new(Mutex::new(LoadReport::default()));
    let start = Instant::now();
    let deadline = start + cfg.duration;
    let threads: Vec<_> = (0..cfg.concurrency)
        .map(|_| {
            let (issued, report, cfg) = (issued.clone(), report.clone(), cfg.clone());
            std::thread::spawn(move || loop {
                let n = issued.fetch_add(1, Ordering::SeqCst);
                if n >= cfg.max_requests || Instant::now() >= deadline {
                    break;
                }
                let body = &cfg.bodies[n % cfg.bodies.len()];
                let t = Instant::now();
                let r = client::request(
                    cfg.addr,
                    "POST",
                    &cfg.path,
                    Some("application/json"),
                    body,
                    Duration::from_secs(60),
                );
                let d = t.elapsed();
                let mut rep = report.lock().unwrap_or_else(|p| p.into_inner());
                match r {
                    Ok(resp) => {
                        *rep.statuses.entry(resp.status).or_insert(0) += 1;
                        if (200..300).contains(&resp.status) {
                            rep.latencies.push(d);
                        } else if rep.first_error.is_none() {
                            rep.first_error = Some(format!("{} {}", resp.status, resp.text()));
                        }
                    }
                    Err(e) => {
                        rep.errors += 1;
                        if rep.first_error.is_none() {
                            rep.first_error = Some(e);
                        }
                    }
                }
            })
        })
        .collect();
    for t in threads {
        let _ = t.join();
    }
    let mut rep = report.lock().unwrap_or_else(|p| p.into_inner()).clone();
    rep.elapsed = start.elapsed();
    rep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_bounds() {
        let v: Vec<Duration> = (1..=100).map(Duration::from_millis).collect();
        assert_eq!(percentile(&v, 50.0), Duration::from_millis(51));
        assert_eq!(percentile(&v, 99.0), Duration::from_millis(99));
        assert_eq!(percentile(&[], 50.0), Duration::ZERO);
        let cfg = LoadConfig {
            addr: "10.0.0.1:80".parse().unwrap(),
            path: "/v1/plan".into(),
            concurrency: 1,
            duration: Duration::from_secs(1),
            max_requests: 1,
            bodies: vec![b"{}".to_vec()],
        };
        assert!(cfg.clone().checked().unwrap_err().contains("loopback"));
        let local = LoadConfig {
            addr: "127.0.0.1:9".parse().unwrap(),
            concurrency: 10_000,
            duration: Duration::from_secs(9999),
            ..cfg
        };
        let c = local.checked().unwrap();
        assert_eq!((c.concurrency, c.duration), (MAX_CONCURRENCY, MAX_DURATION));
    }

    #[test]
    fn mean_batch_from_two_readings() {
        let m = |batches: u64, requests: u64| {
            format!("tisa_batch_requests_bucket{{le=\"1\"}} 3\ntisa_batch_requests_sum {requests}\ntisa_batch_requests_count {batches}\n")
        };
        assert_eq!(batch_counts(&m(4, 10)), Some((4, 10)));
        assert_eq!(mean_batch(&m(4, 10), &m(14, 70)), Some(6.0));
        assert_eq!(mean_batch(&m(4, 10), &m(4, 10)), None);
        assert_eq!(batch_counts("tisa_in_flight 0"), None);
    }

    #[test]
    fn a_closed_port_counts_as_transport_errors() {
        // Port 9 (discard) on loopback is closed here: every request fails to connect.
        let cfg = LoadConfig {
            addr: "127.0.0.1:9".parse().unwrap(),
            path: "/v1/plan".into(),
            concurrency: 2,
            duration: Duration::from_secs(5),
            max_requests: 4,
            bodies: vec![b"{}".to_vec()],
        }
        .checked()
        .unwrap();
        let r = run(&cfg);
        assert_eq!(r.errors, 4);
        assert_eq!(r.ok(), 0);
        assert!(r.summary().contains("transport errors 4"));
    }
}
