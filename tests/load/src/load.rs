//! Mixed load: N WebSocket sessions dragging at 30 edits/s and M closed-loop REST `/v1/edit`
//! clients, for a fixed time; the sweep over N and the soak are built on it.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use facedit_proto::{self as wire, EditOp, EditRequest, ModelInfo};
use hyper::body::Bytes;
use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use crate::http::Http;
use crate::server::{ProcStats, Target};
use crate::session::{self, lock, Connect, Drag, Ended, Ws};
use crate::stats::Latencies;
use crate::tally::Tally;

/// Shape of one run.
#[derive(Debug, Clone, clap::Args)]
pub struct Mix {
    /// WebSocket sessions.
    #[arg(long, default_value_t = 16)]
    pub sessions: usize,
    /// Closed-loop REST `/v1/edit` clients.
    #[arg(long, default_value_t = 2)]
    pub rest: usize,
    /// Edits per second each session sends (drag rate).
    #[arg(long, default_value_t = 30.0)]
    pub edit_rate: f64,
    /// Frames of each session's take (60 fps).
    #[arg(long, default_value_t = 600)]
    pub take_frames: usize,
    /// Frames of each REST request's animation (60 fps).
    #[arg(long, default_value_t = 300)]
    pub rest_frames: usize,
    /// Sessions ask for binary frames (little-endian f32) instead of JSON `frames`.
    #[arg(long)]
    pub binary: bool,
}

/// What one run measured.
#[derive(Debug, Default)]
pub struct MixReport {
    pub opened: usize,
    /// Upgrades refused, by HTTP status.
    pub refused: BTreeMap<u16, usize>,
    /// Sessions that failed to connect or open (not a refusal).
    pub failed: Vec<String>,
    pub open_latency: Latencies,
    pub tally: Tally,
    /// Sessions whose socket ended before the deadline.
    pub lost: usize,
    /// Edits with no answer at the end.
    pub unanswered: usize,
    pub elapsed: Duration,
    pub before: ProcStats,
    pub peak: ProcStats,
    pub after: ProcStats,
    /// `/proc/loadavg` at the start and the end (the machine is shared).
    pub loadavg: [String; 2],
    /// The server's inference time by op over the run.
    pub inference: String,
}

/// A 60 fps take of `frames` frames over every channel of the model (smooth, 0.1–0.5).
pub fn take(info: &ModelInfo, frames: usize) -> wire::Animation {
    let value = |t: usize, c: usize| 0.3 + 0.2 * ((t as f32 * 0.07) + c as f32 * 0.9).sin();
    wire::Animation {
        fps: 60.0,
        names: info.channels.clone(),
        frames: (0..frames).map(|t| (0..info.channels.len()).map(|c| value(t, c)).collect()).collect(),
        timecodes: None,
    }
}

/// The drag every session performs: the first control, over its typical range.
pub fn drag(info: &ModelInfo, mix: &Mix) -> anyhow::Result<Drag> {
    let control = info.controls.first().ok_or_else(|| anyhow::anyhow!("the model has no control"))?;
    Ok(Drag { control: control.id.clone(), range: control.typical_range, frames: mix.take_frames, per_sec: mix.edit_rate })
}

/// Fetches `/v1/model`.
pub async fn model_info(target: &Target) -> anyhow::Result<ModelInfo> {
    let mut http = Http::connect(target.addr).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let (status, body) = http.get("/v1/model").await.map_err(|e| anyhow::anyhow!("{e}"))?;
    anyhow::ensure!(status == 200, "/v1/model answered {status}");
    Ok(serde_json::from_slice(&body)?)
}

