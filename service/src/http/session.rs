//! The WebSocket editing session at `/v1/session` (messages in `facedit_proto::ws`).
//!
//! One task per connection runs `session`: it waits for `open`, then handles `edit` and
//! `export` in order. Edits that arrive while one is being computed wait in the socket; when the
//! loop comes back it reads every edit already there, stages them all (cheap) and computes once
//! (inference), so a burst is folded and the server never falls behind without bound. Session
//! state lives in this task alone, so any replica can serve any new session. On shutdown the
//! session sends Close 1001; `run` waits for it through the `TaskTracker`.

use std::collections::VecDeque;
use std::time::Duration;

use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{close_code, CloseFrame, Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::Response;
use facedit_proto::{self as wire, BinaryFrames, ClientMessage, ServerMessage};
use futures::FutureExt;
use tokio::sync::OwnedSemaphorePermit;
use tracing::{info, warn, Instrument};

use super::convert;
use super::error::AppError;
use super::extract::{animation_source, parse_json_document};
use crate::pipeline::edit::Mode;
use crate::pipeline::engine::Engine;
use crate::pipeline::livelink;
use crate::pipeline::session::{EditSession, FrameWindow};
use super::rate::TokenBucket;
use crate::script;
use crate::AppState;

/// How long a client is asked to wait after `busy`.
const RETRY_AFTER_MS: u64 = 100;

/// `GET /v1/session`: upgrades to a WebSocket, within the open-session limit.
pub async fn open_session(
    State(state): State<AppState>,
    _: super::extract::Query<wire::SessionParams>,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, AppError> {
    // A plain GET (no upgrade headers) gets our JSON error, not axum's text/plain rejection.
    let ws = ws.map_err(|rejection| AppError::BadRequest {
        field: None,
        message: rejection.body_text(),
    })?;
    if state.shutdown.is_cancelled() {
        return Err(AppError::NotReady);
    }
    let engine = state.engine()?;
    let limit = state.config.max_sessions;
    let permit = state
        .sessions
        .clone()
        .try_acquire_owned()
        .map_err(|_| AppError::TooManySessions { limit })?;
    // Taken now, not in the upgrade callback, so that shutdown cannot miss a session in between.
    let token = state.tracker.token();
    // A whole take may travel in one frame: the frame limit must follow the message limit
    // (tungstenite's default frame limit is 16 MiB whatever the message limit says). The socket
    // reads a quarter more than the limit, so that a message a little over it is read whole and
    // refused with an error, the session staying open; past that the socket cannot skip the
    // frame, and the session ends (see `unreadable`).
    let readable = state.config.max_body_bytes.saturating_add(state.config.max_body_bytes / 4);
    let ws = ws.max_message_size(readable).max_frame_size(readable);
    // axum runs the session on a task of its own: carry the request's span (and request id) there.
    let request = tracing::Span::current();
    Ok(ws.on_upgrade(move |socket| {
        let id = uuid::Uuid::new_v4().to_string();
        async move {
            let _held = (token, permit);
            session(socket, state, engine, id).await;
        }
        .instrument(request)
    }))
}

/// Why a session ended.
#[derive(Debug)]
enum End {
    /// The client closed the socket (or it broke).
    Client,
    /// The service is shutting down; Close 1001 was sent.
    Shutdown,
    /// A server error; Close 1011 was sent.
    Failed,
    /// No `open` arrived in time; Close 1008 was sent.
    NeverOpened,
    /// The client sent a frame that could not be read; Close 1009 or 1007 or 1002 was sent.
    Unreadable,
    /// The client answered no ping for two intervals; Close 1001 was sent.
    Unresponsive,
    /// The client took no message for two ping intervals and more (it stopped reading while the
    /// server had frames to send); the socket was dropped, since no Close could reach it either.
    Stalled,
}

/// One message read from the client.
enum Incoming {
    Msg(ClientMessage),
    Bad { seq: Option<u64>, err: AppError },
    Closed,
    /// The socket could not read a frame (too large, not UTF-8, a protocol error): nothing after
    /// it can be read, so the session ends, telling the client why.
    Unreadable(axum::Error),
}

/// One `edit` message.
struct EditMsg {
    seq: u64,
    ops: Vec<wire::EditOp>,
    /// None: keep the session's locks.
    locks: Option<Vec<wire::Lock>>,
}

/// The state of an opened session.
struct Opened {
    edit: EditSession,
    names: Vec<String>,
    frames: usize,
    window: usize,
    binary: bool,
    mode: Mode,
    /// Per control, the region the take has no channel of ([`Engine::unwritten_regions`]).
    unwritten: Vec<Option<usize>>,
    /// The `seq` of the last edit accepted: a later edit must carry a greater one, so that each
    /// `done` (and each `folded` entry) names one edit.
    last_seq: Option<u64>,
    /// This session's share of `--session-frames-budget`, given back when it ends.
    _frames: OwnedSemaphorePermit,
}

/// Runs one session to its end.
#[tracing::instrument(name = "session", skip_all, fields(session = %id))]
async fn session(socket: WebSocket, state: AppState, engine: Engine, id: String) {
    let _gauge = state.metrics.session_opened();
    let rate = state.config.session_messages_per_sec;
    let mut s = Session {
        socket,
        state,
        engine,
        id,
        bucket: TokenBucket::new(rate),
        opened: None,
        inbox: VecDeque::new(),
        heard: tokio::time::Instant::now(),
    };
    info!("session started");
    let end = s.serve().await;
    info!(end = ?end, "session ended");
}

struct Session {
    socket: WebSocket,
    state: AppState,
    engine: Engine,
    id: String,
    bucket: TokenBucket,
    opened: Option<Opened>,
    /// A message read ahead while gathering edits, handled next.
    inbox: VecDeque<Incoming>,
    /// When the client last sent anything (a message, a Pong): what the pings check.
    heard: tokio::time::Instant,
}

impl Session {
    /// The message loop: one message at a time, in order, until the client or shutdown ends it.
    async fn serve(&mut self) -> End {
        let cancel = self.state.shutdown.clone();
        // From the upgrade, not per message: bad messages must not keep an unopened slot alive.
        let open_by = tokio::time::Instant::now() + self.state.config.session_open_timeout();
        let ping_every = self.state.config.session_ping();
        let mut ping = tokio::time::interval(ping_every.unwrap_or(Duration::from_secs(3600)));
        ping.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        ping.reset();
        loop {
            let unopened = self.opened.is_none();
            let next = match self.inbox.pop_front() {
                Some(next) => Some(next),
                None => tokio::select! {
                    biased;
                    _ = cancel.cancelled() => None,
                    _ = tokio::time::sleep_until(open_by), if unopened => {
                        let reason = "no open message in time";
                        return self.close(close_code::POLICY, reason, End::NeverOpened).await;
                    }
                    _ = ping.tick(), if ping_every.is_some() => {
                        if let Err(end) = self.keep_alive(ping_every.unwrap_or_default()).await {
                            return end;
                        }
                        continue;
                    }
                    next = self.recv() => Some(next),
                },
            };
            let outcome = match next {
                None => {
                    return self
                        .close(close_code::AWAY, "server shutting down", End::Shutdown)
                        .await
                }
                Some(Incoming::Closed) => return self.answer_close().await,
                Some(Incoming::Unreadable(err)) => return self.unreadable(err).await,
                Some(Incoming::Bad { seq, err }) => self.send_error(seq, err).await,
                Some(Incoming::Msg(msg)) => self.handle(msg).await,
            };
            if let Err(end) = outcome {
                return end;
            }
            // Silence counts only while the server waits: during a long send or compute the
            // client had no ping to answer.
            self.heard = tokio::time::Instant::now();
        }
    }

    async fn handle(&mut self, msg: ClientMessage) -> Result<(), End> {
        match msg {
            ClientMessage::Open {
                animation,
                animation_csv,
                options,
            } => self.on_open(animation, animation_csv, options).await,
            ClientMessage::Edit { seq, ops, locks } => {
                let batch = self.gather(EditMsg { seq, ops, locks });
                self.on_edits(batch).await
            }
            ClientMessage::Export { seq, format } => self.on_export(seq, format).await,
        }
    }

    /// Reads the next client message, skipping pings and pongs.
    async fn recv(&mut self) -> Incoming {
        loop {
            let msg = match self.socket.recv().await {
                Some(Ok(msg)) => msg,
                Some(Err(err)) => return Incoming::Unreadable(err),
                None => return Incoming::Closed,
            };
            if let Some(incoming) = self.incoming(msg) {
                return incoming;
            }
        }
    }

    /// A ping tick: closes a client silent for two intervals, else pings it.
    async fn keep_alive(&mut self, every: Duration) -> Result<(), End> {
        if self.heard.elapsed() > 2 * every {
            warn!(silent_secs = self.heard.elapsed().as_secs(), "client answers no ping");
            return Err(self.close(close_code::AWAY, "no answer to pings", End::Unresponsive).await);
        }
        self.deliver(Message::Ping(Default::default())).await
    }

    /// Sends one message. With pings on, a client that does not take it within two ping
    /// intervals plus a second per MB (the socket's buffers full: it stopped reading) is given
    /// up like a silent one, so that it cannot hold its slot while the server waits to send;
    /// one that reads a long export slowly is not.
    async fn deliver(&mut self, msg: Message) -> Result<(), End> {
        let Some(every) = self.state.config.session_ping() else {
            return self.socket.send(msg).await.map_err(|_| End::Client);
        };
        let bytes = match &msg {
            Message::Text(t) => t.len(),
            Message::Binary(b) => b.len(),
            _ => 0,
        };
        let limit = 2 * every + Duration::from_secs_f64(bytes as f64 / 1e6);
        match tokio::time::timeout(limit, self.socket.send(msg)).await {
            Ok(sent) => sent.map_err(|_| End::Client),
            Err(_) => {
                warn!(stalled_secs = limit.as_secs_f64(), "client takes no message");
                Err(End::Stalled)
            }
        }
    }

    /// Ends the session on a frame the socket could not read, telling the client why: a message
    /// over the size limit (1009, with a `payload_too_large` error first), text that is not
    /// UTF-8 (1007), any other protocol error (1002).
    async fn unreadable(&mut self, err: axum::Error) -> End {
        let text = err.to_string();
        warn!(error = %text, "unreadable client frame");
        if text.contains("too long") || text.contains("Space limit") {
            let limit = self.state.config.max_body_bytes;
            // Best effort: the client may already be gone.
            let _ = self.send_error(None, AppError::PayloadTooLarge { limit }).await;
            return self.close(close_code::SIZE, "message too large", End::Unreadable).await;
        }
        if text.contains("UTF-8") || text.contains("utf-8") {
            return self.close(close_code::INVALID, "text message is not UTF-8", End::Unreadable).await;
        }
        self.close(close_code::PROTOCOL, "unreadable frame", End::Unreadable).await
    }

    /// The next client message if one is already there, without waiting.
    fn try_recv(&mut self) -> Option<Incoming> {
        loop {
            match self.socket.recv().now_or_never()? {
                Some(Ok(msg)) => match self.incoming(msg) {
                    Some(incoming) => return Some(incoming),
                    None => continue,
                },
                Some(Err(err)) => return Some(Incoming::Unreadable(err)),
                None => return Some(Incoming::Closed),
            }
        }
    }

    fn incoming(&mut self, msg: Message) -> Option<Incoming> {
        self.heard = tokio::time::Instant::now();
        match msg {
            Message::Text(text) => Some(self.parse(text.as_str())),
            Message::Binary(_) => {
                if let Some(err) = self.rate_limited() {
                    return Some(Incoming::Bad { seq: None, err });
                }
                let message =
                    "binary messages go from server to client only; send JSON text".to_owned();
                Some(Incoming::Bad {
                    seq: None,
                    err: AppError::BadRequest {
                        field: None,
                        message,
                    },
                })
            }
            Message::Close(_) => Some(Incoming::Closed),
            Message::Ping(_) | Message::Pong(_) => None,
        }
    }

    /// Takes a token for one client message; the error when there is none left this second.
    fn rate_limited(&mut self) -> Option<AppError> {
        let limit = self.state.config.session_messages_per_sec;
        (!self.bucket.take(limit)).then_some(AppError::RateLimited { limit })
    }

    /// Rate-limits and parses a text message; a refused one keeps its `seq` when it has one.
    fn parse(&mut self, text: &str) -> Incoming {
        let limit = self.state.config.max_body_bytes;
        if text.len() > limit {
            return Incoming::Bad { seq: seq_of(text), err: AppError::PayloadTooLarge { limit } };
        }
        if let Some(err) = self.rate_limited() {
            return Incoming::Bad { seq: seq_of(text), err };
        }
        match parse_message(text) {
            Ok(msg) => Incoming::Msg(msg),
            Err(err) => Incoming::Bad { seq: seq_of(text), err },
        }
    }

    /// `first` and every edit already waiting behind it: the batch to fold. The first other
    /// message met is kept for next.
    fn gather(&mut self, first: EditMsg) -> Vec<EditMsg> {
        let mut batch = vec![first];
        while self.inbox.is_empty() {
            match self.try_recv() {
                None => break,
                Some(Incoming::Msg(ClientMessage::Edit { seq, ops, locks })) => {
                    batch.push(EditMsg { seq, ops, locks })
                }
                Some(other) => self.inbox.push_back(other),
            }
        }
        batch
    }

    async fn on_open(
        &mut self,
        animation: Option<wire::Animation>,
        csv: Option<String>,
        options: wire::SessionOptions,
    ) -> Result<(), End> {
        if self.opened.is_some() {
            let err = AppError::invalid("type", "the session is already open");
            return self.send_error(None, err).await;
        }
        match self.start(animation, csv, &options).await {
            Ok(opened) => {
                let msg = ServerMessage::Opened {
                    session: self.id.clone(),
                    fps: opened.edit.animation().fps,
                    frames: opened.frames,
                    names: opened.names.clone(),
                    window_frames: opened.window,
                    max_ops: self.state.config.max_edits,
                    bundle_sha256: opened.edit.engine().bundle().digest.clone(),
                    controls: convert::curves_out(opened.edit.controls()),
                };
                self.opened = Some(opened);
                self.send(&msg).await
            }
            Err(err) => self.send_error(None, err).await,
        }
    }

    /// Checks the animation and opens the pipeline's session on it (inference, off-thread).
    /// (`&mut`: a shared `&Session` is not `Send`, and the future must be.)
    async fn start(
        &mut self,
        animation: Option<wire::Animation>,
        csv: Option<String>,
        options: &wire::SessionOptions,
    ) -> Result<Opened, AppError> {
        if options.window_frames == Some(0) {
            return Err(AppError::invalid("options.window_frames", "a window holds at least 1 frame"));
        }
        let (anim, format) = animation_source(animation, csv, self.state.config.max_frames)?;
        let (engine, frames, names) = (self.engine.clone(), anim.len(), anim.names.clone());
        // Tracking-lost rows are charged like frames: the session's passes span them too.
        let rows = frames + anim.lost.len();
        let budget = self.state.config.session_frames_budget;
        let refused = || AppError::SessionFramesBudget { frames: rows, budget };
        let share = u32::try_from(rows).map_err(|_| refused())?;
        let frames_permit = self.state.session_frames.clone().try_acquire_many_owned(share).map_err(|_| refused())?;
        let open = move || EditSession::open(engine, anim).map_err(|e| e.within(format.body_field()));
        let edit = self
            .state
            .inference
            .run("session_open", frames, open)
            .await?;
        // Worked out once, not on every edit of a drag (it maps the take's names).
        let unwritten = self.engine.unwritten_regions(&names).map_err(|e| e.within(format.body_field()))?;
        // The server's window is the default and the largest: it bounds one message's size.
        let max_window = self.state.config.window_frames;
        let window = options
            .window_frames
            .unwrap_or(max_window)
            .clamp(1, max_window);
        let (binary, mode) = (options.binary, script::mode(options.mode));
        Ok(Opened {
            edit,
            names,
            frames,
            window,
            binary,
            mode,
            unwritten,
            last_seq: None,
            _frames: frames_permit,
        })
    }

    /// Stages every edit of the batch, computes once, streams the changed frames, then `done`.
    async fn on_edits(&mut self, batch: Vec<EditMsg>) -> Result<(), End> {
        if self.opened.is_none() {
            for e in batch {
                self.send_error(Some(e.seq), AppError::invalid("type", "send open first"))
                    .await?;
            }
            return Ok(());
        }
        // A slot first: an edit refused as busy must leave the session unchanged.
        let slot = match self.state.inference.acquire().await {
            Ok(slot) => slot,
            Err(_) => return self.send_busy(&batch).await,
        };
        let staged = self.stage_all(batch).await?;
        let Some((&last, folded)) = staged.split_last() else {
            return Ok(());
        };
        let windows = match self.compute(slot).await? {
            Ok(windows) => windows,
            // Inference failed: the edits stay staged (accepted) and the session open; the next
            // edit recomputes the whole animation (see `EditSession::compute`). Every seq of
            // the batch hears of it, the folded ones too.
            Err(err) => {
                for &seq in folded {
                    self.send_error(Some(seq), AppError::internal(format!("folded into {last}, which failed"))).await?;
                }
                return self.send_error(Some(last), err).await;
            }
        };
        let changed = self.send_windows(last, windows).await?;
        self.state.metrics.folded(folded.len());
        self.send(&ServerMessage::Done {
            seq: last,
            folded: folded.to_vec(),
            changed_frames: changed,
        })
        .await
    }

    /// Stages each edit; a refused one gets its `error` and changes nothing. Returns the staged seqs.
    async fn stage_all(&mut self, batch: Vec<EditMsg>) -> Result<Vec<u64>, End> {
        let mut staged = Vec::with_capacity(batch.len());
        for e in batch {
            match self.stage(&e) {
                Ok(()) => staged.push(e.seq),
                Err(err) => self.send_error(Some(e.seq), err).await?,
            }
        }
        Ok(staged)
    }

    fn stage(&mut self, e: &EditMsg) -> Result<(), AppError> {
        let opened = self
            .opened
            .as_mut()
            .ok_or_else(|| AppError::invalid("type", "send open first"))?;
        let target = script::EditTarget::with_unwritten(&self.engine, opened.edit.animation(), self.state.config.max_edits, opened.unwritten.clone());
        if let Some(last) = opened.last_seq.filter(|last| e.seq <= *last) {
            return Err(AppError::invalid("seq", format!("seq {} must be greater than that of the last edit accepted ({last})", e.seq)));
        }
        let mut req = script::edit_request(&e.ops, e.locks.as_deref().unwrap_or_default(), opened.mode, &target, "ops")?;
        if e.locks.is_none() {
            req.locks = opened.edit.locks().to_vec();
        }
        opened.edit.stage(&req)?;
        opened.last_seq = Some(e.seq);
        Ok(())
    }

    /// Runs `compute` on the blocking pool; shutdown does not wait for it. The inner error is
    /// the pipeline's (the session goes on); the outer one ends the session.
    async fn compute(&mut self, slot: super::inference::Slot) -> Result<Result<Vec<FrameWindow>, AppError>, End> {
        let Some(mut opened) = self.opened.take() else {
            return Ok(Ok(Vec::new()));
        };
        let job = self
            .state
            .inference
            .run_in(slot, "session_edit", 0, move || {
                let windows = opened.edit.compute(opened.window);
                (opened, windows)
            });
        let cancel = self.state.shutdown.clone();
        let joined = tokio::select! {
            biased;
            _ = cancel.cancelled() => None,
            joined = job => Some(joined),
        };
        let (opened, windows) = match joined {
            None => {
                return Err(self
                    .close(close_code::AWAY, "server shutting down", End::Shutdown)
                    .await)
            }
            Some(Ok(done)) => done,
            Some(Err(err)) => return Err(self.fail(err).await),
        };
        self.opened = Some(opened);
        Ok(windows.map_err(AppError::from))
    }

    /// Sends each window as `frames` (or binary); returns the number of frames sent.
    async fn send_windows(&mut self, seq: u64, windows: Vec<FrameWindow>) -> Result<usize, End> {
        let binary = self.opened.as_ref().is_some_and(|o| o.binary);
        let mut changed = 0;
        for w in windows {
            changed += w.end - w.start;
            let msg = if binary {
                binary_frames(seq, &w)
            } else {
                self.text(&frames_msg(seq, w))?
            };
            self.deliver(msg).await?;
        }
        self.state.metrics.count_frames("session_edit", changed);
        Ok(changed)
    }

    async fn on_export(&mut self, seq: u64, format: wire::ExportFormat) -> Result<(), End> {
        let Some(opened) = &self.opened else {
            return self
                .send_error(Some(seq), AppError::invalid("type", "send open first"))
                .await;
        };
        let anim = opened.edit.animation();
        let msg = match format {
            wire::ExportFormat::Json => ServerMessage::Exported {
                seq,
                animation: Some(convert::animation_out(anim)),
                csv: None,
            },
            wire::ExportFormat::Csv => match livelink::write(anim) {
                Ok(text) => ServerMessage::Exported {
                    seq,
                    animation: None,
                    csv: Some(text),
                },
                Err(err) => return self.send_error(Some(seq), err.into()).await,
            },
        };
        self.send(&msg).await
    }

    async fn send_busy(&mut self, batch: &[EditMsg]) -> Result<(), End> {
        for e in batch {
            self.send(&ServerMessage::Busy {
                seq: e.seq,
                retry_after_ms: RETRY_AFTER_MS,
            })
            .await?;
        }
        Ok(())
    }

    async fn send_error(&mut self, seq: Option<u64>, err: AppError) -> Result<(), End> {
        err.log();
        self.send(&ServerMessage::Error {
            seq,
            error: err.detail(),
        })
        .await
    }

    async fn send(&mut self, msg: &ServerMessage) -> Result<(), End> {
        let msg = self.text(msg)?;
        self.deliver(msg).await
    }

    fn text(&self, msg: &ServerMessage) -> Result<Message, End> {
        // Serialising our own types cannot fail short of a bug; end the session if it does.
        serde_json::to_string(msg)
            .map(|t| Message::Text(t.into()))
            .map_err(|err| {
                tracing::error!(cause = %err, "cannot serialise a server message");
                End::Failed
            })
    }

    /// A server error: logged, reported, and the session closed with 1011.
    async fn fail(&mut self, err: AppError) -> End {
        let _ = self.send_error(None, err).await;
        self.close(close_code::ERROR, "internal error", End::Failed)
            .await
    }

    /// Completes a close the client started: the socket queued the Close answering it, which
    /// goes out only with the next write, so it is flushed here (a second at most). Dropped
    /// unsent, every client-side close read as 1006 (abnormal) instead of its own code.
    async fn answer_close(&mut self) -> End {
        use futures::SinkExt;
        if tokio::time::timeout(Duration::from_secs(1), self.socket.flush()).await.is_err() {
            warn!("client takes no Close answer");
        }
        End::Client
    }

    /// Sends a Close frame, then waits briefly for the client's so the handshake completes.
    async fn close(&mut self, code: u16, reason: &'static str, end: End) -> End {
        let frame = CloseFrame {
            code,
            reason: reason.into(),
        };
        if let Err(failed) = self.deliver(Message::Close(Some(frame))).await {
            return if matches!(failed, End::Stalled) { failed } else { end };
        }
        let drain = async {
            while let Some(Ok(msg)) = self.socket.recv().await {
                if matches!(msg, Message::Close(_)) {
                    break;
                }
            }
        };
        if tokio::time::timeout(Duration::from_secs(1), drain)
            .await
            .is_err()
        {
            warn!("client did not answer Close");
        }
        end
    }
}

/// Parses a client message in two steps, so that an error names its whole path as a REST
/// body's does (`animation.fps`, `locks[0].start`, `ops[1].amount`): first its `type`, then
/// the fields of that type as a struct of their own. (Read as the internally tagged
/// [`ClientMessage`], serde buffers the message and loses the path of any error inside it.)
/// Public for the fuzz targets.
#[doc(hidden)]
pub fn parse_message(text: &str) -> Result<ClientMessage, AppError> {
    fn parse<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, AppError> {
        parse_json_document(text.as_bytes(), "the message")
    }
    // The type is read only as far as it: an error further on (a NaN in an op) is the
    // fields' to report, with its whole path.
    let kind = match first_field::<Kind>(text, "type") {
        Some(kind) => kind,
        None => {
            // Broken before its type, the text read as any JSON value names where; else `Head`
            // says what is wrong with the type.
            parse::<serde_json::Value>(text)?;
            parse::<Head>(text)?.kind
        }
    };
    Ok(match kind {
        Kind::Open => parse::<OpenFields>(text)?.into(),
        Kind::Edit => parse::<EditFields>(text)?.into(),
        Kind::Export => parse::<ExportFields>(text)?.into(),
    })
}

/// A client message read for its `type` alone, every other field skipped.
#[derive(serde::Deserialize)]
struct Head {
    #[serde(rename = "type")]
    kind: Kind,
}

/// The `type` of a client message.
#[derive(serde::Deserialize)]
#[serde(rename_all = "snake_case")]
enum Kind {
    Open,
    Edit,
    Export,
}

// The fields of each `ClientMessage` variant, with its serde attributes, plus the `type`
// already read. The conversions below name every field of the variant, so a field added to
// `ClientMessage` fails to compile here until it is added too; a test checks that both read
// the same messages alike.

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct OpenFields {
    #[serde(rename = "type")]
    _type: serde::de::IgnoredAny,
    #[serde(default)]
    animation: Option<wire::Animation>,
    #[serde(default)]
    animation_csv: Option<String>,
    #[serde(default)]
    options: wire::SessionOptions,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct EditFields {
    #[serde(rename = "type")]
    _type: serde::de::IgnoredAny,
    seq: u64,
    ops: Vec<wire::EditOp>,
    #[serde(default)]
    locks: Option<Vec<wire::Lock>>,
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ExportFields {
    #[serde(rename = "type")]
    _type: serde::de::IgnoredAny,
    seq: u64,
    #[serde(default)]
    format: wire::ExportFormat,
}

impl From<OpenFields> for ClientMessage {
    fn from(OpenFields { _type, animation, animation_csv, options }: OpenFields) -> Self {
        ClientMessage::Open { animation, animation_csv, options }
    }
}

impl From<EditFields> for ClientMessage {
    fn from(EditFields { _type, seq, ops, locks }: EditFields) -> Self {
        ClientMessage::Edit { seq, ops, locks }
    }
}

impl From<ExportFields> for ClientMessage {
    fn from(ExportFields { _type, seq, format }: ExportFields) -> Self {
        ClientMessage::Export { seq, format }
    }
}

/// The `seq` of a message that failed to parse, when it has a valid one (a `u64`).
fn seq_of(text: &str) -> Option<u64> {
    first_field(text, "seq")
}

/// The first top-level `key` of a JSON object, when its value reads as a `T`. The text is read
/// only as far as that value, so that a message broken further on (a NaN in an op, a field of
/// the wrong type) still gives its `type` and `seq`.
fn first_field<T: serde::de::DeserializeOwned>(text: &str, key: &str) -> Option<T> {
    use serde::de::{Deserializer, IgnoredAny, MapAccess, Visitor};
    struct Field<'a, T> {
        key: &'a str,
        found: &'a mut Option<T>,
    }
    impl<'de, T: serde::de::DeserializeOwned> Visitor<'de> for Field<'_, T> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object")
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
            while let Some(key) = map.next_key::<String>()? {
                if key == self.key {
                    *self.found = map.next_value().ok();
                    return Ok(());
                }
                map.next_value::<IgnoredAny>()?;
            }
            Ok(())
        }
    }
    let mut found = None;
    // Only what the visitor found matters: the rest of the text may not parse, and the
    // deserializer complains of the map left unfinished.
    let _ = serde_json::Deserializer::from_str(text).deserialize_map(Field { key, found: &mut found });
    found
}

fn frames_msg(seq: u64, w: FrameWindow) -> ServerMessage {
    ServerMessage::Frames {
        seq,
        start: w.start,
        end: w.end,
        weights: convert::rows(&w.weights),
    }
}

fn binary_frames(seq: u64, w: &FrameWindow) -> Message {
    let frames = BinaryFrames {
        seq,
        start: w.start as u32,
        end: w.end as u32,
        channels: w.weights.ncols() as u32,
        weights: w.weights.iter().copied().collect(),
    };
    Message::Binary(frames.encode().into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seq_is_read_from_bad_messages() {
        assert_eq!(seq_of(r#"{"type":"edit","seq":7,"ops":"nope"}"#), Some(7));
        assert_eq!(seq_of("not json"), None);
        // Broken after its seq, the message keeps it; a seq that is no u64 is none.
        assert_eq!(seq_of(r#"{"type":"edit","seq":10,"ops":[{"op":"set","value":NaN}]}"#), Some(10));
        assert_eq!(seq_of(r#"{"type":"edit","ops":[{"op":"set","seq":3}],"seq":4}"#), Some(4));
        for seq in ["-1", "1.5", "\"20\"", "18446744073709551616"] {
            assert_eq!(seq_of(&format!(r#"{{"type":"edit","seq":{seq},"ops":[]}}"#)), None, "{seq}");
        }
    }

    /// The error `text` gets: its `seq`, field and message (none but a note when it is read).
    fn refusal(text: &str) -> (Option<u64>, Option<String>, String) {
        match parse_message(text) {
            Ok(msg) => (None, None, format!("read as {msg:?}")),
            Err(err) => {
                let detail = err.detail();
                (seq_of(text), detail.field, detail.message)
            }
        }
    }

    #[test]
    fn message_errors_name_the_whole_path() {
        let anim = r#""animation":{"fps":30,"names":["jawOpen"],"frames":[[0.1]]}"#;
        let cases = [
            (r#"{"type":"open","animation":{"fps":"30","names":["jawOpen"],"frames":[[0.1]]}}"#.to_owned(), None, "animation.fps"),
            (r#"{"type":"open","animation":{"names":["jawOpen"],"frames":[[0.1]]}}"#.to_owned(), None, "animation.fps"),
            (format!(r#"{{"type":"open",{anim},"options":{{"mode":"fast"}}}}"#), None, "options.mode"),
            (format!(r#"{{"type":"open",{anim},"options":{{"binary":"yes"}}}}"#), None, "options.binary"),
            (format!(r#"{{"type":"open",{anim},"options":{{"colour":1}}}}"#), None, "options.colour"),
            (format!(r#"{{"type":"open",{anim},"options":[]}}"#), None, "options"),
            (r#"{"type":"edit","seq":1,"ops":[],"locks":[{"channels":"jawOpen"}]}"#.to_owned(), Some(1), "locks[0].channels"),
            (r#"{"type":"edit","seq":1,"ops":[],"locks":[{"start":-1,"end":2}]}"#.to_owned(), Some(1), "locks[0].start"),
            (r#"{"type":"edit","seq":1,"ops":[],"locks":[[]]}"#.to_owned(), Some(1), "locks[0]"),
            (r#"{"type":"edit","seq":1,"ops":"close_mouth"}"#.to_owned(), Some(1), "ops"),
            (r#"{"type":"edit","seq":1,"ops":[["close_mouth",0,4,0]]}"#.to_owned(), Some(1), "ops[0]"),
            (r#"{"type":"edit","seq":2,"ops":[{"op":"set","control":"x","start":0,"end":3,"value":"1"}]}"#.to_owned(), Some(2), "ops[0].value"),
            (r#"{"type":"edit","seq":2,"ops":[{"op":"set","control":"x","start":0,"end":3,"value":NaN}]}"#.to_owned(), Some(2), "ops[0].value"),
            // Broken before its type and seq, still named in full.
            (r#"{"ops":[{"op":"set","control":"x","start":0,"end":3,"value":NaN}],"seq":2,"type":"edit"}"#.to_owned(), None, "ops[0].value"),
            (r#"{"type":"export","seq":2,"format":"xml"}"#.to_owned(), Some(2), "format"),
            (r#"{"type":"edit","seq":-1,"ops":[]}"#.to_owned(), None, "seq"),
            (r#"{"type":"edit","seq":1.5,"ops":[]}"#.to_owned(), None, "seq"),
            (r#"{"type":"edit","seq":"20","ops":[]}"#.to_owned(), None, "seq"),
            (r#"{"type":"edit","ops":[]}"#.to_owned(), None, "seq"),
            (r#"{"type":"wiggle","seq":5}"#.to_owned(), Some(5), "type"),
            (r#"{"seq":5,"ops":[]}"#.to_owned(), Some(5), "type"),
            (r#"{"type":3,"seq":5}"#.to_owned(), Some(5), "type"),
        ];
        let wrong: Vec<String> = cases
            .iter()
            .filter_map(|(text, seq, field)| {
                let (got_seq, got_field, message) = refusal(text);
                ((got_seq, got_field.as_deref()) != (*seq, Some(*field)))
                    .then(|| format!("{text}: seq {got_seq:?}, field {got_field:?}: {message}"))
            })
            .collect();
        assert!(wrong.is_empty(), "{} of {}:\n{}", wrong.len(), cases.len(), wrong.join("\n"));
    }

    #[test]
    fn message_errors_say_what_to_fix() {
        let cases = [
            ("not json", "the message is not valid JSON"),
            ("", "the message is empty"),
            ("[]", "expected a JSON object, got an array"),
            ("null", "expected a JSON object"),
            (r#"{"type":"edit","seq":1,"ops":[{"op":"set","control":"x","start":0,"end":3,"value":-Infinity}]}"#, "JSON has no NaN or Infinity"),
            (r#"{"type":"wiggle"}"#, r#"unknown type "wiggle"; expected one of open, edit, export"#),
            (r#"{"type":"edit","seq":1,"ops":[{"op":"wiggle","start":0,"end":1}]}"#, r#"unknown op "wiggle"; expected one of set, offset,"#),
            (r#"{"type":"export","seq":1,"format":"xml"}"#, r#"unknown format "xml"; expected json or csv"#),
            (r#"{"type":"edit","seq":1,"ops":[5]}"#, "expected a JSON object"),
        ];
        let wrong: Vec<String> = cases
            .iter()
            .filter_map(|(text, says)| {
                let (_, field, message) = refusal(text);
                (!message.contains(says)).then(|| format!("{text}: {message} ({field:?})"))
            })
            .collect();
        assert!(wrong.is_empty(), "{} of {}:\n{}", wrong.len(), cases.len(), wrong.join("\n"));
    }

    #[test]
    fn messages_read_as_client_message_reads_them() {
        let anim = wire::Animation { fps: 30.0, names: vec!["jawOpen".into()], frames: vec![vec![0.1]], timecodes: None };
        let lock = wire::Lock { channels: vec!["jawOpen".into()], start: Some(0), end: Some(1) };
        let messages = [
            ClientMessage::Open { animation: Some(anim), animation_csv: None, options: Default::default() },
            ClientMessage::Open {
                animation: None,
                animation_csv: Some("Timecode,JawOpen\n".into()),
                options: wire::SessionOptions { mode: wire::Mode::Regenerate, binary: true, window_frames: Some(8) },
            },
            ClientMessage::Edit { seq: 3, ops: vec![wire::EditOp::InsertBlink { start: 0, end: 4, ramp: 1 }], locks: Some(vec![lock]) },
            ClientMessage::Edit { seq: 4, ops: vec![], locks: None },
            ClientMessage::Export { seq: 5, format: wire::ExportFormat::Csv },
        ];
        for msg in messages {
            let text = serde_json::to_string(&msg).expect("serialise");
            assert_eq!(parse_message(&text).ok().as_ref(), Some(&msg), "{text}");
        }
        // Defaults are the same as the enum's, field by field.
        for text in [r#"{"type":"open"}"#, r#"{"type":"edit","seq":1,"ops":[]}"#, r#"{"type":"edit","seq":1,"ops":[],"locks":null}"#, r#"{"type":"export","seq":1}"#] {
            let enum_reads = serde_json::from_str::<ClientMessage>(text).expect("the enum reads it");
            assert_eq!(parse_message(text).ok(), Some(enum_reads), "{text}");
        }
    }
}
