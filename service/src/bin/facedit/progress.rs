//! What the operator sees: a progress bar with throughput and ETA while the batch runs (only on a
//! terminal), one log line per take otherwise (farm pods log to files), and the summary at the end.

use std::fmt::Write as _;
use std::io::IsTerminal;
use std::time::Duration;

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

use crate::runner::Stop;
use crate::tree::{Failure, Job};

const TEMPLATE: &str = "{spinner} {elapsed_precise} [{wide_bar}] {binary_bytes}/{binary_total_bytes} \
                        {binary_bytes_per_sec} ETA {eta} {msg}";

/// Live progress over the jobs that actually run (skipped ones are not counted in).
pub struct Progress {
    bar: ProgressBar,
    total: usize,
}

impl Progress {
    /// A bar over `jobs` (measured in input bytes, so the ETA follows take lengths); drawn on
    /// stderr when it is a terminal and `enabled`, hidden otherwise.
    pub fn new(jobs: &[Job], enabled: bool) -> Self {
        let bytes = jobs.iter().map(|j| j.bytes).sum();
        let target = if enabled && std::io::stderr().is_terminal() {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        let bar = ProgressBar::with_draw_target(Some(bytes), target);
        if let Ok(style) = ProgressStyle::with_template(TEMPLATE) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.enable_steady_tick(Duration::from_millis(200));
        let progress = Self { bar, total: jobs.len() };
        progress.set_counts(0, 0);
        progress
    }

    /// Whether the bar is drawn (then per-take lines would garble it).
    pub fn visible(&self) -> bool {
        !self.bar.is_hidden()
    }

    /// Records one finished job (`finished` so far, `failed` of them).
    pub fn advance(&self, job: &Job, finished: usize, failed: usize) {
        self.bar.inc(job.bytes);
        self.set_counts(finished, failed);
    }

    /// Prints a line above the bar (or to stderr when hidden) — for per-take failures.
    pub fn note(&self, line: &str) {
        if self.visible() {
            self.bar.println(line);
        }
    }

    /// Removes the bar before the summary is printed.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }

    fn set_counts(&self, finished: usize, failed: usize) {
        let failed = if failed > 0 { format!(", {failed} failed") } else { String::new() };
        self.bar.set_message(format!("{finished}/{} takes{failed}", self.total));
    }
}

/// The end-of-run report.
#[derive(Debug, Default)]
pub struct Summary {
    /// The subcommand.
    pub op: &'static str,
    /// Takes in this shard (written + up to date + failed).
    pub takes: usize,
    /// Outputs written.
    pub written: usize,
    /// Outputs already complete and made this way from their input as it is (not redone).
    pub up_to_date: usize,
    /// Takes (or directories) that failed, with the reason.
    pub failures: Vec<Failure>,
    /// Frames processed, where the backend reports them.
    pub frames: u64,
    /// Input bytes processed.
    pub bytes: u64,
    /// Wall time of the processing phase.
    pub elapsed: Duration,
    /// What the walk for takes passed over, when anything (one line of the report).
    pub skipped: Option<String>,
    /// Takes never started because the batch stopped early.
    pub not_started: usize,
    /// Why the batch stopped early, if it did.
    pub stop: Option<Stop>,
}

impl Summary {
    /// Human-readable report: one counts line, one throughput line, then each failed file.
    pub fn render(&self) -> String {
        let mut out = format!(
            "facedit {}: {} takes: {} written, {} up to date, {} failed",
            self.op,
            self.takes,
            self.written,
            self.up_to_date,
            self.failures.len()
        );
        if self.stop.is_some() {
            let _ = write!(out, ", {} not started", self.not_started);
        }
        out.push('\n');
        if let Some(stop) = &self.stop {
            let _ = writeln!(out, "  {}", stop.describe());
        }
        let secs = self.elapsed.as_secs_f64().max(1e-9);
        let _ = write!(out, "  {:.2} s, {:.2} takes/s, {:.2} MiB/s", secs, self.written as f64 / secs,
            self.bytes as f64 / secs / (1024.0 * 1024.0));
        if self.frames > 0 {
            let _ = write!(out, ", {} frames ({:.0} frames/s)", self.frames, self.frames as f64 / secs);
        }
        out.push('\n');
        if let Some(skipped) = &self.skipped {
            let _ = writeln!(out, "  {skipped}");
        }
        for failure in &self.failures {
            let _ = writeln!(out, "  FAILED {}: {}", failure.path.display(), failure.reason);
        }
        out
    }

    /// The process exit status: the stop's when the batch stopped early (see
    /// [`Stop::exit_code`]), else 0 when nothing failed, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match &self.stop {
            Some(stop) => stop.exit_code(),
            None => u8::from(!self.failures.is_empty()),
        }
    }

    /// The counts as one structured `summary` event: at `info` for JSON logs (`json`, for log
    /// collectors), at `debug` otherwise, where the rendered summary already tells them.
    pub fn log(&self, json: bool) {
        let stop = self.stop.as_ref().map(Stop::describe);
        macro_rules! summary {
            ($level:expr) => {
                tracing::event!(
                    $level,
                    op = self.op, takes = self.takes, written = self.written, up_to_date = self.up_to_date,
                    failed = self.failures.len(), not_started = self.not_started, frames = self.frames,
                    elapsed_s = self.elapsed.as_secs_f64(), stop = stop.as_deref(), exit_code = self.exit_code(),
                    "summary"
                )
            };
        }
        if json {
            summary!(tracing::Level::INFO);
        } else {
            summary!(tracing::Level::DEBUG);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_names_each_failure_and_sets_exit_code() {
        let mut summary = Summary { op: "clean", takes: 3, written: 1, up_to_date: 1, ..Default::default() };
        summary.elapsed = Duration::from_secs(2);
        summary.frames = 600;
        assert_eq!(summary.exit_code(), 0);
        summary.failures.push(Failure { path: "lib/bad.csv".into(), reason: "invalid input: x".into() });
        let text = summary.render();
        assert!(text.starts_with("facedit clean: 3 takes: 1 written, 1 up to date, 1 failed"), "{text}");
        assert!(text.contains("300 frames/s"), "{text}");
        assert!(text.contains("FAILED lib/bad.csv: invalid input: x"), "{text}");
        assert!(!text.contains("skipped"), "{text}");
        summary.skipped = Some("skipped: 2 hidden".into());
        assert!(summary.render().contains("\n  skipped: 2 hidden\n"), "{}", summary.render());
        assert_eq!(summary.exit_code(), 1);
    }
}
