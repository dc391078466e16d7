//! The batch itself: set aside takes whose output is already complete, run the rest on `-j`
//! worker threads, write each output atomically, and gather the summary. One take failing (bad
//! input, server error, even a panic in the backend) never stops the others.
//!
//! What does stop the batch, as a [`Stop`], is what would fail every take left alike: a signal
//! (SIGINT / SIGTERM), the server refusing the API key, or the server unreachable for several
//! takes in a row. Then no new take is started; the takes in flight finish (so no temporary
//! file is left), and the summary counts the rest as not started.

use std::fs;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};
use std::thread;
use std::time::Instant;

use crate::atomic::write_atomic;
use crate::backend::{Backend, JobError, Operation};
use crate::progress::{Progress, Summary};
use crate::tree::{inspect, newer_than_input, output_record, record_of, record_path, Failure, Holder, Inspection, Job, PENDING};

/// How to run a batch.
pub struct Batch<'a> {
    /// What to do to each take.
    pub op: &'a Operation,
    /// Who does it.
    pub backend: &'a dyn Backend,
    /// Worker threads (`-j`), at least 1.
    pub workers: usize,
    /// Redo takes whose output is up to date, and overwrite files facedit did not write.
    pub force: bool,
    /// Record unrecorded outputs newer than their take as made by `recipe` (`--adopt`).
    pub adopt: bool,
    /// How outputs are made (command, options, script): recorded beside each output, and an
    /// output made another way is not up to date.
    pub recipe: &'a str,
    /// The model setup saw (`recipe` includes it).
    pub bundle_sha256: &'a str,
    /// Draw the progress bar (when stderr is a terminal).
    pub progress: bool,
    /// Stop after this many takes in a row fail because the server cannot be reached (0: never).
    pub outage_takes: usize,
    /// The signal received (0 while none): set by [`crate::signals`], read before each take.
    pub signal: &'a AtomicI32,
}

/// Why a batch stopped starting takes before it ran out of them.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// SIGINT or SIGTERM (its number).
    Signal(i32),
    /// The server refused the API key (401 / 403): no take would be accepted.
    KeyRefused(String),
    /// This many takes in a row found the service unreachable or overloaded (after their
    /// retries): it is down.
    ServiceDown(usize),
}

impl Stop {
    /// The exit status: 128 + the signal, as a shell reports it (130 SIGINT, 143 SIGTERM); 2,
    /// as for any setup error, for a refused key (a retry cannot fix it); [`SERVICE_DOWN`].
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Signal(sig) => u8::try_from(128 + sig).unwrap_or(u8::MAX),
            Self::KeyRefused(_) => 2,
            Self::ServiceDown(_) => SERVICE_DOWN,
        }
    }

    /// One line for the summary.
    pub fn describe(&self) -> String {
        match self {
            Self::Signal(sig) => format!("stopped by signal {sig}: the takes in flight were finished, no new one started"),
            Self::KeyRefused(why) => format!("stopped: the server refused the API key, so it would refuse every take ({why})"),
            Self::ServiceDown(n) => format!("stopped: {n} takes in a row found the server unreachable or overloaded (exit {SERVICE_DOWN}, re-run to resume)"),
        }
    }
}

/// Exit status of a batch stopped because the service could not be reached: a Job can tell it
/// from takes that failed on their own content (1).
pub const SERVICE_DOWN: u8 = 3;

/// The result of one take: frames processed (if known) or the error.
type Outcome = Result<Option<usize>, JobError>;

/// Runs `jobs`; `failures` are takes that already failed while planning (unreadable directories,
/// output collisions) and are reported with the rest.
pub fn run(batch: &Batch<'_>, jobs: Vec<Job>, failures: Vec<Failure>) -> Summary {
    let takes = jobs.len() + failures.len();
    // Each output is inspected once here (its record and metadata); a take run later only
    // checks that its output's size and time are still the ones inspected.
    let (pending, done): (Vec<(Job, Inspection)>, Vec<_>) = jobs
        .into_iter()
        .map(|job| {
            let seen = if batch.force { Inspection::SKIPPED } else { inspect(&job, batch.recipe) };
            (job, seen)
        })
        .partition(|(job, seen)| batch.force || !(seen.up_to_date || adopted(batch, job, seen)));
    let (pending, inspected): (Vec<Job>, Vec<Inspection>) = pending.into_iter().unzip();
    let progress = Progress::new(&pending, batch.progress);
    if !progress.visible() {
        for (job, _) in &done {
            tracing::info!(take = %job.rel.display(), "up to date");
        }
    }
    let started = Instant::now();
    let (outcomes, stop) = execute(batch, &pending, &inspected, &progress);
    progress.finish();
    let mut summary = Summary { op: batch.op.name(), takes, up_to_date: done.len(), failures, stop, ..Default::default() };
    summary.elapsed = started.elapsed();
    for (job, outcome) in pending.iter().zip(outcomes) {
        record(&mut summary, job, outcome);
    }
    summary
}

