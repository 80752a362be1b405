//! Dynamic batching: validated plan requests that arrive within a short window share one encoder
//! call and one step loop ([`plan_requests`](super::requests::plan_requests)).
//!
//! One collector task takes the requests in arrival order. A batch closes when the window of its
//! first request has passed or its rows are full; it then waits for a planning worker, takes in
//! whatever queued meanwhile (up to the rows), and runs on a blocking thread. Each request gets its
//! own answer back; one that has given up (timed out) is left out. The batcher only gathers: what
//! runs a batch, and the workers it waits for, are a [`BatchRunner`]'s.

use super::requests::{Planned, SceneRequest};
use crate::config::BatchConfig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, Weak};
use tokio::sync::{mpsc, oneshot, Semaphore};
use tokio::time::Instant;

/// One request waiting to be batched.
pub struct Job {
    pub request: SceneRequest,
    /// Set when the request has given up; polled before every step.
    pub cancel: Arc<AtomicBool>,
    pub arrived: Instant,
    pub reply: oneshot::Sender<Planned>,
}

impl Job {
    pub fn rows(&self) -> usize {
        self.request.rows()
    }

    fn gone(&self) -> bool {
        self.reply.is_closed() || self.cancel.load(Ordering::Relaxed)
    }
}

/// What runs the batches the collector closes.
pub trait BatchRunner: Send + Sync + 'static {
    /// The planning workers: a closed batch runs once it holds one of their permits.
    fn workers(&self) -> &Arc<Semaphore>;

    /// Plans one batch and answers each of its jobs (called on a blocking thread).
    fn run(&self, batch: Vec<Job>, closed: Instant);
}

/// The requests in arrival order, cut into batches.
pub struct Queue {
    rx: mpsc::UnboundedReceiver<Job>,
    /// A request that did not fit in the last batch: the first of the next.
    carry: Option<Job>,
    config: BatchConfig,
}

impl Queue {
    pub fn new(rx: mpsc::UnboundedReceiver<Job>, config: BatchConfig) -> Queue {
        Queue {
            rx,
            carry: None,
            config,
        }
    }

    /// The next batch: waits for a first request, then gathers until the window since its arrival
    /// has passed or the rows are full (requests already queued join even after the window).
    /// `None` once every sender is gone.
    pub async fn next_batch(&mut self) -> Option<Vec<Job>> {
        let first = loop {
            let job = match self.carry.take() {
                Some(j) => j,
                None => self.rx.recv().await?,
            };
            if !job.gone() {
                break job;
            }
        };
        let deadline = first.arrived + self.config.window;
        let mut batch = vec![first];
        while self.room(&batch) {
            // `timeout_at` polls the receiver before the clock, so queued requests still join.
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(job)) => self.add(&mut batch, job),
                Ok(None) | Err(_) => break,
            }
        }
        Some(batch)
    }

    /// Adds the requests that queued while the batch waited for a worker, without waiting more.
    pub fn top_up(&mut self, batch: &mut Vec<Job>) {
        while self.room(batch) {
            match self.rx.try_recv() {
                Ok(job) => self.add(batch, job),
                Err(_) => break,
            }
        }
    }

    fn room(&self, batch: &[Job]) -> bool {
        self.carry.is_none() && batch.iter().map(Job::rows).sum::<usize>() < self.config.max_rows
    }

    /// Takes `job` into `batch`, or keeps it for the next batch when its rows do not fit.
    fn add(&mut self, batch: &mut Vec<Job>, job: Job) {
        if job.gone() {
            return;
        }
        if batch.iter().map(Job::rows).sum::<usize>() + job.rows() > self.config.max_rows {
            self.carry = Some(job);
        } else {
            batch.push(job);
        }
    }
}

/// The entry to the collector, which is started on first use (on the tokio runtime of the request)
/// and again if that runtime has gone.
pub struct Batcher {
    config: BatchConfig,
    tx: Mutex<Option<mpsc::UnboundedSender<Job>>>,
}

impl Batcher {
    pub fn new(config: BatchConfig) -> Batcher {
        Batcher {
            config,
            tx: Mutex::new(None),
        }
    }

    pub fn config(&self) -> BatchConfig {
        self.config
    }

    /// Queues a validated request for `runner` (whose batcher this is); the answer comes on the
    /// job's reply channel. Must be called from within a tokio runtime. `Err` when the collector
    /// has stopped (the job is dropped, so its reply channel closes).
    pub fn submit<R: BatchRunner>(&self, runner: &Arc<R>, job: Job) -> Result<(), String> {
        let mut tx = self.tx.lock().unwrap_or_else(|p| p.into_inner());
        let sender = match tx.as_ref() {
            Some(s) if !s.is_closed() => s.clone(),
            _ => {
                let (s, rx) = mpsc::unbounded_channel();
                tokio::spawn(collect(Arc::downgrade(runner), Queue::new(rx, self.config)));
                *tx = Some(s.clone());
                s
            }
        };
        sender.send(job).map_err(|_| "the batcher has stopped".to_string())
    }
}

