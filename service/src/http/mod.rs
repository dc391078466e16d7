//! The HTTP layer: routes, handlers, errors, bodies, limits, metrics and the WebSocket session.
//!
//! # Layout
//! - [`error`]: `AppError`, the one error type, and its JSON body.
//! - [`extract`]: JSON / CSV extractors and answers whose failures are `AppError`s.
//! - [`convert`]: wire types ⇄ pipeline types, with every field-naming check.
//! - [`handlers`]: the REST handlers.
//! - [`session`]: the WebSocket session loop.
//! - [`inference`]: bounded, off-thread execution of pipeline calls (503 when saturated).
//! - [`metrics`]: Prometheus metrics and their middleware.
//! - [`rig`]: the reference rig's description and binary geometry.

pub mod auth;
pub mod convert;
pub mod error;
pub mod extract;
pub mod handlers;
pub mod inference;
pub mod metrics;
mod rate;
pub mod rig;
pub mod session;
#[cfg(test)]
mod tests;

use axum::extract::{DefaultBodyLimit, MatchedPath, Request};
use axum::http::HeaderValue;
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{any, get, post, MethodRouter};
use axum::Router;
use tower::ServiceBuilder;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::services::ServeDir;
use tower_http::trace::{DefaultOnResponse, TraceLayer};
use tracing::{info_span, Level};

use crate::AppState;
use error::AppError;
use facedit_proto as wire;

/// Every route, with limits, metrics, request ids and tracing.
pub fn router(state: AppState) -> Router {
    let body_limit = state.config.max_body_bytes;
    let routes = Router::new()
        .route("/v1/controls", post(handlers::measure_controls))
        .route("/v1/edit", post(handlers::edit_animation))
        .route("/v1/clean", post(handlers::clean_animation))
        .route("/v1/synthesize", post(handlers::synthesize_animation))
        .route("/v1/model", get(handlers::describe_model))
        .route("/v1/version", get(handlers::report_version))
        .route("/v1/openapi.json", get(handlers::openapi_document))
        .route("/v1/session", get(session::open_session))
        .route("/v1/rig", get(rig::describe_rig))
        .route(rig::GEOMETRY_PATH, get(rig::rig_geometry))
        .route("/healthz", get(handlers::liveness))
        .route("/readyz", get(handlers::readiness))
        .route("/metrics", get(metrics::render_metrics))
        .fallback_service(editor_files(&state))
        .method_not_allowed_fallback(error::method_not_allowed);
    // Layers listed outermost first: the request id exists before the span that records it.
    let layers = ServiceBuilder::new()
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
        .layer(
            TraceLayer::new_for_http()
                .make_span_with(request_span)
                .on_response(DefaultOnResponse::new().level(Level::INFO)),
        )
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(middleware::from_fn_with_state(
            state.clone(),
            metrics::track,
        ))
        .layer(middleware::from_fn_with_state(auth::Auth::from_config(&state.config), auth::require_key))
        // Inside the key check: a refused caller learns nothing of the model.
        .layer(middleware::from_fn_with_state(state.clone(), name_the_model))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            request_timeout,
        ))
        .layer(DefaultBodyLimit::max(body_limit));
    let cors = tower::util::option_layer(auth::cors(&state.config));
    routes.layer(layers).layer(cors).with_state(state)
}

/// The web editor's files; anything else not routed is our JSON 404.
fn editor_files(state: &AppState) -> ServeDir<MethodRouter> {
    ServeDir::new(&state.config.static_dir)
        .call_fallback_on_method_not_allowed(true)
        .fallback(any(error::not_found))
}

/// The span of one request: method, matched route (not the raw path) and request id.
fn request_span(req: &Request) -> tracing::Span {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or("unmatched", MatchedPath::as_str);
    let id = req
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    info_span!("request", method = %req.method(), route, request_id = id)
}

/// Names the model behind every answer once the bundle is loaded ([`wire::BUNDLE_HEADER`]).
async fn name_the_model(axum::extract::State(state): axum::extract::State<AppState>, req: Request, next: Next) -> Response {
    let mut response = next.run(req).await;
    if let Ok(engine) = state.engine() {
        if let Ok(value) = HeaderValue::from_str(&engine.bundle().digest) {
            response.headers_mut().insert(wire::BUNDLE_HEADER, value);
        }
    }
    response
}

/// Whether a request's body is still being read, so that a timeout can tell the client's
/// slowness (408) from the server's (503).
#[derive(Clone, Default)]
pub(crate) struct BodyReading(std::sync::Arc<std::sync::atomic::AtomicU8>);

impl BodyReading {
    const READING: u8 = 1;
    const READ: u8 = 2;

    /// The body started to arrive.
    pub(crate) fn start(&self) {
        self.0.store(Self::READING, std::sync::atomic::Ordering::Relaxed);
    }

    /// The body is in (or was refused).
    pub(crate) fn done(&self) {
        self.0.store(Self::READ, std::sync::atomic::Ordering::Relaxed);
    }

    fn reading(&self) -> bool {
        self.0.load(std::sync::atomic::Ordering::Relaxed) == Self::READING
    }
}

/// Answers 503 `timeout` when a request takes longer than the configured limit, or 408
/// `request_timeout` when the time ran out while its body was still arriving (a slow client
/// must not read as an overloaded server, nor be invited to retry). The session route is not
/// affected: its upgrade answers at once and the session runs on its own task.
async fn request_timeout(
    axum::extract::State(state): axum::extract::State<AppState>,
    mut req: Request,
    next: Next,
) -> Response {
    let limit = state.config.request_timeout();
    let reading = BodyReading::default();
    req.extensions_mut().insert(reading.clone());
    match tokio::time::timeout(limit, next.run(req)).await {
        Ok(response) => response,
        Err(_) if reading.reading() => AppError::RequestTimeout { secs: limit.as_secs() }.into_response(),
        Err(_) => AppError::Timeout {
            secs: limit.as_secs(),
        }
        .into_response(),
    }
}
