//! Throughput figures: batch `/v1/clean` frames per second on one inference slot (one core) on
//! long takes, and server memory per open session against take length.

use std::time::{Duration, Instant};

use hyper::body::Bytes;

use crate::http::Http;
use crate::load;
use crate::server::{mib, ServerOpts, Target};
use crate::session::{self, Connect};

/// Flags that let one request carry a long take and run on one slot.
const LONG_TAKES: &[&str] = &["--max-body-bytes", "268435456", "--max-frames", "1000000", "--request-timeout-secs", "600"];

/// Sum of `facedit_inference_duration_seconds_sum` lines for `op`.
async fn inference_secs(http: &mut Http, op: &str) -> f64 {
    let Ok((_, body)) = http.get("/metrics").await else { return f64::NAN };
    let text = String::from_utf8_lossy(&body).into_owned();
    let label = format!("op=\"{op}\"");
    text.lines()
        .filter(|l| l.starts_with("facedit_inference_duration_seconds_sum") && l.contains(&label))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// `/v1/clean` on takes of each length in `frames`, `repeat` times each, one inference slot.
pub async fn clean(opts: &ServerOpts, frames: &[usize], repeat: usize) -> anyhow::Result<()> {
    let mut args = LONG_TAKES.to_vec();
    args.extend(["--inference-concurrency", "1"]);
    let target = Target::start(opts, &args).await?;
    let info = load::model_info(&target).await?;
    let mut http = Http::connect(target.addr).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    println!("clean: one inference slot (--inference-concurrency 1), 60 fps takes, {} channels", info.channels.len());
    for &n in frames {
        let body = Bytes::from(serde_json::to_vec(&load::take(&info, n))?);
        let mut walls = Vec::new();
        let mut infer = Vec::new();
        let mut cpu = Vec::new();
        for _ in 0..repeat {
            let before = inference_secs(&mut http, "clean").await;
            let cpu_before = target.stats().cpu_secs;
            let start = Instant::now();
            let (status, _) = http.post_json("/v1/clean", body.clone()).await.map_err(|e| anyhow::anyhow!("{e}"))?;
            walls.push(start.elapsed().as_secs_f64());
            anyhow::ensure!(status == 200, "/v1/clean answered {status}");
            infer.push(inference_secs(&mut http, "clean").await - before);
            cpu.push(target.stats().cpu_secs - cpu_before);
        }
        cpu.sort_by(f64::total_cmp);
        walls.sort_by(f64::total_cmp);
        infer.sort_by(f64::total_cmp);
        let (wall, inf) = (walls[walls.len() / 2], infer[infer.len() / 2]);
        let cpu = cpu[cpu.len() / 2];
        println!("  {n:>7} frames ({:.1} MiB JSON): wall {wall:.3} s = {:.0} frames/s; pipeline {inf:.3} s = {:.0} frames/s in the slot; \
            server CPU {cpu:.2} s = {:.0} frames per CPU-second (medians of {repeat}); {}",
            body.len() as f64 / 1048576.0, n as f64 / wall, n as f64 / inf, n as f64 / cpu.max(1e-9), target.stats());
    }
    target.stop().await;
    Ok(())
}

/// For each take length, a fresh server, `k` sessions opened on it: RSS growth per session.
pub async fn session_memory(opts: &ServerOpts, lengths: &[usize], k: usize) -> anyhow::Result<()> {
    println!("session memory: {k} sessions opened per take length, fresh server each, RSS after open minus before");
    for &n in lengths {
        let target = Target::start(opts, LONG_TAKES).await?;
        let info = load::model_info(&target).await?;
        let anim = load::take(&info, n);
        // One open-and-close first, so allocator pools and plans for this length exist already.
        if let Err(err) = open_one(&target, &anim).await {
            println!("  {n:>6} frames: cannot open a session: {err}");
            target.stop().await;
            continue;
        }
        tokio::time::sleep(Duration::from_millis(300)).await;
        let before = target.stats();
        let mut held = Vec::new();
        for _ in 0..k {
            held.push(open_one(&target, &anim).await?);
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        let after = target.stats();
        let per = (after.rss_kib.saturating_sub(before.rss_kib)) as f64 / k as f64;
        let raw = (n * info.channels.len() * 4) as f64 / 1024.0;
        println!("  {n:>6} frames: rss {:.1} -> {:.1} MiB, {:.0} KiB per session ({:.1}x the take's f32 weights, {raw:.0} KiB)",
            mib(before.rss_kib), mib(after.rss_kib), per, per / raw);
        // Then one edit changing every frame's mouth (one cluster spanning the take): what an
        // edited session holds besides (its cluster's delta, network passes and baselines).
        let control = info.controls.first().map(|c| c.id.clone()).unwrap_or_default();
        for ws in &mut held {
            edit_end_to_end(ws, &control, n).await?;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        let edited = target.stats();
        let per_edited = (edited.rss_kib.saturating_sub(before.rss_kib)) as f64 / k as f64;
        println!("  {n:>6} frames, edited end to end: rss {:.1} MiB, {:.0} KiB per session ({:.2} KiB per frame)",
            mib(edited.rss_kib), per_edited, per_edited / n as f64);
        drop(held);
        target.stop().await;
    }
    Ok(())
}

/// Scales `control` by 1.2 over the whole take and waits for the edit's `done`.
async fn edit_end_to_end(ws: &mut session::Ws, control: &str, frames: usize) -> anyhow::Result<()> {
    let op = facedit_proto::EditOp::Scale { control: control.to_owned(), start: 0, end: frames, factor: 1.2, ramp: 0 };
    let msg = facedit_proto::ClientMessage::Edit { seq: 1, ops: vec![op], locks: None };
    session::send(ws, &msg).await.map_err(|e| anyhow::anyhow!(e))?;
    let done = async {
        loop {
            match session::next_json(ws).await? {
                facedit_proto::ServerMessage::Done { .. } => return Ok(()),
                facedit_proto::ServerMessage::Error { error, .. } => return Err(format!("edit refused: {}", error.message)),
                _ => {}
            }
        }
    };
    tokio::time::timeout(Duration::from_secs(120), done).await.map_err(|_| anyhow::anyhow!("no done in 120 s"))?.map_err(|e| anyhow::anyhow!(e))
}

async fn open_one(target: &Target, anim: &facedit_proto::Animation) -> anyhow::Result<Box<session::Ws>> {
    let Connect::Open(mut ws) = session::connect(target.addr).await else { anyhow::bail!("cannot connect") };
    session::open(&mut ws, anim, Duration::from_secs(60)).await.map_err(|e| anyhow::anyhow!(e))?;
    Ok(ws)
}
