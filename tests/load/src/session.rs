//! One WebSocket editing session as a user dragging a control: `open`, then `edit` messages at a
//! fixed rate (30 per second by default), each timed from its send to the `done` that covers it
//! (its own, or a later one that lists it as folded): the edit-to-last-window latency.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use facedit_proto::{self as wire, ClientMessage, EditOp, ServerMessage, SessionOptions};
use futures::{SinkExt, StreamExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::{self, Message};
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

use crate::tally::Tally;

/// A client WebSocket.
pub type Ws = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// What connecting gave.
pub enum Connect {
    Open(Box<Ws>),
    /// The upgrade was answered with this HTTP status (503: session limit, shedding).
    Refused(u16),
    Failed(String),
}

/// Upgrades to a session on `/v1/session`.
pub async fn connect(addr: SocketAddr) -> Connect {
    match tokio_tungstenite::connect_async(format!("ws://{addr}/v1/session")).await {
        Ok((ws, _)) => Connect::Open(Box::new(ws)),
        Err(tungstenite::Error::Http(res)) => Connect::Refused(res.status().as_u16()),
        Err(err) => Connect::Failed(err.to_string()),
    }
}

/// Sends `open` with `anim` and waits for `opened` (at most `limit`).
pub async fn open(ws: &mut Ws, anim: &wire::Animation, limit: Duration) -> Result<Duration, String> {
    open_with(ws, anim, SessionOptions::default(), limit).await
}

/// [`open`] with session options (binary frames, window size, mode).
pub async fn open_with(ws: &mut Ws, anim: &wire::Animation, options: SessionOptions, limit: Duration)
    -> Result<Duration, String>
{
    let start = Instant::now();
    let msg = ClientMessage::Open { animation: Some(anim.clone()), animation_csv: None, options };
    send(ws, &msg).await?;
    let wait = async {
        loop {
            match next_json(ws).await? {
                ServerMessage::Opened { .. } => return Ok(start.elapsed()),
                ServerMessage::Error { error, .. } => return Err(format!("open refused: {:?} {}", error.code, error.message)),
                _ => continue,
            }
        }
    };
    tokio::time::timeout(limit, wait).await.map_err(|_| "no opened in time".to_owned())?
}

/// Serialises and sends one client message.
pub async fn send(ws: &mut Ws, msg: &ClientMessage) -> Result<(), String> {
    let text = serde_json::to_string(msg).map_err(|e| e.to_string())?;
    ws.send(Message::text(text)).await.map_err(|e| e.to_string())
}

/// The next JSON server message (binary and control frames skipped); Err when the socket ends.
pub async fn next_json(ws: &mut Ws) -> Result<ServerMessage, String> {
    loop {
        match ws.next().await {
            Some(Ok(Message::Text(t))) => return serde_json::from_str(t.as_str()).map_err(|e| e.to_string()),
            Some(Ok(Message::Close(frame))) => return Err(format!("closed {:?}", frame.map(|f| u16::from(f.code)))),
            Some(Ok(_)) => continue,
            Some(Err(e)) => return Err(e.to_string()),
            None => return Err("socket ended".into()),
        }
    }
}

/// The drag a session performs: `control` set over a 16-frame range that moves by one frame per
/// edit, to a value swinging through `range`.
#[derive(Debug, Clone)]
pub struct Drag {
    pub control: String,
    pub range: [f32; 2],
    pub frames: usize,
    pub per_sec: f64,
}

impl Drag {
    /// Edit number `i` of the drag.
    pub fn op(&self, i: u64) -> EditOp {
        let width = 16.min(self.frames);
        let span = (self.frames - width).max(1);
        let start = (i as usize * 3) % span;
        let phase = (i as f32 * 0.2).sin() * 0.5 + 0.5;
        let value = self.range[0] + phase * (self.range[1] - self.range[0]);
        EditOp::Set { control: self.control.clone(), start, end: start + width, value: Some(value), values: None, ramp: 4 }
    }
}

/// How a driven session ended.
#[derive(Debug, Clone, Default)]
pub struct Ended {
    /// The server's Close code, when it sent one.
    pub close_code: Option<u16>,
    /// The socket broke or closed before the deadline (without a Close 1001 from shutdown).
    pub lost: bool,
    /// Edits sent that got no `done`, `busy` or `error`.
    pub unanswered: usize,
}

/// Drags until `deadline` (or until the server closes), recording into `tally`; then waits up to
/// 2 s for outstanding answers and closes.
pub async fn drive(mut ws: Box<Ws>, drag: Drag, deadline: Instant, tally: Arc<Mutex<Tally>>) -> Ended {
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / drag.per_sec));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut pending: HashMap<u64, Instant> = HashMap::new();
    let mut seq = 0u64;
    let end = tokio::time::Instant::from_std(deadline);
    let mut ended = Ended::default();
    loop {
        tokio::select! {
            _ = tokio::time::sleep_until(end) => break,
            _ = tick.tick() => {
                seq += 1;
                let msg = ClientMessage::Edit { seq, ops: vec![drag.op(seq)], locks: None };
                if send(&mut ws, &msg).await.is_err() { ended.lost = true; break; }
                pending.insert(seq, Instant::now());
                lock(&tally).edits_sent += 1;
            }
            msg = ws.next() => if !on_message(msg, &mut pending, &tally, &mut ended) { break },
        }
    }
    if !ended.lost && ended.close_code.is_none() {
        let drain = async {
            while !pending.is_empty() && on_message(ws.next().await, &mut pending, &tally, &mut ended) {}
        };
        let _ = tokio::time::timeout(Duration::from_secs(2), drain).await;
        let _ = ws.close().await;
    }
    ended.unanswered = pending.len();
    ended
}

