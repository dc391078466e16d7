//! Shared helpers for the end-to-end tests (see `e2e/`): a service on a real port of 127.0.0.1,
//! a minimal HTTP/1 client, a WebSocket client that speaks `facedit_proto::ws`, and test
//! animations. The engine is loaded once per test binary from the committed bundle
//! (`models/default`, or `$FACEDIT_BUNDLE`); only when that directory has no `bundle.json` do the
//! tests fall back to the pipeline's synthetic bundle, and say so.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use facedit_proto::{self as wire, ClientMessage, ServerMessage};
use facedit_service::config::Config;
use facedit_service::pipeline::engine::Engine;
use facedit_service::pipeline::testutil;
use facedit_service::AppState;
use futures::{SinkExt, StreamExt};
use http_body_util::{BodyExt, Full};
use hyper::body::Bytes;
use hyper_util::rt::TokioIo;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio_tungstenite::tungstenite::Message;

/// A boxed error, for helpers that only tests call.
pub type Error = Box<dyn std::error::Error + Send + Sync>;

/// The engine every test shares: loading and optimising the networks takes seconds.
pub fn engine() -> Engine {
    static ENGINE: OnceLock<Engine> = OnceLock::new();
    ENGINE.get_or_init(load_engine).clone()
}

fn bundle_dir() -> PathBuf {
    std::env::var_os("FACEDIT_BUNDLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default"))
}

/// The committed bundle's `bundle.json` SHA-256 as its `SHA256SUMS` records it; None on the
/// synthetic fallback.
pub fn bundle_manifest_sha256() -> Option<String> {
    let sums = std::fs::read_to_string(bundle_dir().join("SHA256SUMS")).ok()?;
    sums.lines().find_map(|l| {
        let (hex, file) = l.split_once(char::is_whitespace)?;
        (file.trim_start().trim_start_matches('*') == "bundle.json").then(|| hex.to_owned())
    })
}

fn load_engine() -> Engine {
    let dir = bundle_dir();
    if dir.join("bundle.json").exists() {
        return facedit_service::load_engine(&dir)
            .unwrap_or_else(|e| panic!("bundle {}: {e}", dir.display()));
    }
    eprintln!(
        "note: no bundle at {}; using the synthetic bundle",
        dir.display()
    );
    let bundle = testutil::synthetic_bundle();
    let models = testutil::synthetic_models(&bundle);
    Engine::new(Arc::new(bundle), Arc::new(models)).expect("synthetic engine")
}

/// A running service on `127.0.0.1:0`.
pub struct Server {
    pub addr: SocketAddr,
    pub state: AppState,
    stop: Option<oneshot::Sender<()>>,
    task: JoinHandle<std::io::Result<()>>,
}

impl Server {
    /// Starts `run` with the defaults and the shared engine.
    pub async fn start() -> Server {
        Self::start_with(Config::from_defaults()).await
    }

    /// Starts `run` with `config` and the shared engine.
    pub async fn start_with(config: Config) -> Server {
        let engine = tokio::task::spawn_blocking(engine).await.expect("engine");
        Self::start_on(config, engine).await
    }

    /// Starts `run` with `config` on `engine` (e.g. one whose networks fail on demand).
    pub async fn start_on(config: Config, engine: Engine) -> Server {
        let state = AppState::with_engine(config, engine);
        let listener = TcpListener::bind("127.0.0.1:0").await.expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (stop, stopped) = oneshot::channel::<()>();
        let signal = async move {
            let _ = stopped.await;
        };
        let task = tokio::spawn(facedit_service::run(listener, state.clone(), signal));
        Server {
            addr,
            state,
            stop: Some(stop),
            task,
        }
    }

    /// Sends the shutdown signal and waits for `run` to return (at most `limit`).
    pub async fn stop(mut self, limit: Duration) -> std::io::Result<()> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        tokio::time::timeout(limit, self.task)
            .await
            .expect("run returned in time")
            .expect("run task")
    }

    /// One HTTP/1 request on a fresh connection.
    pub async fn request(
        &self,
        method: &str,
        path: &str,
        headers: &[(&str, &str)],
        body: Vec<u8>,
    ) -> Result<Reply, Error> {
        let stream = TcpStream::connect(self.addr).await?;
        let (mut sender, conn) =
            hyper::client::conn::http1::handshake(TokioIo::new(stream)).await?;
        tokio::spawn(conn);
        let mut req = hyper::Request::builder()
            .method(method)
            .uri(path)
            .header("host", self.addr.to_string());
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        let res = sender
            .send_request(req.body(Full::new(Bytes::from(body)))?)
            .await?;
        let (parts, body) = res.into_parts();
        Ok(Reply {
            status: parts.status.as_u16(),
            headers: parts.headers,
            body: body.collect().await?.to_bytes(),
        })
    }

    /// `GET path`.
    pub async fn get(&self, path: &str) -> Reply {
        self.request("GET", path, &[], Vec::new())
            .await
            .expect("GET")
    }

    /// `POST path` with a JSON body built from a proto type.
    pub async fn post_json<T: serde::Serialize>(
        &self,
        path: &str,
        body: &T,
        accept: &str,
    ) -> Reply {
        let bytes = serde_json::to_vec(body).expect("serialise");
        let headers = [("content-type", wire::JSON), ("accept", accept)];
        self.request("POST", path, &headers, bytes)
            .await
            .expect("POST")
    }

    /// Opens a WebSocket session (not yet sent `open`).
    pub async fn session(&self) -> Result<Client, Error> {
        let (ws, _) =
            tokio_tungstenite::connect_async(format!("ws://{}/v1/session", self.addr)).await?;
        Ok(Client { ws })
    }
}

