//! `facedit`: the batch CLI for studio farms. Cleans, edits, measures or synthesizes whole take
//! libraries, in-process on a bundle or against a running service, resumably.
//!
//! # Layout
//! - [`cli`]: the command line (clap, every option also an environment variable).
//! - [`tree`]: finding takes, mirroring them into the output tree, the up-to-date check.
//! - [`shard`]: `--shard i/N`, the split of a library across an Indexed Job's pods.
//! - [`runner`]: the worker pool over takes, one failure never stopping the others.
//! - [`atomic`]: temp file + fsync + rename, so no output is ever half written.
//! - [`backend`](mod@backend): the `Backend` seam and `Operation`; [`local`] (in-process engine, with
//!   [`convert`] for the JSON files and edit scripts) and [`remote`] (`--server`, with [`retry`]).
//! - [`progress`]: the progress bar and the end-of-run summary.
//! - [`signals`]: SIGINT / SIGTERM stop the batch gracefully, a second one at once.

mod atomic;
mod backend;
mod cli;
mod convert;
mod local;
mod progress;
mod remote;
mod retry;
mod runner;
mod shard;
mod signals;
#[cfg(test)]
mod testutil;
mod tree;

use std::io::IsTerminal;
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::{bail, Context};
use clap::Parser;

use backend::{Backend, JobError, ModelFacts, Operation};
use cli::{BatchArgs, Cli, Command, EngineArgs, FormatArg};
use progress::Summary;
use retry::RetryPolicy;
use tree::{Holder, Job, TakeFormat};

/// Exit status for a usage or setup error (bad options, no bundle), as clap uses.
const SETUP_ERROR: u8 = 2;

fn main() -> ExitCode {
    ExitCode::from(run_cli(std::env::args_os()))
}

/// The whole command: parse, run, print the summary; returns the exit status (0 ok, 1 some
/// takes failed, 2 usage or setup error or a refused API key, 3 the service unreachable (at
/// setup or mid-batch),
/// 130 / 143 stopped by SIGINT / SIGTERM).
fn run_cli(args: impl IntoIterator<Item = std::ffi::OsString>) -> u8 {
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(err) => {
            let _ = err.print();
            return if err.use_stderr() { SETUP_ERROR } else { 0 };
        }
    };
    init_tracing();
    match cli.command {
        Command::Health { url, timeout_s } => {
            let url = url.unwrap_or_else(|| readyz_url(std::env::var("FACEDIT_BIND").ok().as_deref()));
            u8::from(!remote::probe(&url, Duration::from_secs(timeout_s)))
        }
        command => match run_batch(command) {
            Ok(Finished::Ran(summary)) => {
                // The summary is the command's user-facing result: printed deliberately; its
                // structured event is for JSON logs (plain-text logs would tell it twice).
                summary.log(log_json());
                eprint!("{}", summary.render());
                summary.exit_code()
            }
            // As the run would: 1 when some take is bound to fail (a CI pre-flight can tell).
            Ok(Finished::Planned { failing }) => u8::from(failing > 0),
            Err(err) => {
                tracing::error!(cause = %format!("{err:#}"), "facedit failed before processing takes");
                eprintln!("facedit: {err:#}");
                setup_exit_code(&err)
            }
        },
    }
}

/// The exit status of a batch that failed at setup: 3 when the service could not be reached or
/// only answered that it is unavailable (a rollout, no ready endpoint: transient, and a Job
/// retries exit 3), otherwise 2 (a usage error, a refused key, a bad answer: retrying will not
/// fix it).
fn setup_exit_code(err: &anyhow::Error) -> u8 {
    let outage = err.chain().any(|cause| cause.downcast_ref::<JobError>().is_some_and(JobError::is_unreachable));
    if outage {
        runner::SERVICE_DOWN
    } else {
        SETUP_ERROR
    }
}

/// `/readyz` of the service in this container: the port of `bind` (the service's
/// `FACEDIT_BIND`) on loopback.
fn readyz_url(bind: Option<&str>) -> String {
    let port = bind.and_then(|b| b.rsplit_once(':')).map_or("8080", |(_, port)| port);
    format!("http://127.0.0.1:{port}/readyz")
}

