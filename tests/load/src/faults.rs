//! Fault scenarios, each on a fresh server: clients that vanish mid-stream, half-open and idle
//! sockets, slow readers, SIGTERM with sessions open, and a missing or corrupt bundle at start.
//! Each prints its figures and a PASS / FAIL line.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use facedit_proto::{ClientMessage, ModelInfo};
use futures::{SinkExt, StreamExt};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::task::JoinSet;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::MaybeTlsStream;

use crate::http::Http;
use crate::load::{self, Mix};
use crate::server::{mib, ServerOpts, Target};
use crate::session::{self, Connect, Drag, Ws};
use crate::tally::Tally;

/// Every scenario name, in the order they run.
pub const ALL: &[&str] = &["vanish", "half-open", "slow-readers", "sigterm", "bundle", "heavy-edit"];

/// Runs the named scenarios; true when every one passed.
pub async fn run(opts: &ServerOpts, only: &[String]) -> anyhow::Result<bool> {
    let mut all_pass = true;
    for name in only {
        let pass = match name.as_str() {
            "vanish" => vanish(opts).await?,
            "half-open" => half_open(opts).await?,
            "slow-readers" => slow_readers(opts).await?,
            "sigterm" => sigterm(opts).await?,
            "bundle" => bundle(opts).await?,
            "heavy-edit" => heavy_edit(opts).await?,
            other => anyhow::bail!("unknown scenario {other:?}; known: {ALL:?}"),
        };
        println!("{} {name}", if pass { "PASS" } else { "FAIL" });
        all_pass &= pass;
    }
    Ok(all_pass)
}

/// Sum of the samples of metric `name` in the server's `/metrics`.
async fn metric(addr: std::net::SocketAddr, name: &str) -> Option<f64> {
    let mut http = Http::connect(addr).await.ok()?;
    let (_, body) = http.get("/metrics").await.ok()?;
    let text = String::from_utf8_lossy(&body).into_owned();
    let values = text.lines().filter(|l| l.starts_with(name)).filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok());
    Some(values.sum())
}

/// Opens `n` sessions on `take_frames`-frame takes (Err on the first that does not open).
async fn open_n(target: &Target, info: &ModelInfo, n: usize, take_frames: usize) -> anyhow::Result<Vec<Box<Ws>>> {
    let anim = load::take(info, take_frames);
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        match session::connect(target.addr).await {
            Connect::Open(mut ws) => {
                session::open(&mut ws, &anim, Duration::from_secs(30)).await.map_err(|e| anyhow::anyhow!("session {i}: {e}"))?;
                out.push(ws);
            }
            Connect::Refused(s) => anyhow::bail!("session {i} refused with {s}"),
            Connect::Failed(e) => anyhow::bail!("session {i}: {e}"),
        }
    }
    Ok(out)
}

/// One fresh session does one edit and gets its `done`: the server still serves editors.
async fn healthy_edit(target: &Target, info: &ModelInfo) -> Result<Duration, String> {
    let mut ws = match session::connect(target.addr).await {
        Connect::Open(ws) => ws,
        Connect::Refused(s) => return Err(format!("refused {s}")),
        Connect::Failed(e) => return Err(e),
    };
    session::open(&mut ws, &load::take(info, 600), Duration::from_secs(10)).await?;
    let drag = Drag { control: info.controls[0].id.clone(), range: info.controls[0].typical_range, frames: 600, per_sec: 1.0 };
    let start = Instant::now();
    session::send(&mut ws, &ClientMessage::Edit { seq: 1, ops: vec![drag.op(1)], locks: None }).await?;
    let wait = async {
        loop {
            if let facedit_proto::ServerMessage::Done { .. } = session::next_json(&mut ws).await? {
                return Ok::<_, String>(start.elapsed());
            }
        }
    };
    let took = tokio::time::timeout(Duration::from_secs(10), wait).await.map_err(|_| "no done in 10 s".to_owned())??;
    let _ = ws.close().await;
    Ok(took)
}

