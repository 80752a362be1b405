//! The binary's watcher: an indicatif progress bar per job when stderr is a terminal, a status
//! line every 10 s when it is not (a log file), and a run's curves redrawn after each
//! checkpoint.

use super::curves::plot_run;
use super::dpo_curves::plot_dpo_run;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;
use std::sync::Mutex;
use tisa_trainer::watch::{Lines, RunKind, Unit, Watch};

/// Progress bars on stderr (status lines instead when `terminal` is false) and the curves of
/// each checkpoint.
pub struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    /// Without a terminal: the lines that stand in for the bar.
    lines: Option<Lines>,
}

impl Bars {
    pub fn new(terminal: bool) -> Self {
        Bars {
            bar: Mutex::new(None),
            lines: (!terminal).then(Lines::default),
        }
    }

    /// A warning line, above the bar where one is drawn.
    fn warn(&self, message: &str) {
        let line = format!("warning: {message}");
        match self.bar.lock().ok().and_then(|guard| guard.clone()) {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }

    fn with_bar(&self, f: impl FnOnce(&ProgressBar)) {
        if let Ok(guard) = self.bar.lock() {
            if let Some(bar) = guard.as_ref() {
                f(bar);
            }
        }
    }
}

/// The bar's layout for `unit` (indicatif's template syntax).
fn template(unit: Unit) -> &'static str {
    match unit {
        Unit::Steps => "{elapsed_precise} [{bar:30}] {pos}/{len} {msg} (eta {eta})",
        Unit::Scenes => "{elapsed_precise} [{bar:30}] {pos}/{len} scenes {msg} (eta {eta})",
    }
}

impl Watch for Bars {
    fn start(&self, total: usize, done: usize, unit: Unit) {
        if let Some(lines) = &self.lines {
            return lines.start(total, done, unit);
        }
        let bar = ProgressBar::new(total as u64);
        if let Ok(style) = ProgressStyle::with_template(template(unit)).map(|s| s.progress_chars("=> ")) {
            bar.set_style(style);
        }
        bar.set_position(done as u64);
        if let Ok(mut guard) = self.bar.lock() {
            *guard = Some(bar);
        }
    }

    fn progress(&self, done: usize, status: &str) {
        if let Some(lines) = &self.lines {
            return lines.progress(done, status);
        }
        self.with_bar(|bar| {
            bar.set_position(done as u64);
            bar.set_message(status.to_string());
        });
    }

    fn advance(&self, n: usize) {
        if let Some(lines) = &self.lines {
            return lines.advance(n);
        }
        self.with_bar(|bar| bar.inc(n as u64));
    }

    fn checkpoint(&self, run_dir: &Path, kind: RunKind) {
        // The curves are pictures for people; failing to draw them must not stop training.
        let drawn = match kind {
            RunKind::Imitation => plot_run(run_dir),
            RunKind::Dpo => plot_dpo_run(run_dir),
        };
        if let Err(e) = drawn {
            self.warn(&format!("curves not drawn: {e}"));
        }
    }

    fn finish(&self) {
        if let Some(lines) = &self.lines {
            return lines.finish();
        }
        if let Ok(mut guard) = self.bar.lock() {
            if let Some(bar) = guard.take() {
                bar.finish_and_clear();
            }
        }
    }
}
