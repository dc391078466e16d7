//! The server's own view from `/metrics`: time spent in the pipeline by operation, so a report
//! can say what a latency is made of (queueing for a slot vs. inference itself).

use std::collections::BTreeMap;
use std::net::SocketAddr;

use crate::http::Http;

/// `op` → (seconds in the pipeline, calls), from `facedit_inference_duration_seconds`.
pub type Inference = BTreeMap<String, (f64, f64)>;

/// Scrapes `/metrics` (empty when it cannot).
pub async fn inference(addr: SocketAddr) -> Inference {
    let mut out = Inference::new();
    let Ok(mut http) = Http::connect(addr).await else { return out };
    let Ok((200, body)) = http.get("/metrics").await else { return out };
    for line in String::from_utf8_lossy(&body).lines() {
        let Some(rest) = line.strip_prefix("facedit_inference_duration_seconds_") else { continue };
        let (Some(op), Some(value)) = (label(rest, "op"), rest.rsplit(' ').next().and_then(|v| v.parse::<f64>().ok())) else { continue };
        let entry = out.entry(op).or_default();
        if rest.starts_with("sum") {
            entry.0 += value;
        } else if rest.starts_with("count") {
            entry.1 += value;
        }
    }
    out
}

fn label(line: &str, name: &str) -> Option<String> {
    let start = line.find(&format!("{name}=\""))? + name.len() + 2;
    let end = line[start..].find('"')? + start;
    Some(line[start..end].to_owned())
}

/// `op: n calls, mean x ms, busy y s` for each op that ran between `before` and `after`, with
/// the pipeline's share of `slots` inference slots over `secs`.
pub fn describe(before: &Inference, after: &Inference, secs: f64, slots: usize) -> String {
    let mut parts = Vec::new();
    let mut busy = 0.0;
    for (op, (sum, count)) in after {
        let (s0, c0) = before.get(op).copied().unwrap_or_default();
        let (ds, dc) = (sum - s0, count - c0);
        if dc > 0.0 {
            busy += ds;
            parts.push(format!("{op} {dc:.0} calls mean {:.1} ms", 1e3 * ds / dc));
        }
    }
    let util = 100.0 * busy / (secs * slots as f64).max(1e-9);
    format!("{}; pipeline busy {busy:.1} s = {util:.0}% of {slots} slots", parts.join(", "))
}
