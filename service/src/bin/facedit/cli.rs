//! Command line of `facedit`: the four batch subcommands (same options each) and `health`.
//! Every option has an environment variable, so a container or a Kubernetes Job configures it
//! without a shell.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

use crate::shard::Shard;

/// Batch facial-animation editing over take files or whole take libraries.
///
/// Reads Live Link Face CSV or JSON takes (a file, or a directory searched recursively), writes a
/// mirrored tree of outputs, skips outputs that are complete and made the same way from the
/// input as it is (recorded in .facedit/ beside them), never overwrites a file it did not write,
/// and exits non-zero naming every take that failed (1), on a setup error (2), when the server
/// is down, at start or mid-batch (3) or on SIGINT / SIGTERM (130 / 143, after the takes in flight). Runs the pipeline in-process on a bundle by default, or
/// against a running service with --server.
#[derive(Debug, Parser)]
#[command(name = "facedit", version, propagate_version = true)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Clean noisy tracked animation (controls → regressor → autoencoder).
    Clean {
        #[command(flatten)]
        batch: BatchArgs,
        /// 0 returns the input, 1 the fully cleaned animation; in between blends.
        #[arg(long, env = "FACEDIT_STRENGTH", default_value_t = 1.0)]
        strength: f32,
    },
    /// Apply a JSON edit script to every take (the `POST /v1/edit` body without the animation:
    /// {"edits": [...], "locks": [...], "mode": "preserve"|"regenerate"}).
    Edit {
        #[command(flatten)]
        batch: BatchArgs,
        /// The edit script (JSON). Outputs made with another script (by content) are redone.
        #[arg(long, short = 'e', env = "FACEDIT_EDIT_SCRIPT")]
        script: PathBuf,
    },
    /// Extract the control curves of each take (written as JSON).
    Controls {
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// Turn control-curve JSON files into animations.
    Synthesize {
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// Probe a URL: exit 0 on HTTP 2xx, 1 otherwise. Used by the container HEALTHCHECK, where
    /// the image has no curl.
    Health {
        /// The URL to GET [default: /readyz on the port of $FACEDIT_BIND, else
        /// http://127.0.0.1:8080/readyz].
        url: Option<String>,
        /// Give up after this many seconds.
        #[arg(long, default_value_t = 3)]
        timeout_s: u64,
    },
}

/// Options shared by the batch subcommands.
#[derive(Debug, Args)]
pub struct BatchArgs {
    /// Input take (.csv / .json) or a directory searched recursively for takes.
    pub input: PathBuf,
    /// Output directory (mirrors the input tree), or the output file for a single input file.
    #[arg(short, long, env = "FACEDIT_OUTPUT")]
    pub output: PathBuf,
    /// Takes processed in parallel [default: the number of CPUs].
    #[arg(short = 'j', long, env = "FACEDIT_JOBS")]
    pub jobs: Option<usize>,
    /// Redo takes whose output is already complete and up to date, and overwrite files at
    /// output paths that facedit did not write.
    #[arg(long)]
    pub force: bool,
    /// Take outputs that have no record (.facedit/NAME.recipe) but are newer than their take as
    /// made by this command, and record them so: once, after upgrading from a facedit that
    /// wrote no records. Without it such files are never overwritten.
    #[arg(long)]
    pub adopt: bool,
    /// Process only shard INDEX of COUNT (e.g. 2/8): the takes whose path under the input hashes
    /// to INDEX (SHA-256), so a take's shard never depends on the rest of the library. In an
    /// Indexed Job: --shard $(JOB_COMPLETION_INDEX)/N.
    #[arg(long, env = "FACEDIT_SHARD", value_name = "INDEX/COUNT")]
    pub shard: Option<Shard>,
    /// Output format; `auto` keeps the input's format (control curves are always JSON).
    #[arg(long, value_enum, env = "FACEDIT_FORMAT", default_value_t = FormatArg::Auto)]
    pub format: FormatArg,
    /// List what would be written or skipped, and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Succeed when the input holds no take at all (by default that is a setup error, exit 2:
    /// a wrong path or mount is the likelier cause).
    #[arg(long, env = "FACEDIT_ALLOW_EMPTY")]
    pub allow_empty: bool,
    /// Never draw the progress bar (it is only drawn on a terminal anyway).
    #[arg(long)]
    pub no_progress: bool,
    #[command(flatten)]
    pub engine: EngineArgs,
}

/// Where the pipeline runs: in-process on a bundle, or on a service.
#[derive(Debug, Args)]
pub struct EngineArgs {
    /// Model bundle directory for the in-process pipeline.
    #[arg(long, env = "FACEDIT_BUNDLE", default_value = "models/default")]
    pub bundle: PathBuf,
    /// Base URL of a running facedit service (http://host:port); the bundle is not loaded then.
    #[arg(long, env = "FACEDIT_SERVER")]
    pub server: Option<String>,
    /// API key sent as `Authorization: Bearer <key>` to the service.
    #[arg(long, env = "FACEDIT_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
    /// Retries per take on connection errors and 429 / 502 / 503 / 504 (exponential backoff
    /// with jitter, from 200 ms up to 20 s per wait), at most 20. A stopping batch (a signal,
    /// a refused key, an outage) retries no more.
    #[arg(long, env = "FACEDIT_RETRIES", default_value_t = 6, value_parser = clap::value_parser!(u32).range(0..=i64::from(crate::retry::MAX_RETRIES)))]
    pub retries: u32,
    /// Stop the batch after this many takes in a row found the server unreachable or
    /// overloaded (no connection, or only 502 / 503 / 504 until their retries were spent), and
    /// exit 3: a service outage, not bad takes. A 503 `timeout` (the take outlasted the
    /// server's request timeout) fails its take unretried and does not count. 0 never stops.
    #[arg(long, env = "FACEDIT_OUTAGE_TAKES", default_value_t = 3)]
    pub outage_takes: usize,
    /// Per-request timeout, seconds.
    #[arg(long, env = "FACEDIT_REQUEST_TIMEOUT_S", default_value_t = 300, value_parser = clap::value_parser!(u64).range(1..))]
    pub request_timeout_s: u64,
}

/// `--format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// The input's format (JSON for control curves).
    Auto,
    /// Live Link Face CSV.
    Csv,
    /// JSON bodies as the service speaks them.
    Json,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_farm_command_line() {
        let cli = Cli::try_parse_from([
            "facedit", "clean", "takes/", "-o", "out/", "-j", "4", "--shard", "1/3", "--strength", "0.5",
        ])
        .unwrap();
        let Command::Clean { batch, strength } = cli.command else { panic!("clean expected") };
        assert_eq!((batch.jobs, strength), (Some(4), 0.5));
        assert_eq!(batch.shard, Some(Shard { index: 1, count: 3 }));
        assert_eq!(batch.format, FormatArg::Auto);
    }

    #[test]
    fn rejects_bad_shard_and_missing_output() {
        assert!(Cli::try_parse_from(["facedit", "clean", "t", "-o", "o", "--shard", "3/3"]).is_err());
        assert!(Cli::try_parse_from(["facedit", "controls", "t"]).is_err());
        assert!(Cli::try_parse_from(["facedit", "edit", "t", "-o", "o"]).is_err(), "script required");
    }

    /// `--retries` is bounded: 100000 would keep one take retrying for weeks.
    #[test]
    fn retries_are_bounded() {
        let retries = |n: &str| Cli::try_parse_from(["facedit", "clean", "t", "-o", "o", "--retries", n]).map(|cli| match cli.command {
            Command::Clean { batch, .. } => batch.engine.retries,
            _ => unreachable!(),
        });
        assert_eq!((retries("0").unwrap(), retries("20").unwrap()), (0, 20));
        assert!(retries("21").is_err() && retries("100000").is_err());
    }

    #[test]
    fn help_is_consistent() {
        use clap::CommandFactory;
        Cli::command().debug_assert();
    }
}
