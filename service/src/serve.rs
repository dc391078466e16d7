//! The HTTP/1 accept loop. `axum::serve` gives hyper no timer, so a client that sends half a
//! request (or opens a keep-alive connection and goes quiet) holds its socket forever; a few
//! thousand of those exhaust the process's file descriptors. This loop serves each connection
//! with hyper directly, with a header-read timeout (which hyper also applies to idle keep-alive
//! connections waiting for their next request), `TCP_NODELAY` (small WebSocket frames must not
//! wait on Nagle's algorithm) and upgrades for the WebSocket route.

use std::pin::pin;
use std::time::Duration;

use axum::Router;
use hyper::server::conn::http1;
use hyper_util::rt::{TokioIo, TokioTimer};
use hyper_util::service::TowerToHyperService;
use tokio::net::{TcpListener, TcpStream};
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tracing::{debug, warn};

/// Pause after a failed `accept` (e.g. out of file descriptors) so the loop does not spin.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(50);

/// Accepts and serves connections until `stop` is cancelled, then stops accepting, lets every
/// connection finish its request in flight (idle ones close at once) and returns when all have,
/// or when `drain` has passed since `stop`: connections still open then (a client that stopped
/// reading its answer holds one for as long as it likes) are dropped, so shutdown stays within
/// its budget. Upgraded connections (WebSockets) are no longer hyper's once upgraded: the caller
/// waits for those itself.
pub async fn serve(
    listener: TcpListener,
    app: Router,
    header_read_timeout: Duration,
    drain: Duration,
    stop: CancellationToken,
) {
    let mut http = http1::Builder::new();
    http.timer(TokioTimer::new()).header_read_timeout(header_read_timeout);
    let connections = TaskTracker::new();
    // Cancelled once the drain limit has passed: every connection still open is dropped.
    let abort = CancellationToken::new();
    loop {
        let stream = tokio::select! {
            _ = stop.cancelled() => break,
            accepted = listener.accept() => match accepted {
                Ok((stream, _)) => stream,
                Err(err) => {
                    warn!(cause = %err, "accept failed");
                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                    continue;
                }
            },
        };
        connections.spawn(serve_connection(stream, http.clone(), app.clone(), stop.clone(), abort.clone()));
    }
    drop(listener);
    connections.close();
    if tokio::time::timeout(drain, connections.wait()).await.is_err() {
        warn!(
            open = connections.len(),
            drain_secs = drain.as_secs_f64(),
            "connections still open after the drain limit: dropping them"
        );
        abort.cancel();
        connections.wait().await;
    }
}

/// One connection: HTTP/1 with upgrades, until the peer closes, a header read times out,
/// `stop` asks for a graceful close, or `abort` drops it (the drain limit passed).
async fn serve_connection(
    stream: TcpStream,
    http: http1::Builder,
    app: Router,
    stop: CancellationToken,
    abort: CancellationToken,
) {
    if let Err(err) = stream.set_nodelay(true) {
        debug!(cause = %err, "cannot set TCP_NODELAY");
    }
    let mut conn = pin!(http
        .serve_connection(TokioIo::new(stream), TowerToHyperService::new(app))
        .with_upgrades());
    let result = tokio::select! {
        result = conn.as_mut() => result,
        _ = stop.cancelled() => {
            conn.as_mut().graceful_shutdown();
            tokio::select! {
                result = conn.as_mut() => result,
                // Dropping `conn` closes the socket, whatever the peer is doing.
                _ = abort.cancelled() => {
                    debug!("connection dropped at the drain limit");
                    return;
                }
            }
        }
    };
    if let Err(err) = result {
        debug!(cause = %err, "connection ended with an error");
    }
}
