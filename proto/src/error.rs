//! The error body: every 4xx and 5xx answer is `{"error": {"code", "message", "field"}}`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The body of every error answer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

/// What went wrong, and where.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ErrorDetail {
    /// Machine-readable kind of error.
    pub code: ErrorCode,
    /// Human-readable explanation; generic for server errors.
    pub message: String,
    /// Path of the offending field in the request (`edits[2].control`, `frames[10][3]`), or null.
    pub field: Option<String>,
}

/// Machine-readable error kinds, with the HTTP status each one answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// 400: the body is not valid JSON / CSV or does not match the schema.
    BadRequest,
    /// 422: the body parses but a value is invalid (NaN, ragged rows, unknown control, range).
    Invalid,
    /// 413: the body is larger than the configured limit.
    PayloadTooLarge,
    /// 413: more frames than the configured limit.
    TooManyFrames,
    /// 415: neither `application/json` nor `text/csv`.
    UnsupportedMediaType,
    /// 406: the `Accept` header takes none of the formats the route answers.
    NotAcceptable,
    /// 404: no such route.
    NotFound,
    /// 405: the route exists with another method.
    MethodNotAllowed,
    /// 401: no API key, or one that is not valid (when access control is on).
    Unauthorized,
    /// 403: the request's browser origin is not in the allow-list.
    Forbidden,
    /// 429: more WebSocket messages, or requests of one API key, per second than the limit.
    RateLimited,
    /// 503: the bundle is not loaded yet, or the service is shutting down.
    NotReady,
    /// 503: every inference slot is busy; retry later.
    Overloaded,
    /// 503: the open-session limit is reached.
    TooManySessions,
    /// 503: the request took longer than the configured timeout.
    Timeout,
    /// 408: the client took longer than the request timeout to send its body (its own
    /// slowness, not the server's: no Retry-After).
    RequestTimeout,
    /// 500: a server error; details are in the server log only.
    Internal,
}