/// The collector: batches in turn, each run on a blocking thread once a worker is free. It holds
/// the runner weakly, so that it ends with it (whose batcher holds the sender).
async fn collect<R: BatchRunner>(runner: Weak<R>, mut queue: Queue) {
    while let Some(mut batch) = queue.next_batch().await {
        let Some(runner) = runner.upgrade() else { return };
        let closed = Instant::now();
        let Ok(permit) = runner.workers().clone().acquire_owned().await else {
            return;
        };
        queue.top_up(&mut batch);
        batch.retain(|j| !j.gone());
        if batch.is_empty() {
            continue;
        }
        tokio::task::spawn_blocking(move || {
            let _permit = permit;
            runner.run(batch, closed);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;
    use tisa_core::sampling::Sampling;
    use tisa_runtime::{EncoderInput, MostLikely, PlanSpec, Tensor};

    fn job(samples: usize) -> (Job, oneshot::Receiver<Planned>) {
        let (reply, rx) = oneshot::channel();
        let request = SceneRequest {
            input: EncoderInput {
                lidar_bev: Tensor::zeros(vec![1, 1, 2, 2]),
                camera: None,
                status: Tensor::zeros(vec![1, 8]),
            },
            spec: PlanSpec {
                initial_speed: 0.0,
                samples,
                sampling: Sampling::Greedy,
                seed: samples as u64,
            },
            select: Arc::new(MostLikely),
        };
        let job = Job {
            request,
            cancel: Arc::new(AtomicBool::new(false)),
            arrived: Instant::now(),
            reply,
        };
        (job, rx)
    }

    fn queue(window_ms: u64, max_rows: usize) -> (mpsc::UnboundedSender<Job>, Queue) {
        let (tx, rx) = mpsc::unbounded_channel();
        let config = BatchConfig {
            window: Duration::from_millis(window_ms),
            max_rows,
        };
        (tx, Queue::new(rx, config))
    }

    fn seeds(batch: &[Job]) -> Vec<u64> {
        batch.iter().map(|j| j.request.spec.seed).collect()
    }

    // Real time: the lower bounds are exact, the upper ones leave room for a busy machine (a
    // batch that waited a whole 60 s window instead of closing would fail them).
    const LONG: u64 = 60_000;
    const SLACK: Duration = Duration::from_secs(20);

    #[tokio::test]
    async fn a_lone_request_waits_the_window_and_no_more() {
        let (tx, mut q) = queue(50, 16);
        let (j, _rx) = job(1);
        let arrived = j.arrived;
        tx.send(j).unwrap();
        let batch = q.next_batch().await.unwrap();
        assert_eq!(batch.len(), 1);
        let waited = arrived.elapsed();
        assert!(waited >= Duration::from_millis(50), "{waited:?}");
        assert!(waited < Duration::from_millis(50) + SLACK, "{waited:?}");
    }

    #[tokio::test]
    async fn the_window_counts_from_the_first_arrival() {
        let (tx, mut q) = queue(LONG, 16);
        let (mut j, _rx) = job(1);
        // Arrived a whole window ago (it waited for a worker): it goes at once, with company
        // that is already queued.
        j.arrived = Instant::now() - Duration::from_millis(LONG);
        tx.send(j).unwrap();
        let (k, _rk) = job(2);
        tx.send(k).unwrap();
        let t = Instant::now();
        assert_eq!(seeds(&q.next_batch().await.unwrap()), [1, 2]);
        assert!(t.elapsed() < SLACK);
    }

    #[tokio::test]
    async fn a_full_batch_closes_at_once_and_max_rows_hold() {
        let (tx, mut q) = queue(LONG, 8);
        let mut rxs = Vec::new();
        for samples in [3, 3, 1, 4, 2, 9] {
            let (j, rx) = job(samples);
            tx.send(j).unwrap();
            rxs.push(rx);
        }
        let t = Instant::now();
        // 3 + 3 + 1 = 7 rows; the 4 does not fit and starts the next batch.
        let a = q.next_batch().await.unwrap();
        assert_eq!(seeds(&a), [3, 3, 1]);
        assert!(t.elapsed() < SLACK, "closed by the 4 that does not fit");
        let b = q.next_batch().await.unwrap();
        assert_eq!(seeds(&b), [4, 2]);
        // Alone over the rows: its own batch.
        let c = q.next_batch().await.unwrap();
        assert_eq!(seeds(&c), [9]);
        drop(tx);
        assert!(q.next_batch().await.is_none());
    }

    #[tokio::test]
    async fn exactly_full_closes_without_waiting() {
        let (tx, mut q) = queue(LONG, 4);
        let mut rxs = Vec::new();
        for _ in 0..4 {
            let (j, rx) = job(1);
            tx.send(j).unwrap();
            rxs.push(rx);
        }
        let t = Instant::now();
        assert_eq!(q.next_batch().await.unwrap().len(), 4);
        assert!(t.elapsed() < SLACK);
    }

    #[tokio::test]
    async fn top_up_takes_what_queued_up_to_the_rows() {
        let (tx, mut q) = queue(0, 4);
        let (j, _r0) = job(1);
        tx.send(j).unwrap();
        let mut batch = q.next_batch().await.unwrap();
        assert_eq!(batch.len(), 1);
        let mut rxs = Vec::new();
        for samples in [2, 2] {
            let (j, rx) = job(samples);
            tx.send(j).unwrap();
            rxs.push(rx);
        }
        q.top_up(&mut batch);
        assert_eq!(seeds(&batch), [1, 2]);
        assert_eq!(seeds(&q.next_batch().await.unwrap()), [2]);
    }

    #[tokio::test]
    async fn requests_that_gave_up_are_left_out() {
        let (tx, mut q) = queue(1, 16);
        let (a, ra) = job(1);
        let (b, _rb) = job(2);
        let (c, _rc) = job(3);
        c.cancel.store(true, Ordering::Relaxed);
        let (d, _rd) = job(4);
        drop(ra);
        for j in [a, b, c, d] {
            tx.send(j).unwrap();
        }
        assert_eq!(seeds(&q.next_batch().await.unwrap()), [2, 4]);
    }
}