/// Counts one take's outcome (`None`: never started, the batch having stopped).
fn record(summary: &mut Summary, job: &Job, outcome: Option<Outcome>) {
    match outcome {
        None => summary.not_started += 1,
        Some(Ok(frames)) => {
            summary.written += 1;
            summary.bytes += job.bytes;
            summary.frames += frames.unwrap_or(0) as u64;
        }
        Some(Err(err)) => summary.failures.push(Failure { path: job.input.clone(), reason: err.to_string() }),
    }
}

/// Runs the jobs (each with its output as [`inspect`]ed) on the worker pool until they run out
/// or the batch stops; outcomes come back in `jobs` order (`None` for a take never started),
/// with why the batch stopped.
fn execute(batch: &Batch<'_>, jobs: &[Job], inspected: &[Inspection], progress: &Progress) -> (Vec<Option<Outcome>>, Option<Stop>) {
    let pool = Pool {
        next: AtomicUsize::new(0),
        finished: AtomicUsize::new(0),
        failed: AtomicUsize::new(0),
        unreachable: AtomicUsize::new(0),
        stop: OnceLock::new(),
        model_changed: AtomicBool::new(false),
    };
    let slots: Vec<Mutex<Option<Outcome>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
    let workers = batch.workers.clamp(1, jobs.len().max(1));
    thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| pool.work(batch, jobs, inspected, &slots, progress));
        }
    });
    let outcomes = slots.into_iter().map(|slot| slot.into_inner().unwrap_or_else(|poisoned| poisoned.into_inner())).collect();
    (outcomes, pool.stop.into_inner())
}

/// Shared state of the worker threads.
struct Pool {
    next: AtomicUsize,
    finished: AtomicUsize,
    failed: AtomicUsize,
    /// Takes in a row (the latest finished) that failed on the connection.
    unreachable: AtomicUsize,
    /// Why the batch stopped, once it has (the first reason wins).
    stop: OnceLock<Stop>,
    /// Whether a take was made by another model than setup's (warned once).
    model_changed: AtomicBool,
}

impl Pool {
    /// One worker: take the next job until none is left or the batch stops.
    fn work(&self, batch: &Batch<'_>, jobs: &[Job], inspected: &[Inspection], slots: &[Mutex<Option<Outcome>>], progress: &Progress) {
        while !self.stopping(batch) {
            let index = self.next.fetch_add(1, Ordering::Relaxed);
            let (Some(job), Some(seen)) = (jobs.get(index), inspected.get(index)) else { return };
            let started = Instant::now();
            let outcome = self.guarded(batch, job, seen);
            self.report(job, &outcome, started, progress);
            self.judge(batch, &outcome);
            *slots[index].lock().unwrap_or_else(|poisoned| poisoned.into_inner()) = Some(outcome);
        }
    }

    /// Whether to start no new take, and to retry no more: a stop was decided, or a signal
    /// came since.
    fn stopping(&self, batch: &Batch<'_>) -> bool {
        match batch.signal.load(Ordering::Relaxed) {
            0 => {}
            sig => self.halt(Stop::Signal(sig)),
        }
        self.stop.get().is_some()
    }

    /// Stops the batch, telling why once.
    fn halt(&self, stop: Stop) {
        if self.stop.set(stop.clone()).is_ok() {
            tracing::error!(reason = %stop.describe(), "batch stopping: no new takes");
        }
    }