/// Runs `mix` for `duration`; with `sample`, prints one line per interval (the soak).
pub async fn run_mix(target: &Target, info: &ModelInfo, mix: &Mix, duration: Duration, sample: Option<Duration>)
    -> anyhow::Result<MixReport>
{
    let mut report = MixReport { before: target.stats(), ..Default::default() };
    report.loadavg[0] = loadavg();
    let anim = take(info, mix.take_frames);
    let sockets = open_all(target, &anim, mix, &mut report).await;
    let tally = Arc::new(Mutex::new(Tally::default()));
    let inference_before = crate::metrics::inference(target.addr).await;
    let start = Instant::now();
    let deadline = start + duration;
    let live = Arc::new(AtomicUsize::new(sockets.len()));
    let mut sessions = JoinSet::new();
    let drag = drag(info, mix)?;
    for ws in sockets {
        let (drag, tally, live) = (drag.clone(), tally.clone(), live.clone());
        sessions.spawn(async move {
            let ended = session::drive(ws, drag, deadline, tally).await;
            live.fetch_sub(1, Ordering::Relaxed);
            ended
        });
    }
    let mut rest = JoinSet::new();
    for i in 0..mix.rest {
        let body = rest_body(info, mix.rest_frames, i)?;
        rest.spawn(rest_client(target.addr, body, deadline, tally.clone()));
    }
    report.peak = sample_until(target, deadline, sample, &tally, &live, &mut report.tally).await;
    while let Some(ended) = sessions.join_next().await {
        count_end(&mut report, ended.unwrap_or(Ended { lost: true, ..Default::default() }));
    }
    while rest.join_next().await.is_some() {}
    report.tally.absorb(std::mem::take(&mut *lock(&tally)));
    report.elapsed = start.elapsed();
    let inference_after = crate::metrics::inference(target.addr).await;
    let slots = std::thread::available_parallelism().map_or(1, |n| n.get());
    report.inference = crate::metrics::describe(&inference_before, &inference_after, report.elapsed.as_secs_f64(), slots);
    tokio::time::sleep(Duration::from_millis(500)).await;
    report.after = target.stats();
    report.loadavg[1] = loadavg();
    Ok(report)
}

/// The 1-minute load average and the cores, e.g. `3.88 on 2 cores`.
pub fn loadavg() -> String {
    let avg = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{} on {cores} cores", avg.split_whitespace().next().unwrap_or("?"))
}

fn count_end(report: &mut MixReport, ended: Ended) {
    report.lost += usize::from(ended.lost);
    report.unanswered += ended.unanswered;
}

/// Connects and opens `n` sessions, four opens at a time (a ramp, not a thundering herd).
async fn open_all(target: &Target, anim: &wire::Animation, mix: &Mix, report: &mut MixReport) -> Vec<Box<Ws>> {
    let n = mix.sessions;
    let options = facedit_proto::SessionOptions { binary: mix.binary, ..Default::default() };
    let gate = Arc::new(Semaphore::new(4));
    let mut set = JoinSet::new();
    for _ in 0..n {
        let (gate, anim, addr, options) = (gate.clone(), anim.clone(), target.addr, options.clone());
        set.spawn(async move {
            let _permit = gate.acquire_owned().await;
            match session::connect(addr).await {
                Connect::Open(mut ws) => match session::open_with(&mut ws, &anim, options, Duration::from_secs(30)).await {
                    Ok(took) => Ok((ws, took)),
                    Err(e) => Err(Err(e)),
                },
                Connect::Refused(status) => Err(Ok(status)),
                Connect::Failed(e) => Err(Err(e)),
            }
        });
    }
    let mut sockets = Vec::with_capacity(n);
    while let Some(joined) = set.join_next().await {
        match joined {
            Ok(Ok((ws, took))) => {
                report.open_latency.push(took);
                sockets.push(ws);
            }
            Ok(Err(Ok(status))) => *report.refused.entry(status).or_default() += 1,
            Ok(Err(Err(e))) => report.failed.push(e),
            Err(e) => report.failed.push(e.to_string()),
        }
    }
    report.opened = sockets.len();
    sockets
}

/// Samples the server every 250 ms until `deadline`, moving the clients' counts into `total`
/// (and printing an interval line every `sample`); returns the peak of each figure.
async fn sample_until(target: &Target, deadline: Instant, sample: Option<Duration>, tally: &Arc<Mutex<Tally>>,
    live: &AtomicUsize, total: &mut Tally) -> ProcStats
{
    let start = Instant::now();
    let mut peak = target.stats();
    let mut next_print = sample.map(|s| start + s);
    while Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(250).min(deadline.saturating_duration_since(Instant::now()))).await;
        let now = target.stats();
        peak = ProcStats { rss_kib: peak.rss_kib.max(now.rss_kib), hwm_kib: now.hwm_kib,
            fds: peak.fds.max(now.fds), threads: peak.threads.max(now.threads), cpu_secs: now.cpu_secs };
        if let (Some(at), Some(every)) = (next_print, sample) {
            if Instant::now() >= at {
                let interval = std::mem::take(&mut *lock(tally));
                print_interval(start.elapsed(), &now, live.load(Ordering::Relaxed), &interval);
                total.absorb(interval);
                next_print = Some(at + every);
            }
        }
    }
    peak
}

