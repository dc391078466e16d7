//! facedit-service: edits facial animation (ARKit blendshape weights) through a few intuitive
//! control curves, with per-region neural networks (see `DESIGN.md` for the layout).
//!
//! # Layout
//! - [`bundle`], [`runtime`], [`pipeline`]: the model bundle, tract, and the pure editing pipeline.
//! - [`rig`]: the reference rig's mesh and blendshapes (`--rig-dir`), for the editor's 3-D face.
//! - [`script`]: wire edit scripts → pipeline edit requests (the HTTP edge and the CLI).
//! - [`config`]: the typed configuration (flags and environment).
//! - [`http`]: routes, handlers, errors, metrics and the WebSocket session.
//! - here: [`AppState`], [`router`], [`run`] and [`init_tracing`], what `main` and tests call.

pub mod bundle;
pub mod config;
pub mod http;
pub mod pipeline;
pub mod rig;
pub mod runtime;
pub mod script;
pub mod serve;

use std::future::Future;
use std::path::Path;
use std::sync::{Arc, OnceLock};

use axum::Router;
use tokio::net::TcpListener;
use tokio::sync::Semaphore;
use tokio_util::sync::CancellationToken;
use tokio_util::task::TaskTracker;
use tracing::{info, warn};

use crate::bundle::{Bundle, BundleError};
use crate::config::Config;
use crate::http::error::AppError;
use crate::http::inference::Inference;
use crate::http::metrics::Metrics;
use crate::http::rig::RigBodies;
use crate::pipeline::engine::{Engine, PipelineError};
use crate::runtime::{Models, RuntimeError};

