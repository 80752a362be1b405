//! Watching a long job (training, DPO, preference mining, evaluation): how far it is, and each
//! checkpoint a run writes. The library reports through [`Watch`] and draws nothing itself: the
//! `trainer` binary shows progress bars and redraws a run's PNG curves at each checkpoint, [`Lines`] prints a status line now and then (for logs and
//! library callers), and the default, [`Unwatched`], says nothing.

use std::fmt;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What a job counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// Optimiser steps (training, DPO).
    Steps,
    /// Scenes (preference mining, evaluation).
    Scenes,
}

/// Which kind of run wrote a checkpoint (its metrics file and curves differ).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunKind {
    Imitation,
    Dpo,
}

/// Someone watching a job. Every method has a default that does nothing, so a watcher
/// implements only what it shows. Jobs call `start`, then `progress` or
/// `advance` as they go, `checkpoint` after each checkpoint of a run, and `finish`.
pub trait Watch: Send + Sync {
    /// A job of `total` units starts, `done` of them already done (a resumed job).
    fn start(&self, _total: usize, _done: usize, _unit: Unit) {}
    /// `done` units are done; `status` says how it goes (loss, rate).
    fn progress(&self, _done: usize, _status: &str) {}
    /// `n` more units are done.
    fn advance(&self, _n: usize) {}
    /// The run in `run_dir` wrote a checkpoint; its metrics file is up to date.
    fn checkpoint(&self, _run_dir: &Path, _kind: RunKind) {}
    /// The job ended.
    fn finish(&self) {}
}

/// Nobody watches: nothing is shown.
#[derive(Debug, Clone, Copy, Default)]
pub struct Unwatched;

impl Watch for Unwatched {}

/// A shared watcher, as the jobs' options carry it (default: [`Unwatched`]).
#[derive(Clone)]
pub struct Watcher(pub Arc<dyn Watch>);

impl Watcher {
    pub fn new(watch: impl Watch + 'static) -> Self {
        Watcher(Arc::new(watch))
    }
}

impl Default for Watcher {
    fn default() -> Self {
        Watcher::new(Unwatched)
    }
}

impl fmt::Debug for Watcher {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Watcher")
    }
}

impl std::ops::Deref for Watcher {
    type Target = dyn Watch;
    fn deref(&self) -> &Self::Target {
        self.0.as_ref()
    }
}

/// Prints `done/total unit (percent) status` on stderr at most every `every`, and when the job
/// ends: progress for a log file or a library caller, without a terminal.
#[derive(Debug)]
pub struct Lines {
    every: Duration,
    job: Mutex<Option<LineJob>>,
}

#[derive(Debug)]
struct LineJob {
    total: usize,
    done: usize,
    unit: Unit,
    status: String,
    last_line: Instant,
}

impl Lines {
    pub fn every(every: Duration) -> Self {
        Lines {
            every,
            job: Mutex::new(None),
        }
    }

    /// The line of a job as it stands.
    fn line(job: &LineJob) -> String {
        let unit = match job.unit {
            Unit::Steps => "steps",
            Unit::Scenes => "scenes",
        };
        let percent = 100.0 * job.done as f64 / job.total.max(1) as f64;
        let mut line = format!("{}/{} {unit} ({percent:.0} %)", job.done, job.total);
        if !job.status.is_empty() {
            line.push(' ');
            line.push_str(&job.status);
        }
        line
    }

    /// Applies `update` to the job and prints its line if one is due (or `force`).
    fn update(&self, force: bool, update: impl FnOnce(&mut LineJob)) {
        let Ok(mut guard) = self.job.lock() else { return };
        let Some(job) = guard.as_mut() else { return };
        update(job);
        if force || job.last_line.elapsed() >= self.every {
            job.last_line = Instant::now();
            eprintln!("{}", Self::line(job));
        }
    }
}

impl Default for Lines {
    fn default() -> Self {
        Lines::every(Duration::from_secs(10))
    }
}

impl Watch for Lines {
    fn start(&self, total: usize, done: usize, unit: Unit) {
        if let Ok(mut guard) = self.job.lock() {
            *guard = Some(LineJob {
                total,
                done,
                unit,
                status: String::new(),
                last_line: Instant::now(),
            });
        }
    }

    fn progress(&self, done: usize, status: &str) {
        self.update(false, |job| {
            job.done = done;
            job.status = status.to_string();
        });
    }

    fn advance(&self, n: usize) {
        self.update(false, |job| job.done += n);
    }

    fn finish(&self) {
        self.update(true, |_| {});
        if let Ok(mut guard) = self.job.lock() {
            *guard = None;
        }
    }
}

/// A watcher that keeps what it was told, for tests of the jobs.
#[cfg(test)]
#[derive(Debug, Default)]
pub(crate) struct Recorded {
    /// Each job's (total, done at start, unit).
    pub(crate) starts: Mutex<Vec<(usize, usize, Unit)>>,
    pub(crate) checkpoints: Mutex<Vec<(std::path::PathBuf, RunKind)>>,
    pub(crate) finishes: Mutex<usize>,
}

#[cfg(test)]
impl Watch for Recorded {
    fn start(&self, total: usize, done: usize, unit: Unit) {
        self.starts.lock().expect("not poisoned").push((total, done, unit));
    }
    fn checkpoint(&self, run_dir: &Path, kind: RunKind) {
        self.checkpoints
            .lock()
            .expect("not poisoned")
            .push((run_dir.to_path_buf(), kind));
    }
    fn finish(&self) {
        *self.finishes.lock().expect("not poisoned") += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_says_how_far_the_job_is() {
        let lines = Lines::every(Duration::from_secs(3600));
        lines.start(200, 50, Unit::Steps);
        lines.progress(100, "loss 0.5");
        let guard = lines.job.lock().expect("not poisoned");
        let job = guard.as_ref().expect("a job under way");
        assert_eq!(Lines::line(job), "100/200 steps (50 %) loss 0.5");
        drop(guard);
        lines.advance(20);
        lines.finish();
        assert!(lines.job.lock().expect("not poisoned").is_none());
    }
}
