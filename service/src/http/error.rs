//! `AppError`: the HTTP layer's one error type, with one `IntoResponse` that maps each variant to
//! a status and the body `{"error": {"code", "message", "field"}}`.
//!
//! Client errors go back verbatim and are logged at debug only; server errors are logged with
//! their cause and the client gets a generic message.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use facedit_proto::{ErrorBody, ErrorCode, ErrorDetail};

use crate::pipeline::engine::PipelineError;

/// A boxed server-side cause, logged and never shown to the client.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// Everything a handler or the session loop can fail with.
#[derive(Debug, thiserror::Error)]
pub enum AppError {
    /// The body does not parse, or does not match the schema.
    #[error("{message}")]
    BadRequest {
        field: Option<String>,
        message: String,
    },
    /// The body parses but a value is out of its domain.
    #[error("{message}")]
    Invalid { field: String, message: String },
    #[error("the body is larger than the limit of {limit} bytes")]
    PayloadTooLarge { limit: usize },
    /// `frames`: rows of the body, a CSV's tracking-lost rows included (each one stretches the
    /// timeline the networks run over as much as a frame does).
    #[error("{frames} rows is more than the limit of {limit} (tracking-lost CSV rows count)")]
    TooManyFrames {
        field: String,
        frames: usize,
        limit: usize,
    },
    #[error("unsupported content type {found:?}: this route takes {accepted}")]
    UnsupportedMediaType { found: String, accepted: &'static str },
    #[error("Accept {accept:?} takes none of the formats this route answers ({offered})")]
    NotAcceptable { accept: String, offered: &'static str },
    #[error("no such route")]
    NotFound,
    #[error("this service has no rig: start it with --rig-dir (FACEDIT_RIG_DIR)")]
    NoRig,
    #[error("method not allowed on this route")]
    MethodNotAllowed,
    #[error("more than {limit} messages per second")]
    RateLimited { limit: u32 },
    #[error("the model is not loaded yet, or the service is shutting down")]
    NotReady,
    #[error("every inference slot is busy; retry later")]
    Overloaded,
    #[error("the limit of {limit} open sessions is reached")]
    TooManySessions { limit: usize },
    #[error("open sessions hold too many frames to take {frames} more (budget {budget}); retry later or open a shorter take")]
    SessionFramesBudget { frames: usize, budget: u32 },
    #[error("the request took longer than {secs} s")]
    Timeout { secs: u64 },
    #[error("the request body took longer than {secs} s to arrive")]
    RequestTimeout { secs: u64 },
    #[error("internal error")]
    Internal(#[source] Cause),
}

impl AppError {
    /// A client error on `field`.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// A server error with its cause (logged, not shown).
    pub fn internal(cause: impl Into<Cause>) -> Self {
        Self::Internal(cause.into())
    }

    /// The status this error answers with.
    pub fn status(&self) -> StatusCode {
        match self {
            Self::BadRequest { .. } => StatusCode::BAD_REQUEST,
            Self::Invalid { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::PayloadTooLarge { .. } | Self::TooManyFrames { .. } => {
                StatusCode::PAYLOAD_TOO_LARGE
            }
            Self::UnsupportedMediaType { .. } => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::NotAcceptable { .. } => StatusCode::NOT_ACCEPTABLE,
            Self::NotFound | Self::NoRig => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::RateLimited { .. } => StatusCode::TOO_MANY_REQUESTS,
            Self::NotReady
            | Self::Overloaded
            | Self::TooManySessions { .. }
            | Self::SessionFramesBudget { .. }
            | Self::Timeout { .. } => StatusCode::SERVICE_UNAVAILABLE,
            Self::RequestTimeout { .. } => StatusCode::REQUEST_TIMEOUT,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The wire form of this error (also sent on a WebSocket as an `error` message).
    pub fn detail(&self) -> ErrorDetail {
        let (code, field) = match self {
            Self::BadRequest { field, .. } => (ErrorCode::BadRequest, field.clone()),
            Self::Invalid { field, .. } => (ErrorCode::Invalid, Some(field.clone())),
            Self::PayloadTooLarge { .. } => (ErrorCode::PayloadTooLarge, None),
            Self::TooManyFrames { field, .. } => (ErrorCode::TooManyFrames, Some(field.clone())),
            Self::UnsupportedMediaType { .. } => (ErrorCode::UnsupportedMediaType, None),
            Self::NotAcceptable { .. } => (ErrorCode::NotAcceptable, None),
            Self::NotFound | Self::NoRig => (ErrorCode::NotFound, None),
            Self::MethodNotAllowed => (ErrorCode::MethodNotAllowed, None),
            Self::RateLimited { .. } => (ErrorCode::RateLimited, None),
            Self::NotReady => (ErrorCode::NotReady, None),
            Self::Overloaded => (ErrorCode::Overloaded, None),
            Self::TooManySessions { .. } => (ErrorCode::TooManySessions, None),
            Self::SessionFramesBudget { .. } => (ErrorCode::TooManySessions, None),
            Self::Timeout { .. } => (ErrorCode::Timeout, None),
            Self::RequestTimeout { .. } => (ErrorCode::RequestTimeout, None),
            Self::Internal(_) => (ErrorCode::Internal, None),
        };
        ErrorDetail {
            code,
            message: self.to_string(),
            field,
        }
    }

    /// Logs a server error with its cause; client errors only at debug.
    pub fn log(&self) {
        match self {
            Self::Internal(cause) => tracing::error!(cause = %cause, "internal error"),
            other => tracing::debug!(code = ?other.detail().code, message = %other, "client error"),
        }
    }

    /// Prefixes the field path, for errors found inside a nested body (`animation.` + `fps`).
    pub fn within(self, prefix: &str) -> Self {
        let join = |f: String| match f.chars().next() {
            None => prefix.to_owned(),
            Some('[') => format!("{prefix}{f}"),
            Some(_) => format!("{prefix}.{f}"),
        };
        match self {
            Self::Invalid { field, message } => Self::Invalid {
                field: join(field),
                message,
            },
            Self::TooManyFrames {
                field,
                frames,
                limit,
            } => Self::TooManyFrames {
                field: join(field),
                frames,
                limit,
            },
            Self::BadRequest { field, message } => Self::BadRequest {
                field: field.map(join),
                message,
            },
            other => other,
        }
    }
}

impl IntoResponse for AppError {
    fn into_response(self) -> Response {
        self.log();
        let status = self.status();
        let body = ErrorBody {
            error: self.detail(),
        };
        let mut response = (status, axum::Json(body)).into_response();
        if status == StatusCode::SERVICE_UNAVAILABLE {
            // Overload and start-up are transient: tell well-behaved clients when to come back.
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        response
    }
}

impl From<PipelineError> for AppError {
    fn from(err: PipelineError) -> Self {
        match err {
            PipelineError::Invalid { field, message } => Self::Invalid { field, message },
            other => Self::internal(other),
        }
    }
}

/// Fallback for unknown routes.
pub async fn not_found() -> AppError {
    AppError::NotFound
}

/// Fallback for a known route with the wrong method.
pub async fn method_not_allowed() -> AppError {
    AppError::MethodNotAllowed
}
