//! The server under test: a `facedit-service` process this tool starts on 127.0.0.1 (or one it is
//! told about with `--addr` and `--pid`), its readiness, its resident memory and open fds read
//! from `/proc/<pid>`, and SIGTERM.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use tokio::process::{Child, Command};

use crate::http::Http;

/// How to reach or start the server.
#[derive(Debug, Clone, clap::Args)]
pub struct ServerOpts {
    /// The service binary to start (built with `cargo build --release`).
    #[arg(long, default_value = "target/release/facedit-service")]
    pub server_bin: PathBuf,
    /// Bundle directory passed to the server.
    #[arg(long, default_value = "models/default")]
    pub bundle: PathBuf,
    /// Use a server that is already running on this loopback address instead of starting one.
    #[arg(long, requires = "pid")]
    pub addr: Option<SocketAddr>,
    /// Pid of the server given with `--addr` (for its memory and fds).
    #[arg(long)]
    pub pid: Option<u32>,
    /// Extra flag for a server this tool starts (repeatable), e.g. `--server-arg=--max-sessions=256`.
    #[arg(long = "server-arg", allow_hyphen_values = true)]
    pub server_args: Vec<String>,
}

/// Memory and descriptors of the server process.
#[derive(Debug, Clone, Copy, Default)]
pub struct ProcStats {
    /// Resident set, KiB (`VmRSS`).
    pub rss_kib: u64,
    /// Peak resident set, KiB (`VmHWM`).
    pub hwm_kib: u64,
    /// Entries of `/proc/<pid>/fd`.
    pub fds: usize,
    /// OS threads.
    pub threads: u64,
    /// CPU time used so far (user + system), seconds.
    pub cpu_secs: f64,
}

impl std::fmt::Display for ProcStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "rss {:.1} MiB (peak {:.1}) fds {} threads {}", mib(self.rss_kib), mib(self.hwm_kib), self.fds, self.threads)
    }
}

/// KiB to MiB.
pub fn mib(kib: u64) -> f64 {
    kib as f64 / 1024.0
}

/// A running server.
pub struct Target {
    pub addr: SocketAddr,
    pub pid: u32,
    child: Option<Child>,
}

impl Target {
    /// Starts a server (or attaches to `--addr`) and waits until `/readyz` answers 200.
    pub async fn start(opts: &ServerOpts, extra: &[&str]) -> anyhow::Result<Target> {
        if let (Some(addr), Some(pid)) = (opts.addr, opts.pid) {
            if !addr.ip().is_loopback() {
                bail!("load tests run against 127.0.0.1 only, not {addr}");
            }
            let target = Target { addr, pid, child: None };
            target.wait_ready(Duration::from_secs(5)).await?;
            return Ok(target);
        }
        let (child, addr) = spawn(opts, extra, Stdio::null())?;
        let pid = child.id().context("the server exited at once")?;
        let target = Target { addr, pid, child: Some(child) };
        if let Err(err) = target.wait_ready(Duration::from_secs(180)).await {
            target.stop().await;
            return Err(err);
        }
        Ok(target)
    }

    /// Polls `/readyz` until it is 200.
    async fn wait_ready(&self, limit: Duration) -> anyhow::Result<()> {
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Ok(mut http) = Http::connect(self.addr).await {
                if let Ok((200, _)) = http.get("/readyz").await {
                    return Ok(());
                }
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
        bail!("the server at {} was not ready within {limit:?}", self.addr)
    }

    /// Memory and fds now (zeros when `/proc` cannot be read).
    pub fn stats(&self) -> ProcStats {
        proc_stats(self.pid).unwrap_or_default()
    }

    /// Sends SIGTERM to the server.
    pub fn sigterm(&self) -> anyhow::Result<()> {
        let pid = libc::pid_t::try_from(self.pid)?;
        // SAFETY: kill(2) with a pid we started or were given; no memory is shared.
        if unsafe { libc::kill(pid, libc::SIGTERM) } != 0 {
            bail!("kill -TERM {pid}: {}", std::io::Error::last_os_error());
        }
        Ok(())
    }

    /// Waits for a server this tool started to exit (None: still running after `limit`, or not ours).
    pub async fn wait_exit(&mut self, limit: Duration) -> Option<ExitStatus> {
        let child = self.child.as_mut()?;
        tokio::time::timeout(limit, child.wait()).await.ok()?.ok()
    }

    /// Stops a server this tool started (SIGTERM, then kill after 15 s).
    pub async fn stop(mut self) {
        if self.child.is_none() {
            return;
        }
        let _ = self.sigterm();
        if self.wait_exit(Duration::from_secs(15)).await.is_none() {
            if let Some(child) = self.child.as_mut() {
                let _ = child.kill().await;
            }
        }
    }
}

/// Starts the service binary on a free loopback port with `extra` flags; stderr goes to `stderr`.
pub fn spawn(opts: &ServerOpts, extra: &[&str], stderr: Stdio) -> anyhow::Result<(Child, SocketAddr)> {
    let addr = free_port()?;
    let mut cmd = Command::new(&opts.server_bin);
    cmd.arg("--bind").arg(addr.to_string()).arg("--bundle").arg(&opts.bundle);
    cmd.args(&opts.server_args).args(extra);
    cmd.env("RUST_LOG", std::env::var("LOAD_SERVER_LOG").unwrap_or_else(|_| "warn".into()));
    cmd.stdin(Stdio::null()).stdout(Stdio::null()).stderr(stderr).kill_on_drop(true);
    let child = cmd.spawn().with_context(|| format!("starting {}", opts.server_bin.display()))?;
    Ok((child, addr))
}

/// A loopback port nobody listens on now.
fn free_port() -> anyhow::Result<SocketAddr> {
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(listener.local_addr()?)
}

/// Reads `/proc/<pid>/status` and counts `/proc/<pid>/fd`.
pub fn proc_stats(pid: u32) -> std::io::Result<ProcStats> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status"))?;
    let field = |name: &str| {
        status.lines().find_map(|l| l.strip_prefix(name)).and_then(|rest| rest.split_whitespace().next())
            .and_then(|v| v.parse::<u64>().ok()).unwrap_or(0)
    };
    let fds = std::fs::read_dir(format!("/proc/{pid}/fd"))?.count();
    let cpu_secs = cpu_secs(pid).unwrap_or(0.0);
    Ok(ProcStats { rss_kib: field("VmRSS:"), hwm_kib: field("VmHWM:"), fds, threads: field("Threads:"), cpu_secs })
}

/// utime + stime of `/proc/<pid>/stat`, in seconds.
fn cpu_secs(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) start at state; utime is field 14.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf only reads a constant of the system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    Some(ticks / if hz > 0 { hz as f64 } else { 100.0 })
}
