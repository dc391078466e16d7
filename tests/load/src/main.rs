//! `facedit-load`: load, soak, fault and throughput scenarios against a `facedit-service` process
//! on 127.0.0.1 (started by this tool from `target/release/facedit-service`, or given with
//! `--addr` and `--pid`). Every run is bounded in clients and in time and stops by itself; figures
//! are printed as plain text for BENCHMARKS.md. See `tests/load/README.md` for the commands.
//!
//! # Layout
//! - [`server`]: start / attach, readiness, `/proc` memory and fds, SIGTERM.
//! - [`http`], [`session`]: the REST and WebSocket clients (requests built from `facedit_proto`).
//! - [`load`]: the mixed run (sessions + REST); [`tally`], [`stats`]: counts and percentiles.
//! - [`faults`], [`throughput`]: the fault scenarios and the throughput figures.

mod faults;
mod http;
mod load;
mod metrics;
mod server;
mod session;
mod stats;
mod tally;
mod throughput;

use std::time::Duration;

use clap::{Parser, Subcommand};

use crate::load::Mix;
use crate::server::{ServerOpts, Target};

/// Most sessions or REST clients one run may hold.
const MAX_CLIENTS: usize = 1024;

#[derive(Debug, Parser)]
#[command(name = "facedit-load", about = "Load, soak, fault and throughput scenarios for facedit-service (loopback only)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// Hard limit on the whole run, in seconds (the soak adds its duration).
    #[arg(long, global = true, default_value_t = 900)]
    max_secs: u64,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// One mixed run for each session count in `--n`, each on a fresh server.
    Sweep {
        #[command(flatten)]
        server: ServerOpts,
        #[command(flatten)]
        mix: Mix,
        /// Session counts to run.
        #[arg(long, value_delimiter = ',', default_value = "1,16,64,256")]
        n: Vec<usize>,
        /// Seconds of load per count.
        #[arg(long, default_value_t = 10)]
        secs: u64,
    },
    /// Mixed load for `--duration-secs`, one line every `--sample-secs`; memory, fds, sessions lost.
    Soak {
        #[command(flatten)]
        server: ServerOpts,
        #[command(flatten)]
        mix: Mix,
        #[arg(long, default_value_t = 1800)]
        duration_secs: u64,
        #[arg(long, default_value_t = 30)]
        sample_secs: u64,
    },
    /// Fault scenarios (vanish, half-open, slow-readers, sigterm, bundle); exit 1 if one fails.
    Faults {
        #[command(flatten)]
        server: ServerOpts,
        #[arg(long, value_delimiter = ',', default_value = "vanish,half-open,slow-readers,sigterm,bundle")]
        only: Vec<String>,
    },
    /// `/v1/clean` frames/s on one core, and memory per open session against take length.
    Throughput {
        #[command(flatten)]
        server: ServerOpts,
        #[arg(long, value_delimiter = ',', default_value = "3600,36000")]
        clean_frames: Vec<usize>,
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        #[arg(long, value_delimiter = ',', default_value = "600,3600,18000,36000")]
        session_frames: Vec<usize>,
        #[arg(long, default_value_t = 8)]
        sessions_per_take: usize,
    },
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let limit = match &cli.cmd {
        Cmd::Soak { duration_secs, .. } => cli.max_secs + duration_secs,
        _ => cli.max_secs,
    };
    match tokio::time::timeout(Duration::from_secs(limit), dispatch(cli.cmd)).await {
        Ok(Ok(true)) => Ok(()),
        Ok(Ok(false)) => std::process::exit(1),
        Ok(Err(err)) => Err(err),
        Err(_) => anyhow::bail!("stopped after the --max-secs limit of {limit} s"),
    }
}

/// Runs one command; false when a check failed.
async fn dispatch(cmd: Cmd) -> anyhow::Result<bool> {
    match cmd {
        Cmd::Sweep { server, mix, n, secs } => sweep(&server, mix, &n, secs).await,
        Cmd::Soak { server, mix, duration_secs, sample_secs } => soak(&server, mix, duration_secs, sample_secs).await,
        Cmd::Faults { server, only } => faults::run(&server, &only).await,
        Cmd::Throughput { server, clean_frames, repeat, session_frames, sessions_per_take } => {
            throughput::clean(&server, &clean_frames, repeat.max(1)).await?;
            throughput::session_memory(&server, &session_frames, sessions_per_take.max(1)).await?;
            Ok(true)
        }
    }
}

fn check_bounds(mix: &Mix) -> anyhow::Result<()> {
    anyhow::ensure!(mix.sessions <= MAX_CLIENTS && mix.rest <= MAX_CLIENTS, "at most {MAX_CLIENTS} clients");
    anyhow::ensure!(mix.edit_rate > 0.0 && mix.edit_rate <= 1000.0, "--edit-rate must be in (0, 1000]");
    anyhow::ensure!(mix.take_frames >= 32 && mix.rest_frames >= 48, "takes need at least 32 (sessions) / 48 (REST) frames");
    Ok(())
}

async fn sweep(server: &ServerOpts, mix: Mix, counts: &[usize], secs: u64) -> anyhow::Result<bool> {
    let mut ok = true;
    for &n in counts {
        let mix = Mix { sessions: n, ..mix.clone() };
        check_bounds(&mix)?;
        let target = Target::start(server, &[]).await?;
        let info = load::model_info(&target).await?;
        let report = load::run_mix(&target, &info, &mix, Duration::from_secs(secs), None).await?;
        load::print_report(&format!("N={n}"), &report, &mix);
        ok &= report.failed.is_empty();
        target.stop().await;
    }
    Ok(ok)
}

async fn soak(server: &ServerOpts, mix: Mix, duration: u64, sample: u64) -> anyhow::Result<bool> {
    check_bounds(&mix)?;
    let target = Target::start(server, &[]).await?;
    let info = load::model_info(&target).await?;
    let every = Duration::from_secs(sample.max(1));
    let report = load::run_mix(&target, &info, &mix, Duration::from_secs(duration), Some(every)).await?;
    load::print_report(&format!("soak {duration} s"), &report, &mix);
    let flat_fds = report.after.fds <= report.before.fds + 2;
    println!("soak verdict: sessions lost {} (of {}), fds before/after {}/{}, rss before/peak/after {:.1}/{:.1}/{:.1} MiB",
        report.lost, report.opened, report.before.fds, report.after.fds, server::mib(report.before.rss_kib),
        server::mib(report.peak.rss_kib), server::mib(report.after.rss_kib));
    target.stop().await;
    Ok(report.lost == 0 && report.failed.is_empty() && flat_fds)
}