    /// After a take: a refused key stops the batch at once; so do `outage_takes` takes in a row
    /// that could not reach the server, not counting the others that were in flight with the
    /// first (one blip fails every worker's take at once). A take the server answered (even
    /// with an error about its content) shows it is up.
    fn judge(&self, batch: &Batch<'_>, outcome: &Outcome) {
        let Err(err) = outcome else {
            self.unreachable.store(0, Ordering::Relaxed);
            return;
        };
        if let Some(why) = err.key_refused() {
            return self.halt(Stop::KeyRefused(why));
        }
        if !err.is_unreachable() {
            self.unreachable.store(0, Ordering::Relaxed);
            return;
        }
        let in_a_row = self.unreachable.fetch_add(1, Ordering::Relaxed) + 1;
        if batch.outage_takes > 0 && in_a_row >= batch.outage_takes + batch.workers - 1 {
            self.halt(Stop::ServiceDown(in_a_row));
        }
    }

    fn report(&self, job: &Job, outcome: &Outcome, started: Instant, progress: &Progress) {
        let failed = self.failed.load(Ordering::Relaxed) + usize::from(outcome.is_err());
        if outcome.is_err() {
            self.failed.fetch_add(1, Ordering::Relaxed);
        }
        let finished = self.finished.fetch_add(1, Ordering::Relaxed) + 1;
        progress.advance(job, finished, failed);
        let (take, ms) = (job.rel.display(), started.elapsed().as_millis() as u64);
        match outcome {
            Ok(frames) if !progress.visible() => tracing::info!(%take, frames = *frames, ms, "written"),
            Ok(_) => {}
            Err(err) => {
                progress.note(&format!("FAILED {}: {err}", job.input.display()));
                if !progress.visible() {
                    tracing::warn!(%take, error = %err, "failed");
                }
            }
        }
    }
}

impl Pool {
    /// [`Pool::process`], with a panic in the backend turned into this take's failure.
    fn guarded(&self, batch: &Batch<'_>, job: &Job, seen: &Inspection) -> Outcome {
        panic::catch_unwind(AssertUnwindSafe(|| self.process(batch, job, seen)))
            .unwrap_or_else(|_| Err(JobError::Pipeline("internal error (panic) on this take".into())))
    }

    /// Read, process, write atomically, recording the recipe. A file at the output path that
    /// facedit did not write (a take kept in the output folder), or an output changed since
    /// facedit wrote it, is left alone unless `--force`: as `seen` when the batch was planned,
    /// judged again if the output's size or time moved since (edited by hand mid-batch).
    fn process(&self, batch: &Batch<'_>, job: &Job, seen: &Inspection) -> Outcome {
        if !batch.force {
            match seen.holder_now(job) {
                Holder::Unrecorded if batch.adopt => return Err(JobError::NotAdopted(job.output.display().to_string())),
                Holder::Unrecorded => return Err(JobError::Unrecorded(job.output.display().to_string())),
                Holder::ChangedSince => return Err(JobError::ChangedSince(job.output.display().to_string())),
                Holder::Nothing | Holder::Facedit => {}
            }
        }
        let input = fs::read(&job.input)?;
        let produced = batch.backend.process(batch.op, job, &input, &|| self.stopping(batch))?;
        // The record first, marked pending: a batch killed before the output is in place leaves a
        // file its re-run knows as facedit's (and redoes), never one it takes for the user's.
        let record = record_path(&job.output);
        write_atomic(&record, format!("{PENDING}{}", batch.recipe).as_bytes()).map_err(|e| writing(&record, e))?;
        write_atomic(&job.output, &produced.bytes).map_err(|e| writing(&job.output, e))?;
        // Made by another model than setup's (a service updated mid-batch): recorded as such.
        let recipe = match &produced.bundle_sha256 {
            Some(model) if *model != batch.bundle_sha256 => {
                self.note_model_change(batch, job, model);
                batch.op.recipe(model)
            }
            _ => batch.recipe.to_owned(),
        };
        // Hashed from the bytes just written, not read back.
        let made = record_of(job, &recipe, &produced.bytes).ok_or_else(|| std::io::Error::other("the output vanished as it was written"))?;
        write_atomic(&record, made.as_bytes()).map_err(|e| writing(&record, e))?;
        Ok(produced.frames)
    }

    /// Warns, once, that a take was made by another model than setup saw (a rolling update
    /// mid-batch): its record names the model that made it, so a re-run redoes the others.
    fn note_model_change(&self, batch: &Batch<'_>, job: &Job, model: &str) {
        if !self.model_changed.swap(true, Ordering::Relaxed) {
            tracing::warn!(take = %job.rel.display(), setup_model = %batch.bundle_sha256, model = %model, "the server's model changed during the batch; each output's record names the model that made it, and a re-run redoes the takes an older model made");
        }
    }
}