/// An HTTP answer.
pub struct Reply {
    pub status: u16,
    pub headers: hyper::HeaderMap,
    pub body: Bytes,
}

impl Reply {
    /// The body as `T`, with the body in the panic message when it is not.
    pub fn json<T: serde::de::DeserializeOwned>(&self) -> T {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!(
                "{e}: {} {}",
                self.status,
                String::from_utf8_lossy(&self.body)
            )
        })
    }

    /// The body as text.
    pub fn text(&self) -> String {
        String::from_utf8_lossy(&self.body).into_owned()
    }
}

/// A WebSocket session client.
pub struct Client {
    ws: tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<TcpStream>>,
}

/// One server message: JSON, binary weights, or the server's Close (with its code).
#[derive(Debug)]
pub enum Received {
    Json(ServerMessage),
    Binary(wire::BinaryFrames),
    Close(Option<u16>),
}

impl Client {
    /// Sends a client message.
    pub async fn send(&mut self, msg: &ClientMessage) -> Result<(), Error> {
        Ok(self
            .ws
            .send(Message::text(serde_json::to_string(msg)?))
            .await?)
    }

    /// Queues messages and sends them in one flush: a burst the server sees all at once.
    pub async fn burst(&mut self, msgs: &[ClientMessage]) -> Result<(), Error> {
        for msg in msgs {
            self.ws
                .feed(Message::text(serde_json::to_string(msg)?))
                .await?;
        }
        Ok(self.ws.flush().await?)
    }

    /// Sends `n` binary messages in one flush (clients may not send binary: each is refused).
    pub async fn burst_binary(&mut self, n: usize) -> Result<(), Error> {
        for _ in 0..n {
            self.ws.feed(Message::binary(vec![0u8; 8])).await?;
        }
        Ok(self.ws.flush().await?)
    }

    /// Sends raw text (for the malformed-message tests only).
    pub async fn send_raw(&mut self, text: &str) -> Result<(), Error> {
        Ok(self.ws.send(Message::text(text.to_owned())).await?)
    }

    /// The next server message, within 30 s.
    pub async fn recv(&mut self) -> Result<Received, Error> {
        loop {
            let next = tokio::time::timeout(Duration::from_secs(30), self.ws.next()).await?;
            match next.ok_or("the socket ended")?? {
                Message::Text(t) => return Ok(Received::Json(serde_json::from_str(t.as_str())?)),
                Message::Binary(b) => {
                    return Ok(Received::Binary(
                        wire::BinaryFrames::decode(&b).ok_or("bad binary frame")?,
                    ))
                }
                Message::Close(frame) => {
                    return Ok(Received::Close(frame.map(|f| u16::from(f.code))))
                }
                _ => continue,
            }
        }
    }

    /// The next JSON server message.
    pub async fn recv_json(&mut self) -> Result<ServerMessage, Error> {
        match self.recv().await? {
            Received::Json(msg) => Ok(msg),
            other => Err(format!("expected a JSON message, got {other:?}").into()),
        }
    }

    /// Closes the session as a client should: a Close (1000), then the server's answer, which
    /// must come and echo the code (RFC 6455 §5.5.1; a browser reports 1006 otherwise).
    pub async fn close(&mut self) -> Result<(), Error> {
        use tokio_tungstenite::tungstenite::protocol::{frame::coding::CloseCode, CloseFrame};
        self.ws.close(Some(CloseFrame { code: CloseCode::Normal, reason: "done".into() })).await?;
        loop {
            match tokio::time::timeout(Duration::from_secs(5), self.ws.next()).await? {
                Some(Ok(Message::Close(frame))) => {
                    let code = frame.map(|f| u16::from(f.code));
                    return if code == Some(1000) { Ok(()) } else { Err(format!("the server answered Close with {code:?}").into()) };
                }
                Some(Ok(_)) => continue, // messages already on their way
                Some(Err(err)) => return Err(format!("no Close answered: {err}").into()),
                None => return Err("the server dropped the socket without answering the Close".into()),
            }
        }
    }
}

/// A smooth animation over `names` (weights in 0.1–0.5), `frames` long at `fps`.
pub fn animation(names: &[String], frames: usize, fps: f64) -> wire::Animation {
    let value = |t: usize, c: usize| 0.3 + 0.2 * ((t as f32 * 0.07) + c as f32 * 0.9).sin();
    wire::Animation {
        fps,
        names: names.to_vec(),
        frames: (0..frames)
            .map(|t| (0..names.len()).map(|c| value(t, c)).collect())
            .collect(),
        timecodes: None,
    }
}

/// The model description of a running server.
pub async fn model(server: &Server) -> wire::ModelInfo {
    let reply = server.get("/v1/model").await;
    assert_eq!(reply.status, 200, "{}", reply.text());
    reply.json()
}