/// Logs to stderr: `info` per take when stderr is not a terminal (farm pods), `warn` under the
/// progress bar; `RUST_LOG` overrides, `FACEDIT_LOG_JSON=1` switches to JSON lines.
fn init_tracing() {
    use tracing_subscriber::EnvFilter;
    let default = if std::io::stderr().is_terminal() { "warn" } else { "info" };
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(default));
    let ansi = std::io::stderr().is_terminal();
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr);
    // try_init: a second initialisation (tests) keeps the first subscriber.
    let _ = if log_json() { builder.json().try_init() } else { builder.try_init() };
}

/// Whether logs are JSON lines (`FACEDIT_LOG_JSON=1` or `true`).
fn log_json() -> bool {
    std::env::var("FACEDIT_LOG_JSON").is_ok_and(|v| v == "1" || v.eq_ignore_ascii_case("true"))
}

/// How a batch subcommand ended.
enum Finished {
    /// It ran: the summary.
    Ran(Summary),
    /// `--dry-run`: the plan was printed, with this many takes bound to fail.
    Planned { failing: usize },
}

/// Plans and runs one batch subcommand: checks its paths, plans the library, asks the backend
/// which model it runs, then lists the plan (`--dry-run`) or runs it.
fn run_batch(command: Command) -> anyhow::Result<Finished> {
    let script = match &command {
        Command::Edit { script, .. } => Some(script.clone()),
        _ => None,
    };
    let (op, args) = operation(command)?;
    check_paths(&args)?;
    let plan = plan_library(&op, &args)?;
    // The backend first, even for --dry-run: whether an output is up to date depends on the
    // model that would remake it.
    let (backend, model) = backend_for(&args.engine, &op, script.as_deref())?;
    let recipe = op.recipe(&model.bundle_sha256);
    tracing::info!(op = op.name(), takes = plan.jobs.len(), shard = ?args.shard.map(|s| s.to_string()), bundle_sha256 = %model.bundle_sha256, "planned");
    if args.dry_run {
        return Ok(list_plan(&op, &args, &plan, &recipe));
    }
    writable_output_root(&args, &plan.jobs)?;
    signals::install().context("installing the SIGINT / SIGTERM handlers")?;
    let workers = args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let batch = runner::Batch {
        op: &op,
        backend: backend.as_ref(),
        workers,
        force: args.force,
        adopt: args.adopt,
        recipe: &recipe,
        bundle_sha256: &model.bundle_sha256,
        progress: !args.no_progress,
        outage_takes: args.engine.outage_takes,
        signal: &signals::RECEIVED,
    };
    let Plan { jobs, failures, skipped } = plan;
    Ok(Finished::Ran(Summary { skipped, ..runner::run(&batch, jobs, failures) }))
}

/// The input exists and is a file or folder, and the output can take its outputs.
fn check_paths(args: &BatchArgs) -> anyhow::Result<()> {
    if !args.input.exists() {
        bail!("input {} does not exist", args.input.display());
    }
    if !args.input.is_file() && !args.input.is_dir() {
        bail!("input {} is neither a file nor a folder", args.input.display());
    }
    if same_path(&args.input, &args.output) {
        bail!("the output must differ from the input (outputs never overwrite takes)");
    }
    if args.input.is_dir() && args.output.is_file() {
        bail!("the output {} is a file; a folder of takes needs an output folder", args.output.display());
    }
    Ok(())
}

/// This shard's part of the library: its jobs, the takes failed while planning, and what the
/// walk passed over (one line).
struct Plan {
    jobs: Vec<Job>,
    failures: Vec<tree::Failure>,
    skipped: Option<String>,
}