/// With `--adopt`, an unrecorded output (as `seen`) newer than its take is recorded as made by
/// this recipe (and so is up to date); false otherwise, or when the record cannot be written.
fn adopted(batch: &Batch<'_>, job: &Job, seen: &Inspection) -> bool {
    let adopt = batch.adopt && !batch.force && seen.holder == Holder::Unrecorded && newer_than_input(job);
    adopt && output_record(job, batch.recipe).is_some_and(|r| write_atomic(&record_path(&job.output), r.as_bytes()).is_ok())
}

/// A write's error, naming the file (a name too long for the file system says only that).
fn writing(path: &std::path::Path, err: std::io::Error) -> std::io::Error {
    std::io::Error::new(err.kind(), format!("writing {}: {err}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Produced;
    use crate::testutil::TempDir;
    use crate::tree::{discover, plan, TakeFormat};
    use std::path::Path;
    use std::sync::atomic::AtomicUsize;

    /// Upper-cases the input; fails on inputs containing "bad", panics on "boom", cannot reach
    /// the server on "down", has its key refused on "revoked".
    struct Upper {
        calls: AtomicUsize,
    }

    impl Backend for Upper {
        fn model(&self) -> Result<crate::backend::ModelFacts, JobError> {
            Ok(crate::backend::ModelFacts { bundle_sha256: "upper".into(), controls: Vec::new(), channels: Vec::new(), regions: Vec::new() })
        }

        fn process(&self, _: &Operation, job: &Job, input: &[u8], stopped: &dyn Fn() -> bool) -> Result<Produced, JobError> {
            self.calls.fetch_add(1, Ordering::Relaxed);
            let text = String::from_utf8_lossy(input);
            assert!(!text.contains("boom"), "backend bug");
            if text.contains("retrying") {
                // A server that keeps failing: retried until the batch stops (at most 10 s).
                let deadline = Instant::now() + std::time::Duration::from_secs(10);
                while !stopped() && Instant::now() < deadline {
                    thread::sleep(std::time::Duration::from_millis(5));
                }
                return Err(JobError::Unreachable(format!("Connection refused (stop seen: {})", stopped())));
            }
            if let Some(other) = text.strip_prefix("edit by hand ").map(|name| job.output.with_file_name(name)) {
                // Someone edits another take's output (once there is one) while this take runs.
                if other.exists() {
                    fs::write(other, "edited by hand").unwrap();
                }
            }
            if text.contains("bad") {
                return Err(JobError::Input("bad take".into()));
            }
            if text.contains("down") {
                return Err(JobError::Unreachable("Connection refused".into()));
            }
            if text.contains("revoked") {
                return Err(JobError::Remote { status: 401, message: "unauthorized: the API key is not valid".into() });
            }
            // A take naming "new" is answered by another model than setup's.
            let bundle_sha256 = text.contains("new").then(|| "new".to_owned());
            Ok(Produced { bytes: text.to_uppercase().into_bytes(), frames: Some(10), bundle_sha256 })
        }
    }

    static NO_SIGNAL: AtomicI32 = AtomicI32::new(0);

    fn batch<'a>(op: &'a Operation, backend: &'a Upper, force: bool) -> Batch<'a> {
        Batch { op, backend, workers: 3, force, adopt: false, recipe: "test 1", bundle_sha256: "upper", progress: false, outage_takes: 0, signal: &NO_SIGNAL }
    }

    /// Writes `(path under root, text)` files, creating their directories.
    fn write_files(root: &Path, files: &[(&str, &str)]) {
        for (name, text) in files {
            let path = root.join(name);
            fs::create_dir_all(path.parent().unwrap()).unwrap();
            fs::write(path, text).unwrap();
        }
    }

    fn jobs(root: &Path) -> (Vec<Job>, Vec<Failure>) {
        let found = discover(&root.join("in"), None, |_| true);
        plan(&root.join("in"), &root.join("out"), found.takes, |f| f)
    }

    #[test]
    fn another_recipe_redoes_and_a_file_facedit_did_not_write_is_kept() {
        let dir = TempDir::new("recipe");
        write_files(dir.path(), &[("in/a.csv", "ok a"), ("in/b.csv", "ok b"), ("out/b.csv", "a take kept here")]);
        let (op, backend) = (Operation::Controls, Upper { calls: AtomicUsize::new(0) });
        let (planned, early) = jobs(dir.path());
        let first = run(&batch(&op, &backend, false), planned, early);
        assert_eq!((first.written, first.failures.len()), (1, 1));
        assert!(first.failures[0].reason.contains("no facedit record"), "{}", first.failures[0].reason);
        assert_eq!(fs::read_to_string(dir.path().join("out/b.csv")).unwrap(), "a take kept here");
        let (planned, early) = jobs(dir.path());
        let other = Batch { recipe: "test 2", ..batch(&op, &backend, false) };
        let redo = run(&other, planned, early);
        assert_eq!((redo.written, redo.up_to_date), (1, 0), "a.csv made by another recipe is redone");
        let (planned, early) = jobs(dir.path());
        let forced = run(&batch(&op, &backend, true), planned, early);
        assert_eq!((forced.written, forced.failures.len()), (2, 0));
        assert_eq!(fs::read_to_string(dir.path().join("out/b.csv")).unwrap(), "OK B", "--force overwrites");
    }

    #[test]
    fn an_output_made_by_another_model_than_setups_is_recorded_as_such() {
        let dir = TempDir::new("model");
        write_files(dir.path(), &[("in/a.csv", "ok a"), ("in/b.csv", "ok b, new model")]);
        let (op, backend) = (Operation::Controls, Upper { calls: AtomicUsize::new(0) });
        let record = |name: &str| fs::read_to_string(record_path(&dir.path().join("out").join(name))).unwrap();
        let run_with = |model: &str| {
            let recipe = op.recipe(model);
            let (planned, early) = jobs(dir.path());
            run(&Batch { recipe: &recipe, bundle_sha256: model, ..batch(&op, &backend, false) }, planned, early)
        };
        let first = run_with("upper");
        assert_eq!(first.written, 2);
        assert!(record("a.csv").starts_with(&op.recipe("upper")), "{}", record("a.csv"));
        assert!(record("b.csv").starts_with(&op.recipe("new")), "{}", record("b.csv"));
        let again = run_with("upper");
        assert_eq!((again.written, again.up_to_date), (1, 1), "the take another model made is redone");
        // Once the update has finished, the takes the older model made are redone.
        let updated = run_with("new");
        assert_eq!((updated.written, updated.up_to_date), (1, 1));
        assert!(record("a.csv").starts_with(&op.recipe("new")), "{}", record("a.csv"));
    }

    #[test]
    fn an_output_changed_since_it_was_written_is_kept() {
        let dir = TempDir::new("changed");
        write_files(dir.path(), &[("in/a.csv", "ok a")]);
        let (op, backend) = (Operation::Controls, Upper { calls: AtomicUsize::new(0) });
        let out = dir.path().join("out/a.csv");
        let (planned, early) = jobs(dir.path());
        assert_eq!(run(&batch(&op, &backend, false), planned, early).written, 1);
        fs::write(&out, "OK A, fixed by hand").unwrap();
        let (planned, early) = jobs(dir.path());
        let kept = run(&batch(&op, &backend, false), planned, early);
        assert_eq!((kept.written, kept.failures.len()), (0, 1));
        assert!(kept.failures[0].reason.contains("changed since facedit wrote it"), "{}", kept.failures[0].reason);
        assert_eq!(fs::read_to_string(&out).unwrap(), "OK A, fixed by hand");
        let (planned, early) = jobs(dir.path());
        assert_eq!(run(&batch(&op, &backend, true), planned, early).written, 1, "--force overwrites");
        assert_eq!(fs::read_to_string(&out).unwrap(), "OK A");
    }

    #[test]
    fn adopt_records_an_older_facedits_outputs_without_redoing_them() {
        let dir = TempDir::new("adopt");
        write_files(dir.path(), &[("in/a.csv", "ok a"), ("in/b.csv", "ok b"), ("out/a.csv", "OK A")]);
        // out/b.csv older than its take: not adopted, and (being unrecorded) not overwritten.
        fs::write(dir.path().join("out/b.csv"), "stale").unwrap();
        let old = std::time::SystemTime::now() - std::time::Duration::from_secs(60);
        fs::File::options().write(true).open(dir.path().join("out/b.csv")).unwrap().set_modified(old).unwrap();
        let (op, backend) = (Operation::Controls, Upper { calls: AtomicUsize::new(0) });
        let (planned, early) = jobs(dir.path());
        let adopting = Batch { adopt: true, ..batch(&op, &backend, false) };
        let summary = run(&adopting, planned, early);
        assert_eq!((summary.up_to_date, summary.written, summary.failures.len()), (1, 0, 1));
        // Saying why: "use --adopt" would not help, it was given.
        assert!(summary.failures[0].reason.contains("older than its take") && !summary.failures[0].reason.contains("--adopt"), "{}", summary.failures[0].reason);
        assert_eq!(backend.calls.load(Ordering::Relaxed), 0, "nothing recomputed");
        let record = fs::read_to_string(record_path(&dir.path().join("out/a.csv"))).unwrap();
        assert!(record.starts_with("test 1\ninput \"a.csv\""), "{record}");
        assert_eq!(fs::read_to_string(dir.path().join("out/b.csv")).unwrap(), "stale");
    }

    #[test]
    fn runs_all_reports_failures_then_skips_on_rerun() {
        let dir = TempDir::new("runner");
        write_files(dir.path(), &[("in/a.csv", "ok a"), ("in/s/b.csv", "ok b"), ("in/c.csv", "bad c"), ("in/d.json", "boom")]);
        let (op, backend) = (Operation::Controls, Upper { calls: AtomicUsize::new(0) });
        let (planned, early) = jobs(dir.path());
        let summary = run(&batch(&op, &backend, false), planned, early);
        assert_eq!((summary.takes, summary.written, summary.failures.len()), (4, 2, 2));
        assert_eq!(summary.frames, 20);
        assert!(summary.failures[0].path.ends_with("c.csv") && summary.failures[1].path.ends_with("d.json"));
        assert_eq!(fs::read_to_string(dir.path().join("out/s/b.csv")).unwrap(), "OK B");
        assert!(!dir.path().join("out/c.csv").exists(), "no output for a failed take");

        let (planned, early) = jobs(dir.path());
        let again = run(&batch(&op, &backend, false), planned, early);
        assert_eq!((again.written, again.up_to_date, again.failures.len()), (0, 2, 2), "only failures retried");
        let (planned, early) = jobs(dir.path());
        let forced = run(&batch(&op, &backend, true), planned, early);
        assert_eq!((forced.written, forced.up_to_date), (2, 0));
        assert_eq!(backend.calls.load(Ordering::Relaxed), 4 + 2 + 4);
    }

    /// `(name, text)` takes under `in/`, one worker (so the order is the walk's), a backend.
    fn one_by_one(dir: &TempDir, takes: &[(&str, &str)]) -> (Vec<Job>, Vec<Failure>, Upper) {
        let files: Vec<(String, &str)> = takes.iter().map(|(name, text)| (format!("in/{name}"), *text)).collect();
        write_files(dir.path(), &files.iter().map(|(n, t)| (n.as_str(), *t)).collect::<Vec<_>>());
        let (planned, early) = jobs(dir.path());
        (planned, early, Upper { calls: AtomicUsize::new(0) })
    }

    #[test]
    fn the_takes_one_blip_fails_together_do_not_stop_the_batch() {
        // Three workers: up to three takes in flight fail at once; four in a row (in any
        // order of completion) stay under 3 + 2.
        let dir = TempDir::new("blip");
        let takes = [("a.csv", "down"), ("b.csv", "down"), ("c.csv", "down"), ("d.csv", "down"), ("e.csv", "ok")];
        let (planned, early, backend) = one_by_one(&dir, &takes);
        let op = Operation::Controls;
        let three = Batch { workers: 3, outage_takes: 3, ..batch(&op, &backend, false) };
        let summary = run(&three, planned, early);
        assert_eq!((summary.written, summary.failures.len(), summary.stop), (1, 4, None));
    }

    #[test]
    fn takes_in_a_row_that_cannot_reach_the_server_stop_the_batch() {
        let dir = TempDir::new("outage");
        let takes = [("a.csv", "down"), ("b.csv", "down"), ("c.csv", "ok"), ("d.csv", "bad"), ("e.csv", "down"), ("f.csv", "down"), ("g.csv", "down"), ("h.csv", "ok")];
        let (planned, early, backend) = one_by_one(&dir, &takes);
        let op = Operation::Controls;
        let outage = Batch { workers: 1, outage_takes: 3, ..batch(&op, &backend, false) };
        let summary = run(&outage, planned, early);
        // A written take, or one that failed on its content, shows the server is up.
        assert_eq!((summary.written, summary.failures.len(), summary.not_started), (1, 6, 1));
        assert_eq!((summary.stop.clone(), summary.exit_code()), (Some(Stop::ServiceDown(3)), SERVICE_DOWN));
        assert!(summary.render().contains("8 takes: 1 written, 0 up to date, 6 failed, 1 not started\n  stopped: 3 takes in a row found the server unreachable or overloaded"), "{}", summary.render());
        let (planned, early) = jobs(dir.path());
        let never = Batch { workers: 1, ..batch(&op, &backend, false) };
        assert_eq!(run(&never, planned, early).not_started, 0, "0 never stops");
    }

    #[test]
    fn a_refused_key_stops_the_batch_at_once() {
        let dir = TempDir::new("revoked");
        let (planned, early, backend) = one_by_one(&dir, &[("a.csv", "ok"), ("b.csv", "revoked"), ("c.csv", "ok"), ("d.csv", "ok")]);
        let op = Operation::Controls;
        let summary = run(&Batch { workers: 1, ..batch(&op, &backend, false) }, planned, early);
        assert_eq!((summary.written, summary.failures.len(), summary.not_started, summary.exit_code()), (1, 1, 2, 2));
        assert!(summary.render().contains("refused the API key, so it would refuse every take (401: unauthorized"), "{}", summary.render());
    }

    /// A stop decided on one worker (here a refused key) reaches the retries of a take in
    /// flight on another: it ends at once instead of retrying on.
    #[test]
    fn a_stop_reaches_the_retries_of_a_take_in_flight() {
        let dir = TempDir::new("stop-retries");
        // Two workers: a.csv retries on one while b.csv is refused on the other.
        let (planned, early, backend) = one_by_one(&dir, &[("a.csv", "retrying"), ("b.csv", "revoked"), ("c.csv", "ok")]);
        let op = Operation::Controls;
        let started = Instant::now();
        let summary = run(&Batch { workers: 2, ..batch(&op, &backend, false) }, planned, early);
        assert!(started.elapsed() < std::time::Duration::from_secs(5), "{:?}", started.elapsed());
        assert_eq!((summary.failures.len(), summary.not_started, summary.exit_code()), (2, 1, 2));
        assert!(summary.failures[0].reason.contains("stop seen: true"), "{:?}", summary.failures);
    }

    /// An output edited by hand after the batch was planned, before its take ran, is still
    /// left alone.
    #[test]
    fn an_output_edited_by_hand_mid_batch_is_kept() {
        let dir = TempDir::new("edited-mid-batch");
        let (planned, early, backend) = one_by_one(&dir, &[("a.csv", "edit by hand b.csv"), ("b.csv", "ok b")]);
        let op = Operation::Controls;
        assert_eq!(run(&Batch { workers: 1, ..batch(&op, &backend, false) }, planned, early).written, 2);
        // Another recipe: both are redone, and a's take edits b's output before b's turn.
        let (planned, early) = jobs(dir.path());
        let other = Batch { workers: 1, recipe: "test 2", ..batch(&op, &backend, false) };
        let summary = run(&other, planned, early);
        assert_eq!((summary.written, summary.failures.len()), (1, 1), "{:?}", summary.failures);
        assert!(summary.failures[0].reason.contains("changed since facedit wrote it"), "{:?}", summary.failures);
        assert_eq!(fs::read_to_string(dir.path().join("out/b.csv")).unwrap(), "edited by hand");
    }

    #[test]
    fn a_signal_starts_no_new_take() {
        let dir = TempDir::new("signal");
        let (planned, early, backend) = one_by_one(&dir, &[("a.csv", "ok"), ("b.csv", "ok")]);
        let (op, term) = (Operation::Controls, AtomicI32::new(15));
        let summary = run(&Batch { signal: &term, ..batch(&op, &backend, false) }, planned, early);
        assert_eq!((summary.written, summary.not_started, summary.exit_code()), (0, 2, 143));
        assert_eq!(backend.calls.load(Ordering::Relaxed), 0);
        assert!(summary.render().contains("stopped by signal 15"), "{}", summary.render());
    }

    #[test]
    fn empty_batch_is_fine() {
        let (op, backend) = (Operation::Controls, Upper { calls: AtomicUsize::new(0) });
        let summary = run(&batch(&op, &backend, false), Vec::new(), Vec::new());
        assert_eq!((summary.takes, summary.exit_code()), (0, 0));
        let _ = TakeFormat::Csv;
    }
}
