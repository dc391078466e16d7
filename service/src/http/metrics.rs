//! Prometheus metrics: request latency per route, inference time per operation, open sessions,
//! frames processed and folded edits; exposed at `GET /metrics` in the text format.

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::extract::{MatchedPath, Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{exponential_buckets, Histogram};
use prometheus_client::registry::Registry;

use super::error::AppError;
use crate::AppState;

/// Labels of the request latency histogram.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RouteLabels {
    method: String,
    /// The matched route (`/v1/edit`), never the raw path, to bound the label set.
    route: String,
    status: u16,
}

/// Labels of the inference metrics: `controls`, `edit`, `clean`, `synthesize`, `session_open`,
/// `session_edit`.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct OpLabels {
    op: &'static str,
}

type Histograms<L> = Family<L, Histogram, fn() -> Histogram>;

/// Every metric of the service, registered once; cheap to share behind an `Arc`.
pub struct Metrics {
    registry: Registry,
    http_latency: Histograms<RouteLabels>,
    inference: Histograms<OpLabels>,
    frames: Family<OpLabels, Counter>,
    sessions: Gauge,
    folded: Counter,
    overloaded: Counter,
}

/// 0.25 ms to about 8 s, doubling: inference on a short window is sub-millisecond.
fn latency_histogram() -> Histogram {
    Histogram::new(exponential_buckets(0.000_25, 2.0, 16))
}

impl Metrics {
    /// Registers every metric under the `facedit_` prefix.
    pub fn new() -> Self {
        let mut registry = Registry::with_prefix("facedit");
        let http_latency: Histograms<RouteLabels> =
            Family::new_with_constructor(latency_histogram as fn() -> Histogram);
        let inference: Histograms<OpLabels> =
            Family::new_with_constructor(latency_histogram as fn() -> Histogram);
        let (frames, sessions) = (Family::default(), Gauge::default());
        let (folded, overloaded) = (Counter::default(), Counter::default());
        registry.register(
            "http_request_duration_seconds",
            "HTTP request latency by route",
            http_latency.clone(),
        );
        registry.register(
            "inference_duration_seconds",
            "Time spent in the pipeline by operation",
            inference.clone(),
        );
        registry.register(
            "frames_processed",
            "Animation frames processed by operation",
            frames.clone(),
        );
        registry.register(
            "active_sessions",
            "WebSocket sessions open now",
            sessions.clone(),
        );
        registry.register(
            "edits_folded",
            "Session edits folded into a later one",
            folded.clone(),
        );
        registry.register(
            "overloaded",
            "Requests and edits refused for lack of an inference slot",
            overloaded.clone(),
        );
        Self {
            registry,
            http_latency,
            inference,
            frames,
            sessions,
            folded,
            overloaded,
        }
    }

    /// Records one HTTP request.
    fn observe_http(&self, method: String, route: String, status: u16, took: Duration) {
        let labels = RouteLabels {
            method,
            route,
            status,
        };
        self.http_latency
            .get_or_create(&labels)
            .observe(took.as_secs_f64());
    }

    /// Records the time of one inference call of `op`.
    pub fn observe_inference(&self, op: &'static str, took: Duration) {
        self.inference
            .get_or_create(&OpLabels { op })
            .observe(took.as_secs_f64());
    }

    /// Counts `frames` frames processed by `op`.
    pub fn count_frames(&self, op: &'static str, frames: usize) {
        self.frames
            .get_or_create(&OpLabels { op })
            .inc_by(frames as u64);
    }

    /// A session opened; the guard marks it closed when dropped.
    pub fn session_opened(self: &Arc<Self>) -> SessionGauge {
        self.sessions.inc();
        SessionGauge(self.clone())
    }

    /// `n` edits were folded into a later one.
    pub fn folded(&self, n: usize) {
        self.folded.inc_by(n as u64);
    }

    /// A request or edit was refused for lack of an inference slot.
    pub fn overloaded(&self) {
        self.overloaded.inc();
    }

    /// The text exposition of every metric.
    pub fn render(&self) -> Result<String, std::fmt::Error> {
        let mut out = String::new();
        prometheus_client::encoding::text::encode(&mut out, &self.registry)?;
        Ok(out)
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

/// Decrements the open-session gauge when the session ends, however it ends.
pub struct SessionGauge(Arc<Metrics>);

impl Drop for SessionGauge {
    fn drop(&mut self) {
        self.0.sessions.dec();
    }
}

/// Middleware: times every request and labels it with its matched route.
pub async fn track(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or("unmatched", MatchedPath::as_str)
        .to_owned();
    let method = req.method().to_string();
    let start = Instant::now();
    let response = next.run(req).await;
    state
        .metrics
        .observe_http(method, route, response.status().as_u16(), start.elapsed());
    response
}

/// `GET /metrics`: the Prometheus text format.
pub async fn render_metrics(State(state): State<AppState>) -> Result<Response, AppError> {
    let text = state.metrics.render().map_err(AppError::internal)?;
    let content_type = "application/openmetrics-text; version=1.0.0; charset=utf-8";
    Ok(([(header::CONTENT_TYPE, content_type)], text).into_response())
}