/// Finds the takes and plans their outputs: the whole library first, then this shard's part.
fn plan_library(op: &Operation, args: &BatchArgs) -> anyhow::Result<Plan> {
    let out_format = output_format(op, args)?;
    let found = tree::discover(&args.input, Some(&args.output), |f| op.accepts(f));
    let skipped = found.skipped.describe();
    // The whole library is planned before it is dealt, so that two takes writing one output
    // fail in whichever shards hold them, and each failure is told by one shard only.
    let (mut jobs, mut failures) = tree::plan(&args.input, &args.output, found.takes, |f| out_format.unwrap_or(op.default_output(f)));
    failures.extend(found.errors);
    // The whole library, before sharding: a shard of a small library may rightly own none.
    if jobs.is_empty() && failures.is_empty() && !args.allow_empty {
        let skipped = skipped.as_deref().map(|s| format!(" ({s})")).unwrap_or_default();
        bail!("no take found in {}{skipped}; --allow-empty makes that a success", args.input.display());
    }
    if let Some(shard) = args.shard {
        jobs.retain(|job| shard.owns(&job.rel));
        failures.retain(|f| shard.owns(f.path.strip_prefix(&args.input).unwrap_or(&f.path)));
    }
    Ok(Plan { jobs, failures, skipped })
}

/// The backend and the model it runs, with the edit script at `script` (for `edit`) checked
/// against that model.
fn backend_for(engine: &EngineArgs, op: &Operation, script: Option<&Path>) -> anyhow::Result<(Box<dyn Backend>, ModelFacts)> {
    let backend = backend(engine)?;
    let model = backend.model().context("asking the backend which model it runs")?;
    if let (Operation::Edit(edits), Some(path)) = (op, script) {
        check_script(edits, &model).with_context(|| format!("edit script {}", path.display()))?;
    }
    Ok((backend, model))
}

/// `--dry-run`: prints the plan, and beside it the walk's skipped line as the summary would.
fn list_plan(op: &Operation, args: &BatchArgs, plan: &Plan, recipe: &str) -> Finished {
    print_plan(&plan.jobs, &plan.failures, args.force, args.adopt, recipe);
    if let Some(line) = &plan.skipped {
        eprintln!("facedit {}: {line}", op.name());
    }
    Finished::Planned { failing: plan.failures.len() }
}

/// What of an edit script does not depend on the take, against the model: an unknown control,
/// channel or region, or an empty range, fails the batch before any take (it would fail every
/// take alike). The caller names the script.
fn check_script(script: &facedit_proto::EditRequest, model: &ModelFacts) -> anyhow::Result<()> {
    check_edits(&script.edits, &model.controls)?;
    check_locks(&script.locks, model)
}

fn check_edits(edits: &[facedit_proto::EditOp], controls: &[String]) -> anyhow::Result<()> {
    for (i, edit) in edits.iter().enumerate() {
        if let Some(control) = edit.control().filter(|c| !controls.iter().any(|k| k == c)) {
            bail!("edits[{i}].control: unknown control id {control:?}; the model's are {}", controls.join(", "));
        }
        let (start, end, _) = edit.span();
        if start >= end {
            bail!("edits[{i}].start: start {start} must be before end {end}");
        }
    }
    Ok(())
}

/// Each lock names channels the model knows (in either ARKit spelling, or a Live Link Face
/// rotation column) or regions, and a frame range given whole and not empty.
fn check_locks(locks: &[facedit_proto::Lock], model: &ModelFacts) -> anyhow::Result<()> {
    let known = |name: &str| {
        let name = name.trim();
        let mut channels = model.channels.iter().map(String::as_str).chain(facedit_service::pipeline::livelink::CAPTURE_COLUMNS);
        model.regions.iter().any(|r| r == name) || channels.any(|c| c.eq_ignore_ascii_case(name))
    };
    for (i, lock) in locks.iter().enumerate() {
        if let Some((j, name)) = lock.channels.iter().enumerate().find(|(_, name)| !known(name)) {
            bail!("locks[{i}].channels[{j}]: unknown channel or region {name:?}; the regions are {}", model.regions.join(", "));
        }
        match (lock.start, lock.end) {
            (Some(start), Some(end)) if start >= end => bail!("locks[{i}].start: start {start} must be before end {end}"),
            (Some(_), None) => bail!("locks[{i}].end: give both start and end, or neither"),
            (None, Some(_)) => bail!("locks[{i}].start: give both start and end, or neither"),
            _ => {}
        }
    }
    Ok(())
}