/// Waits up to `limit` for `facedit_active_sessions` to reach `want`; returns the last value.
async fn wait_sessions(addr: std::net::SocketAddr, want: f64, limit: Duration) -> f64 {
    let start = Instant::now();
    loop {
        let now = metric(addr, "facedit_active_sessions").await.unwrap_or(f64::NAN);
        if now == want || start.elapsed() > limit {
            return now;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// 32 sessions send edits for 1 s without reading, then vanish: half by RST (linger 0), half by
/// FIN without a Close frame. The server must notice, free their slots and fds, and keep serving.
async fn vanish(opts: &ServerOpts) -> anyhow::Result<bool> {
    let target = Target::start(opts, &[]).await?;
    let info = load::model_info(&target).await?;
    healthy_edit(&target, &info).await.map_err(|e| anyhow::anyhow!(e))?;
    let base = target.stats();
    let mut socks = open_n(&target, &info, 32, 600).await?;
    let drag = load::drag(&info, &Mix { sessions: 0, rest: 0, edit_rate: 30.0, take_frames: 600, rest_frames: 0, binary: false })?;
    for i in 0..30u64 {
        for ws in socks.iter_mut() {
            let _ = session::send(ws, &ClientMessage::Edit { seq: i, ops: vec![drag.op(i)], locks: None }).await;
        }
        tokio::time::sleep(Duration::from_millis(33)).await;
    }
    let during = target.stats();
    for (i, ws) in socks.into_iter().enumerate() {
        if let MaybeTlsStream::Plain(tcp) = ws.get_ref() {
            if i % 2 == 0 {
                tcp.set_zero_linger()?;
            }
        }
        drop(ws);
    }
    let sessions_left = wait_sessions(target.addr, 0.0, Duration::from_secs(10)).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = target.stats();
    let fresh = healthy_edit(&target, &info).await;
    println!("vanish: 32 sessions mid-stream (16 RST, 16 FIN without Close)");
    println!("  before {base}\n  during {during}\n  after {after}\n  active_sessions after: {sessions_left}; fresh session edit: {fresh:?}");
    let pass = sessions_left == 0.0 && after.fds <= base.fds + 2 && fresh.is_ok();
    target.stop().await;
    Ok(pass)
}

/// 64 connections that send half a request line and stall, plus as many upgraded sessions as the
/// limit allows that never send `open`: the server must keep serving REST, close the stalled
/// requests after its header-read timeout (5 s here), and free everything when they go.
async fn half_open(opts: &ServerOpts) -> anyhow::Result<bool> {
    let target = Target::start(opts, &["--max-sessions", "16", "--header-read-timeout-secs", "5"]).await?;
    let info = load::model_info(&target).await?;
    let base = target.stats();
    let mut stalled = Vec::new();
    for _ in 0..64 {
        let mut tcp = TcpStream::connect(target.addr).await?;
        tcp.write_all(b"POST /v1/edit HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\nContent-Le").await?;
        stalled.push(tcp);
    }
    let mut idle = Vec::new();
    for _ in 0..16 {
        if let Connect::Open(ws) = session::connect(target.addr).await {
            idle.push(ws);
        }
    }
    let during = target.stats();
    let rest = rest_probe(&target).await;
    let seventeenth = healthy_edit(&target, &info).await;
    tokio::time::sleep(HALF_OPEN_WAIT).await;
    let closed_by_server = count_closed(&mut stalled).await;
    let stalled_count = stalled.len();
    let later = target.stats();
    drop(stalled);
    drop(idle);
    let sessions_left = wait_sessions(target.addr, 0.0, Duration::from_secs(10)).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = target.stats();
    let fresh = healthy_edit(&target, &info).await;
    println!("half-open: 64 stalled half-sent requests + 16 upgraded sessions that never send open (limit 16)");
    println!("  before {base}\n  during {during}\n  +{} s  {later}\n  after  {after}", HALF_OPEN_WAIT.as_secs());
    println!("  REST /v1/model while held: {rest:?}; a 17th session: {seventeenth:?}");
    println!(
        "  stalled requests closed by the server within {} s: {closed_by_server}/64; active_sessions after: {sessions_left}; fresh edit: {fresh:?}",
        HALF_OPEN_WAIT.as_secs()
    );
    let pass = rest.is_ok() && closed_by_server == stalled_count && sessions_left == 0.0 && after.fds <= base.fds + 2 && fresh.is_ok();
    target.stop().await;
    Ok(pass)
}

/// How long `half_open` holds its sockets: past the 5 s header-read timeout it sets.
const HALF_OPEN_WAIT: Duration = Duration::from_secs(12);

/// Times one `GET /v1/model` on a fresh connection.
async fn rest_probe(target: &Target) -> Result<Duration, String> {
    let start = Instant::now();
    let mut http = Http::connect(target.addr).await.map_err(|e| e.to_string())?;
    match http.get("/v1/model").await {
        Ok((200, _)) => Ok(start.elapsed()),
        Ok((s, _)) => Err(format!("status {s}")),
        Err(e) => Err(e.to_string()),
    }
}

/// How many of `socks` the peer has closed (a read returns 0 or fails at once).
async fn count_closed(socks: &mut [TcpStream]) -> usize {
    let mut closed = 0;
    for s in socks.iter_mut() {
        let mut buf = [0u8; 512];
        match tokio::time::timeout(Duration::from_millis(20), s.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => closed += 1,
            Ok(Ok(_)) => closed += 1, // the server answered (e.g. 408) and will close
            Err(_) => {}
        }
    }
    closed
}

/// 8 sessions on 3600-frame takes send whole-take edits at 30/s but read only 5 messages a
/// second: the server must block on them (TCP backpressure) rather than buffer without bound.
async fn slow_readers(opts: &ServerOpts) -> anyhow::Result<bool> {
    let target = Target::start(opts, &[]).await?;
    let info = load::model_info(&target).await?;
    let base = target.stats();
    let socks = open_n(&target, &info, 8, 3600).await?;
    let opened = target.stats();
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut tasks = JoinSet::new();
    for ws in socks {
        tasks.spawn(slow_reader(ws, info.controls[0].id.clone(), deadline));
    }
    let mut samples = Vec::new();
    while Instant::now() < deadline {
        tokio::time::sleep(Duration::from_secs(5)).await;
        samples.push(target.stats());
    }
    let probe = healthy_edit(&target, &info).await;
    let mut read = 0;
    while let Some(n) = tasks.join_next().await {
        read += n.unwrap_or(0);
    }
    let _ = wait_sessions(target.addr, 0.0, Duration::from_secs(10)).await;
    let after = target.stats();
    println!("slow-readers: 8 sessions x 3600 frames, whole-take edits at 30/s, reading 5 msg/s, 30 s");
    println!("  before {base}\n  opened {opened}");
    for (i, s) in samples.iter().enumerate() {
        println!("  t={:>2}s {s}", 5 * (i + 1));
    }
    println!("  messages read by the slow clients: {read}; a normal editor meanwhile: {probe:?}\n  after {after}");
    let rss: Vec<u64> = samples.iter().map(|s| s.rss_kib).collect();
    let bounded = match (rss.get(1), rss.last()) {
        (Some(&early), Some(&last)) => last <= early + early / 10 + 16 * 1024,
        _ => false,
    };
    println!("  rss from t=10 s to the end: {:.1} -> {:.1} MiB (bounded: {bounded})",
        mib(rss.get(1).copied().unwrap_or(0)), mib(rss.last().copied().unwrap_or(0)));
    target.stop().await;
    Ok(bounded && probe.is_ok())
}

/// Writes whole-take edits at 30/s (a write that blocks 1 s stops the writing) and reads one
/// message every 200 ms until `deadline`; returns the messages read.
async fn slow_reader(ws: Box<Ws>, control: String, deadline: Instant) -> usize {
    let (mut sink, mut stream) = ws.split();
    let writer = tokio::spawn(async move {
        let mut seq = 0u64;
        while Instant::now() < deadline {
            seq += 1;
            let op = facedit_proto::EditOp::Offset { control: control.clone(), start: 0, end: 3600,
                amount: if seq & 1 == 0 { 0.01 } else { -0.01 }, ramp: 0 };
            let Ok(text) = serde_json::to_string(&ClientMessage::Edit { seq, ops: vec![op], locks: None }) else { break };
            match tokio::time::timeout(Duration::from_secs(1), sink.send(Message::text(text))).await {
                Ok(Ok(())) => tokio::time::sleep(Duration::from_millis(33)).await,
                _ => break,
            }
        }
        sink
    });
    let mut read = 0;
    while Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(200)).await;
        match tokio::time::timeout(Duration::from_millis(50), stream.next()).await {
            Ok(Some(Ok(_))) => read += 1,
            Ok(_) => break,
            Err(_) => {}
        }
    }
    drop(stream);
    drop(writer.await);
    read
}

/// 16 sessions dragging and one long `/v1/clean` in flight when SIGTERM arrives: every session
/// must get Close 1001, the request its answer, and the process must exit 0.
async fn sigterm(opts: &ServerOpts) -> anyhow::Result<bool> {
    let mut target = Target::start(opts, &[]).await?;
    let info = load::model_info(&target).await?;
    let socks = open_n(&target, &info, 16, 600).await?;
    let mix = Mix { sessions: 16, rest: 0, edit_rate: 30.0, take_frames: 600, rest_frames: 0, binary: false };
    let tally = Arc::new(Mutex::new(Tally::default()));
    let mut tasks = JoinSet::new();
    for ws in socks {
        let drag = load::drag(&info, &mix)?;
        tasks.spawn(session::drive(ws, drag, Instant::now() + Duration::from_secs(60), tally.clone()));
    }
    let body = hyper::body::Bytes::from(serde_json::to_vec(&load::take(&info, 7200))?);
    let mut http = Http::connect(target.addr).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let clean = tokio::spawn(async move { http.post_json("/v1/clean", body).await.map(|(s, _)| s).map_err(|e| e.to_string()) });
    tokio::time::sleep(Duration::from_secs(2)).await;
    let signalled = Instant::now();
    target.sigterm()?;
    let mut codes = std::collections::BTreeMap::<String, usize>::new();
    let mut unanswered = 0;
    while let Some(ended) = tasks.join_next().await {
        let ended = ended.unwrap_or_default();
        *codes.entry(format!("{:?}", ended.close_code)).or_default() += 1;
        unanswered += ended.unanswered;
    }
    let closed_in = signalled.elapsed();
    let clean_status = clean.await.unwrap_or_else(|e| Err(e.to_string()));
    let exit = target.wait_exit(Duration::from_secs(30)).await;
    let exited_in = signalled.elapsed();
    let t = session::lock(&tally).clone();
    println!("sigterm: 16 sessions dragging at 30 edits/s + one 7200-frame /v1/clean in flight");
    println!("  close codes: {codes:?} (all within {:.2} s); edits sent {} done {} folded {} unanswered at close {unanswered}",
        closed_in.as_secs_f64(), t.edits_sent, t.dones, t.folded);
    println!("  in-flight /v1/clean: {clean_status:?}; exit {exit:?} after {:.2} s", exited_in.as_secs_f64());
    let all_1001 = codes.len() == 1 && codes.contains_key("Some(1001)");
    Ok(all_1001 && exit.is_some_and(|s| s.success()) && clean_status == Ok(200))
}

/// A missing bundle, a truncated bundle.json and a corrupted ONNX file: each start must exit
/// non-zero with a message naming the problem.
async fn bundle(opts: &ServerOpts) -> anyhow::Result<bool> {
    let scratch = PathBuf::from("target/load-scratch");
    let cases = [
        ("missing", PathBuf::from("target/load-scratch/no-such-bundle")),
        ("truncated bundle.json", corrupt_copy(&opts.bundle, &scratch.join("truncated"), "bundle.json")?),
        ("corrupt onnx", corrupt_copy(&opts.bundle, &scratch.join("corrupt-onnx"), "lower_face.onnx")?),
    ];
    let mut pass = true;
    for (name, dir) in cases {
        let o = ServerOpts { bundle: dir, ..opts.clone() };
        let (child, _) = crate::server::spawn(&o, &[], Stdio::piped())?;
        let start = Instant::now();
        let out = tokio::time::timeout(Duration::from_secs(120), child.wait_with_output()).await;
        let took = start.elapsed().as_secs_f64();
        let Ok(Ok(out)) = out else {
            println!("bundle {name}: did not exit within 120 s");
            pass = false;
            continue;
        };
        let stderr = String::from_utf8_lossy(&out.stderr);
        let last = error_summary(&stderr);
        println!("bundle {name}: exit {:?} after {took:.2} s; error: {last}", out.status.code());
        pass &= !out.status.success() && !last.is_empty();
    }
    Ok(pass)
}

/// The `Error:` line and its causes from a failed start's stderr, on one line (no backtrace).
fn error_summary(stderr: &str) -> String {
    let Some(at) = stderr.find("Error: ") else {
        return stderr.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").to_owned();
    };
    let text = &stderr[at..];
    let text = text.split("Stack backtrace:").next().unwrap_or(text);
    let joined = text.split_whitespace().collect::<Vec<_>>().join(" ");
    joined.chars().take(400).collect()
}

/// Copies the bundle to `to` and damages `file` there: JSON is cut in half, ONNX has bytes flipped.
fn corrupt_copy(from: &Path, to: &Path, file: &str) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(to)?;
    for entry in std::fs::read_dir(from).with_context(|| format!("reading {}", from.display()))? {
        let entry = entry?;
        if entry.file_type()?.is_file() {
            std::fs::copy(entry.path(), to.join(entry.file_name()))?;
        }
    }
    let path = to.join(file);
    let mut bytes = std::fs::read(&path)?;
    if file.ends_with(".json") {
        bytes.truncate(bytes.len() / 2);
    } else {
        let mid = bytes.len() / 2;
        for b in bytes.iter_mut().skip(mid).take(4096) {
            *b ^= 0x5a;
        }
    }
    std::fs::write(&path, bytes)?;
    Ok(to.to_path_buf())
}