/// Why the bundle could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("bundle: {0}")]
    Bundle(#[from] BundleError),
    #[error("runtime: {0}")]
    Runtime(#[from] RuntimeError),
    #[error("pipeline: {0}")]
    Pipeline(#[from] PipelineError),
    #[error("the bundle loader stopped: {0}")]
    Join(#[from] tokio::task::JoinError),
}

/// Shared state of every handler and session: handles only, cheap to clone.
#[derive(Clone)]
pub struct AppState {
    pub config: Arc<Config>,
    /// Set once the bundle is loaded (and never changed, so it needs no lock); `/readyz` is 503
    /// and model routes answer `not_ready` before.
    engine: Arc<OnceLock<Engine>>,
    pub metrics: Arc<Metrics>,
    pub inference: Inference,
    /// One permit per session that may be open.
    pub sessions: Arc<Semaphore>,
    /// One permit per frame open sessions may hold (`--session-frames-budget`).
    pub session_frames: Arc<Semaphore>,
    /// Cancelled when shutdown starts: readiness goes false, sessions send Close 1001.
    pub shutdown: CancellationToken,
    /// Every session task, so that `run` can wait for them.
    pub tracker: TaskTracker,
    /// The reference rig's answers (`--rig-dir`), or None: `/v1/rig` answers 404.
    pub rig: Option<Arc<RigBodies>>,
}

impl AppState {
    /// State with no bundle loaded yet (see [`AppState::load`]).
    pub fn new(config: Config) -> Self {
        let metrics = Arc::new(Metrics::new());
        let inference = Inference::new(
            config.inference_slots(),
            config.queue_timeout(),
            metrics.clone(),
        );
        Self {
            sessions: Arc::new(Semaphore::new(config.max_sessions)),
            session_frames: Arc::new(Semaphore::new(config.session_frames_budget as usize)),
            config: Arc::new(config),
            engine: Arc::new(OnceLock::new()),
            metrics,
            inference,
            shutdown: CancellationToken::new(),
            tracker: TaskTracker::new(),
            rig: None,
        }
    }

    /// The same state serving `rig` at `/v1/rig` (set before serving; see [`rig::Rig::load`]).
    pub fn with_rig(mut self, rig: &rig::Rig) -> Self {
        self.rig = Some(Arc::new(RigBodies::of(rig)));
        self
    }

    /// State with a bundle already loaded (tests, tools).
    pub fn with_engine(config: Config, engine: Engine) -> Self {
        let state = Self::new(config);
        state.set_engine(engine);
        state
    }

    /// Installs the engine; later calls are ignored (the first bundle stays).
    pub fn set_engine(&self, engine: Engine) {
        if self.engine.set(engine).is_err() {
            warn!("a bundle is already loaded; keeping it");
        }
    }

    /// Loads the configured bundle on the blocking pool and installs it.
    pub async fn load(&self) -> Result<(), LoadError> {
        let dir = self.config.bundle.clone();
        let engine = tokio::task::spawn_blocking(move || load_engine(&dir)).await??;
        if let Some(rig) = &self.rig {
            rig.warn_unknown_shapes(&engine.bundle().channels);
        }
        self.set_engine(engine);
        info!(bundle = %self.config.bundle.display(), "bundle loaded");
        Ok(())
    }

    /// The engine (cheap to clone), or `NotReady` while the bundle loads.
    pub fn engine(&self) -> Result<Engine, AppError> {
        self.engine.get().cloned().ok_or(AppError::NotReady)
    }

    /// Ready: the bundle is loaded and shutdown has not started.
    pub fn is_ready(&self) -> bool {
        self.engine.get().is_some() && !self.shutdown.is_cancelled()
    }
}

/// Loads and checks a bundle directory, then every region's network (blocking, seconds).
pub fn load_engine(dir: &Path) -> Result<Engine, LoadError> {
    let bundle = Bundle::load(dir)?;
    let models = Models::load(dir, &bundle)?;
    Ok(Engine::new(Arc::new(bundle), Arc::new(models))?)
}

/// Every route of the service (see [`http::router`]).
pub fn router(state: AppState) -> Router {
    http::router(state)
}

/// Serves `listener` until `shutdown` completes (or `state.shutdown` is cancelled), then shuts
/// down in two steps: HTTP requests drain through the accept loop's graceful shutdown, which
/// does not wait for WebSockets; so the token tells every session to send Close 1001, and this
/// waits for them through the tracker. The whole shutdown takes at most the request timeout
/// plus the shutdown grace: connections still open then are dropped.
pub async fn run(
    listener: TcpListener,
    state: AppState,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let (token, tracker, grace, header_timeout) = (
        state.shutdown.clone(),
        state.tracker.clone(),
        state.config.shutdown_grace(),
        state.config.header_read_timeout(),
    );
    // A request admitted just before shutdown may compute for the request timeout, then has the
    // grace to be written; past that its connection is dropped (see serve::serve).
    let drain = state.config.request_timeout() + grace;
    let stopping = Arc::new(OnceLock::new());
    {
        let (token, stopping) = (token.clone(), stopping.clone());
        tokio::spawn(async move {
            tokio::select! {
                _ = shutdown => {}
                _ = token.cancelled() => {}
            }
            info!("shutting down: readiness off, draining requests, closing sessions");
            let _ = stopping.set(tokio::time::Instant::now());
            token.cancel();
        });
    }
    serve::serve(listener, router(state), header_timeout, drain, token).await;
    tracker.close();
    // Sessions were sent Close 1001 when shutdown started; they get at least the grace from
    // then, and the whole shutdown ends by `drain` after it (the budget k8s/README.md counts).
    let started = stopping.get().copied().unwrap_or_else(tokio::time::Instant::now);
    let sessions_until = started + drain.max(grace);
    if tokio::time::timeout_at(sessions_until, tracker.wait()).await.is_err() {
        warn!(
            open = tracker.len(),
            "sessions still open after the shutdown grace"
        );
    }
    info!("stopped");
    Ok(())
}

/// Installs the global tracing subscriber: `RUST_LOG` filter (default `info`), text or JSON
/// lines. Safe to call more than once (later calls do nothing).
pub fn init_tracing(json: bool) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt().with_env_filter(filter);
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}