/// The output folder (a single take's: its output's) exists or can be made, and takes files:
/// a folder no take can be written to is a setup error, not every take's failure.
fn writable_output_root(args: &BatchArgs, jobs: &[Job]) -> anyhow::Result<()> {
    let single_output = jobs.first().filter(|_| args.input.is_file()).and_then(|j| j.output.parent());
    let root = match single_output {
        Some(parent) if parent.as_os_str().is_empty() => Path::new("."),
        Some(parent) => parent,
        None => args.output.as_path(),
    };
    std::fs::create_dir_all(root).with_context(|| format!("creating the output folder {}", root.display()))?;
    atomic::probe_writable(root).with_context(|| format!("the output folder {} takes no file", root.display()))
}

/// True when both paths exist and are the same file or directory.
fn same_path(a: &Path, b: &Path) -> bool {
    matches!((std::fs::canonicalize(a), std::fs::canonicalize(b)), (Ok(a), Ok(b)) if a == b)
}

/// The operation of a subcommand with its own options read (the edit script for `edit`), and
/// its batch options.
fn operation(command: Command) -> anyhow::Result<(Operation, BatchArgs)> {
    Ok(match command {
        Command::Clean { batch, strength } => {
            if !(0.0..=1.0).contains(&strength) {
                bail!("--strength must be within 0..=1, got {strength}");
            }
            (Operation::Clean { strength }, batch)
        }
        Command::Edit { batch, script } => (Operation::Edit(Box::new(read_script(&script)?)), batch),
        Command::Controls { batch } => (Operation::Controls, batch),
        Command::Synthesize { batch } => (Operation::Synthesize, batch),
        Command::Health { .. } => bail!("health is not a batch command"),
    })
}

fn read_script(path: &Path) -> anyhow::Result<facedit_proto::EditRequest> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading edit script {}", path.display()))?;
    convert::parse_script(&text).map_err(|e| anyhow::anyhow!("edit script {}: {e}", path.display()))
}

/// The forced output format, if any: `--format`, or a single output file's extension.
fn output_format(op: &Operation, args: &BatchArgs) -> anyhow::Result<Option<TakeFormat>> {
    let format = match args.format {
        FormatArg::Csv => Some(TakeFormat::Csv),
        FormatArg::Json => Some(TakeFormat::Json),
        FormatArg::Auto if args.input.is_file() && !args.output.is_dir() => TakeFormat::from_path(&args.output),
        FormatArg::Auto => None,
    };
    match format {
        Some(f) if !op.can_write(f) => bail!("{} writes JSON only (control curves have no CSV layout)", op.name()),
        other => Ok(other),
    }
}

/// `--dry-run`: one line per take on stdout (the command's requested output, not a log).
fn print_plan(jobs: &[Job], failures: &[tree::Failure], force: bool, adopt: bool, recipe: &str) {
    // What fails before processing (unreadable entries, outputs two takes would share) is part
    // of the plan: the real run reports each as failed.
    for f in failures {
        println!("fail\t{}\t{}", f.path.display(), f.reason);
    }
    for job in jobs {
        let seen = tree::inspect(job, recipe);
        let state = match (force, seen.up_to_date, seen.holder) {
            (false, true, _) => "up-to-date",
            (false, false, Holder::Unrecorded) if adopt && tree::newer_than_input(job) => "adopt",
            (false, false, Holder::Unrecorded) => "not-facedit's",
            (false, false, Holder::ChangedSince) => "changed",
            _ => "write",
        };
        println!("{state}\t{}\t{}", job.input.display(), job.output.display());
    }
}

/// In-process on the bundle, or the service at `--server`.
fn backend(args: &EngineArgs) -> anyhow::Result<Box<dyn Backend>> {
    if let Some(server) = &args.server {
        let policy = RetryPolicy { max_retries: args.retries, ..RetryPolicy::default() };
        let timeout = Duration::from_secs(args.request_timeout_s);
        let remote = remote::Remote::new(server, args.api_key.clone(), policy, timeout).map_err(anyhow::Error::msg)?;
        return Ok(Box::new(remote));
    }
    #[cfg(test)]
    if let Some(local) = tests::synthetic_backend() {
        return Ok(local);
    }
    let local = local::Local::load(&args.bundle)
        .map_err(|e| anyhow::anyhow!("{e} (pass --bundle DIR, or --server URL to use a running service)"))?;
    Ok(Box::new(local))
}

#[cfg(test)]
#[path = "tests.rs"]
mod tests;