fn print_interval(t: Duration, now: &ProcStats, live: usize, i: &Tally) {
    println!(
        "t={:>6.0}s sessions {live:>3} edits {:>6} done {:>6} busy {:>4} errors {:?} ws {} | rest ok {} 503 {} {} | {now}",
        t.as_secs_f64(), i.edits_sent, i.dones, i.busy, i.errors, i.ws_latency.summary(), i.rest_ok(), i.rest_shed(),
        i.rest_latency.summary(),
    );
}

/// A `/v1/edit` body: the take plus one close-mouth edit whose place depends on the client.
fn rest_body(info: &ModelInfo, frames: usize, client: usize) -> anyhow::Result<Bytes> {
    let start = (client * 37) % frames.saturating_sub(40).max(1);
    let req = EditRequest {
        animation: Some(take(info, frames)),
        edits: vec![EditOp::CloseMouth { start, end: (start + 30).min(frames), ramp: 4 }],
        ..Default::default()
    };
    Ok(Bytes::from(serde_json::to_vec(&req)?))
}

/// Posts `body` back to back until `deadline`; after a 503 it waits the server's 100 ms hint.
async fn rest_client(addr: std::net::SocketAddr, body: Bytes, deadline: Instant, tally: Arc<Mutex<Tally>>) {
    let mut http = None;
    while Instant::now() < deadline {
        if http.is_none() {
            http = Http::connect(addr).await.ok();
        }
        let Some(conn) = http.as_mut() else {
            *lock(&tally).rest_status.entry(0).or_default() += 1;
            tokio::time::sleep(Duration::from_millis(100)).await;
            continue;
        };
        let sent = Instant::now();
        let status = match conn.post_json("/v1/edit", body.clone()).await {
            Ok((status, _)) => status,
            Err(_) => {
                http = None;
                0
            }
        };
        {
            let mut t = lock(&tally);
            t.rest_latency.push(sent.elapsed());
            *t.rest_status.entry(status).or_default() += 1;
        }
        if status == 503 {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    }
}

/// Prints the report of one run, labelled.
pub fn print_report(label: &str, r: &MixReport, mix: &Mix) {
    let t = &r.tally;
    let secs = r.elapsed.as_secs_f64().max(1e-9);
    println!("== {label}: {} sessions x {} edits/s ({}-frame takes{}), {} REST clients ({} frames), {:.1} s",
        mix.sessions, mix.edit_rate, mix.take_frames, if mix.binary { ", binary frames" } else { "" }, mix.rest, mix.rest_frames, secs);
    println!("  sessions: opened {} refused {:?} failed {} lost {} | open {}", r.opened, r.refused, r.failed.len(), r.lost,
        r.open_latency.summary());
    if let Some(first) = r.failed.first() {
        println!("  first failure: {first}");
    }
    println!("  edits: sent {} done {} folded {} busy {} errors {:?} unanswered {} windows {}",
        t.edits_sent, t.dones, t.folded, t.busy, t.errors, r.unanswered, t.windows);
    println!("  edit-to-last-window: {}", t.ws_latency.summary());
    println!("  REST /v1/edit: {:.1} req/s ok, statuses {:?}, {}", t.rest_ok() as f64 / secs, t.rest_status, t.rest_latency.summary());
    println!("  server: before {} | peak rss {:.1} MiB fds {} threads {} | after {}", r.before,
        crate::server::mib(r.peak.rss_kib), r.peak.fds, r.peak.threads, r.after);
    println!("  server pipeline: {}; server CPU {:.1} s over {:.1} s wall", r.inference, r.after.cpu_secs - r.before.cpu_secs, secs);
    println!("  machine load average: {} at start, {} at end", r.loadavg[0], r.loadavg[1]);
}