/// One `/v1/edit` within every limit (a 20000-frame take, 1000 `smooth` ops of radius 20000 over
/// the whole take, ~11 MiB): how long it holds an inference slot after its request timed out.
async fn heavy_edit(opts: &ServerOpts) -> anyhow::Result<bool> {
    let target = Target::start(opts, &[]).await?;
    let info = load::model_info(&target).await?;
    let n = 20_000;
    let op = facedit_proto::EditOp::Smooth { control: info.controls[0].id.clone(), start: 0, end: n, radius: n, ramp: 0 };
    let req = facedit_proto::EditRequest { animation: Some(load::take(&info, n)), edits: vec![op; 1000], ..Default::default() };
    let body = hyper::body::Bytes::from(serde_json::to_vec(&req)?);
    let before = crate::metrics::inference(target.addr).await.get("edit").copied().unwrap_or_default();
    let mut http = Http::connect(target.addr).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    let start = Instant::now();
    let status = http.post_json("/v1/edit", body.clone()).await.map(|(s, _)| s).map_err(|e| e.to_string());
    let answered = start.elapsed();
    let mut held = None;
    while start.elapsed() < Duration::from_secs(300) {
        let now = crate::metrics::inference(target.addr).await.get("edit").copied().unwrap_or_default();
        if now.1 > before.1 {
            held = Some(now.0 - before.0);
            break;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    println!("heavy-edit: 1000 smooth ops (radius {n}) on a {n}-frame take, {:.1} MiB body", body.len() as f64 / 1048576.0);
    println!("  answer {status:?} after {:.1} s; the inference slot was held {held:?} s", answered.as_secs_f64());
    target.stop().await;
    // Passes when the work stops with its answer (the slot is not held past the request timeout).
    Ok(held.is_some_and(|h| h <= answered.as_secs_f64() + 1.0))
}