/// Handles one incoming frame; false when the socket is done.
fn on_message(msg: Option<Result<Message, tungstenite::Error>>, pending: &mut HashMap<u64, Instant>,
    tally: &Arc<Mutex<Tally>>, ended: &mut Ended) -> bool
{
    match msg {
        Some(Ok(Message::Text(t))) => {
            match serde_json::from_str::<ServerMessage>(t.as_str()) {
                Ok(m) => on_server(m, pending, &mut lock(tally)),
                Err(_) => lock(tally).count_error("unparsable"),
            }
            true
        }
        Some(Ok(Message::Binary(_))) => {
            lock(tally).windows += 1;
            true
        }
        Some(Ok(Message::Ping(_) | Message::Pong(_) | Message::Frame(_))) => true,
        Some(Ok(Message::Close(frame))) => {
            ended.close_code = frame.map(|f| u16::from(f.code));
            ended.lost = ended.close_code != Some(1001);
            false
        }
        Some(Err(_)) | None => {
            ended.lost = true;
            false
        }
    }
}

fn on_server(msg: ServerMessage, pending: &mut HashMap<u64, Instant>, tally: &mut Tally) {
    match msg {
        ServerMessage::Frames { .. } => tally.windows += 1,
        ServerMessage::Done { seq, folded, .. } => {
            tally.dones += 1;
            tally.folded += folded.len() as u64;
            for s in folded.iter().copied().chain([seq]) {
                if let Some(sent) = pending.remove(&s) {
                    tally.ws_latency.push(sent.elapsed());
                }
            }
        }
        ServerMessage::Busy { seq, .. } => {
            tally.busy += 1;
            pending.remove(&seq);
        }
        ServerMessage::Error { seq, error } => {
            tally.count_error(&format!("{:?}", error.code));
            if let Some(s) = seq {
                pending.remove(&s);
            }
        }
        ServerMessage::Opened { .. } | ServerMessage::Exported { .. } => {}
    }
}

/// Locks the tally (a poisoned lock only means another client panicked; keep counting).
pub fn lock(tally: &Arc<Mutex<Tally>>) -> std::sync::MutexGuard<'_, Tally> {
    tally.lock().unwrap_or_else(|p| p.into_inner())
}
