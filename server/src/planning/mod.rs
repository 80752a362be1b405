//! Planning on the server: the runtime and its plan loop behind a pool of workers, each request
//! planned alone or, with batching on, with the requests that arrive beside it (`batcher`).

pub mod batcher;
pub mod invariance;
pub mod requests;

use crate::config::BatchConfig;
use crate::metrics::{Metrics, Stage};
use batcher::{BatchRunner, Batcher, Job};
use requests::{plan_requests, BatchItem, Planned, SceneRequest};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use tisa_runtime::{PlanError, PlanOutput, Planner, Runtime};
use tokio::sync::Semaphore;

/// The runtime, its plan loop and the workers that run it, shared by every request.
pub struct Planning {
    pub runtime: Box<dyn Runtime>,
    pub planner: Planner,
    /// One permit per plan computed at once (a batch takes one).
    workers: Arc<Semaphore>,
    metrics: Arc<Metrics>,
    /// `None` when batching is off.
    batcher: Option<Batcher>,
}

/// Why a request could not be planned at all (its plan's own failures are in [`Planned`]).
#[derive(Debug, thiserror::Error)]
pub enum PlanningError {
    #[error("the worker pool is closed")]
    WorkersClosed,
    #[error("the planning task failed: {0}")]
    Task(String),
    #[error("{0}")]
    Batcher(String),
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

impl Planning {
    pub fn new(
        runtime: Box<dyn Runtime>,
        planner: Planner,
        workers: usize,
        batching: BatchConfig,
        metrics: Arc<Metrics>,
    ) -> Arc<Planning> {
        Arc::new(Planning {
            runtime,
            planner,
            workers: Arc::new(Semaphore::new(workers.max(1))),
            metrics,
            batcher: batching.enabled().then(|| Batcher::new(batching)),
        })
    }

    /// The batching in force, `None` when off.
    pub fn batching(&self) -> Option<BatchConfig> {
        self.batcher.as_ref().map(Batcher::config)
    }

    /// Plans `request` alone on a worker, or hands it to the batcher. `cancel` is set when the
    /// caller gives up; the plan then stops before its next step.
    pub async fn plan(
        self: &Arc<Self>,
        request: SceneRequest,
        cancel: Arc<AtomicBool>,
    ) -> Result<Planned, PlanningError> {
        match &self.batcher {
            Some(batcher) => {
                let (reply, answer) = tokio::sync::oneshot::channel();
                let job = Job {
                    request,
                    cancel,
                    arrived: tokio::time::Instant::now(),
                    reply,
                };
                batcher.submit(self, job).map_err(PlanningError::Batcher)?;
                let planned = answer
                    .await
                    .map_err(|_| PlanningError::Task("the batch was dropped".into()))?;
                self.metrics.observe(Stage::Window, planned.window_ms / 1e3);
                Ok(planned)
            }
            None => self.alone(request, cancel).await,
        }
    }

    async fn alone(self: &Arc<Self>, request: SceneRequest, cancel: Arc<AtomicBool>) -> Result<Planned, PlanningError> {
        let queued = Instant::now();
        let permit = self
            .workers
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| PlanningError::WorkersClosed)?;
        let queue_ms = ms(queued);
        let p = self.clone();
        let result = tokio::task::spawn_blocking(move || {
            let _permit = permit;
            let cancelled = || cancel.load(Ordering::Relaxed);
            let item = BatchItem {
                request: &request,
                cancelled: &cancelled,
            };
            plan_requests(&p.planner, &*p.runtime, &[item]).pop()
        })
        .await
        .map_err(|e| PlanningError::Task(e.to_string()))?
        .unwrap_or_else(|| Err(PlanError::BadOutput("no plan".into())));
        if let Ok(out) = &result {
            self.metrics.observe_batch(1, out.batch.rows);
            self.observe_calls(out);
        }
        Ok(Planned {
            result,
            window_ms: 0.0,
            queue_ms,
        })
    }

    /// The encoder call and the steps of one plan (a batch's, observed once).
    fn observe_calls(&self, out: &PlanOutput) {
        self.metrics.observe(Stage::Encoder, out.timing.encoder_ms / 1e3);
        for s in &out.timing.steps_ms {
            self.metrics.observe(Stage::Step, s / 1e3);
        }
    }
}

impl BatchRunner for Planning {
    fn workers(&self) -> &Arc<Semaphore> {
        &self.workers
    }

    /// Plans one batch and answers each of its requests.
    fn run(&self, batch: Vec<Job>, closed: tokio::time::Instant) {
        let started = tokio::time::Instant::now();
        let cancels: Vec<_> = batch
            .iter()
            .map(|j| {
                let c = j.cancel.clone();
                move || c.load(Ordering::Relaxed)
            })
            .collect();
        let items: Vec<BatchItem<'_>> = batch
            .iter()
            .zip(&cancels)
            .map(|(j, c)| BatchItem {
                request: &j.request,
                cancelled: c,
            })
            .collect();
        let results = plan_requests(&self.planner, &*self.runtime, &items);
        drop(items);
        self.metrics
            .observe_batch(batch.len(), batch.iter().map(Job::rows).sum());
        if let Some(out) = results.iter().find_map(|r| r.as_ref().ok()) {
            self.observe_calls(out);
        }
        for (job, result) in batch.into_iter().zip(results) {
            // A job that joined at the top-up arrived after the batch closed: no window, only queue.
            let joined = job.arrived.max(closed);
            let answer = Planned {
                result,
                window_ms: ms_between(job.arrived, joined),
                queue_ms: ms_between(joined, started),
            };
            // The request may have given up meanwhile; then nobody is waiting for the answer.
            let _ = job.reply.send(answer);
        }
    }
}

fn ms_between(from: tokio::time::Instant, to: tokio::time::Instant) -> f64 {
    to.saturating_duration_since(from).as_secs_f64() * 1e3
}
