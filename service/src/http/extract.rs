//! Request extractors and response bodies whose failures are our error shape.
//!
//! - [`Json`]: a JSON body; a rejection names the offending field (`edits[0].op`).
//! - [`AnimationBody`]: an animation sent as JSON or as Live Link Face CSV (`text/csv`).
//! - [`Query`]: a query string, rejected with the field's name.
//! - [`AnimationReply`]: an animation answered as JSON or CSV, after the request's `Accept`.

use axum::body::Bytes;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::request::Parts;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use facedit_proto as wire;
use serde::de::DeserializeOwned;
use serde::Serialize;

use super::convert;
use super::error::AppError;
use crate::pipeline::anim::Animation;
use crate::pipeline::livelink;
use crate::AppState;

/// A body format: JSON or Live Link Face CSV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Json,
    Csv,
}

impl Format {
    /// The format of the request body, from its `Content-Type`.
    fn of_body(headers: &HeaderMap) -> Result<Format, AppError> {
        let found = headers
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let essence = found
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        match essence.as_str() {
            "application/json" => Ok(Format::Json),
            "text/csv" => Ok(Format::Csv),
            _ => Err(AppError::UnsupportedMediaType {
                found: found.to_owned(),
                accepted: "application/json or text/csv",
            }),
        }
    }

    /// The answer format the client asked for with `Accept`, else `default`: the format with
    /// the higher q-value wins, then the one listed first, then `default` (both through the
    /// same `*/*`). 406 when the header accepts neither (`q=0`, or only other types).
    pub fn accepted(headers: &HeaderMap, default: Format) -> Result<Format, AppError> {
        let Some(accept) = accept_header(headers) else { return Ok(default) };
        let (csv, json) = (preference(&accept, Format::Csv), preference(&accept, Format::Json));
        match (csv.filter(|p| p.q > 0.0), json.filter(|p| p.q > 0.0)) {
            (None, None) => Err(AppError::NotAcceptable { accept, offered: "application/json or text/csv" }),
            (Some(_), None) => Ok(Format::Csv),
            (None, Some(_)) => Ok(Format::Json),
            (Some(c), Some(j)) if c.q != j.q => Ok(if c.q > j.q { Format::Csv } else { Format::Json }),
            (Some(c), Some(j)) if c.position != j.position => Ok(if c.position < j.position { Format::Csv } else { Format::Json }),
            _ => Ok(default),
        }
    }

    /// For a route that answers JSON only: 406 unless `Accept` (when given) takes JSON.
    pub fn require_json(headers: &HeaderMap) -> Result<(), AppError> {
        match accept_header(headers) {
            Some(accept) if !preference(&accept, Format::Json).is_some_and(|p| p.q > 0.0) => {
                Err(AppError::NotAcceptable { accept, offered: "application/json only" })
            }
            _ => Ok(()),
        }
    }

    /// The field of a request that carries an animation in this format.
    pub fn body_field(self) -> &'static str {
        match self {
            Format::Json => "animation",
            Format::Csv => "animation_csv",
        }
    }

    fn media_type(self) -> (&'static str, &'static str) {
        match self {
            Format::Json => ("application", "json"),
            Format::Csv => ("text", "csv"),
        }
    }
}

/// The `Accept` header's ranges (every `Accept` line joined), `None` when absent or blank.
fn accept_header(headers: &HeaderMap) -> Option<String> {
    let lines: Vec<&str> = headers.get_all(header::ACCEPT).iter().filter_map(|v| v.to_str().ok()).collect();
    let accept = lines.join(", ");
    (!accept.trim().is_empty()).then_some(accept)
}

/// How an `Accept` header weighs one format: the q-value of the most specific range that
/// matches it (`text/csv` over `text/*` over `*/*`, RFC 9110 12.5.1) and where that range is.
#[derive(Debug, Clone, Copy)]
struct Preference {
    q: f32,
    position: usize,
}

fn preference(accept: &str, format: Format) -> Option<Preference> {
    let (ty, sub) = format.media_type();
    let mut best: Option<(u8, Preference)> = None;
    for (position, range) in accept.split(',').enumerate() {
        let mut parts = range.split(';').map(str::trim);
        let media = parts.next().unwrap_or("").to_ascii_lowercase();
        let Some((rt, rs)) = media.split_once('/') else { continue };
        let specificity = match (rt == ty, rs == sub) {
            (true, true) => 2,
            (true, false) if rs == "*" => 1,
            _ if rt == "*" && rs == "*" => 0,
            _ => continue,
        };
        let q = parts
            .find_map(|p| p.to_ascii_lowercase().strip_prefix("q=").and_then(|v| v.trim().parse::<f32>().ok()))
            .unwrap_or(1.0);
        if best.is_none_or(|(s, _)| specificity > s) {
            best = Some((specificity, Preference { q, position }));
        }
    }
    best.map(|(_, p)| p)
}

/// Reads the body up to the configured limit; a longer one is 413.
async fn body_bytes(req: Request, state: &AppState) -> Result<Bytes, AppError> {
    let limit = state.config.max_body_bytes;
    // A declared length over the limit is refused at once, not after waiting for the body.
    let declared = req.headers().get(header::CONTENT_LENGTH).and_then(|v| v.to_str().ok()?.parse::<u64>().ok());
    if declared.is_some_and(|len| len > limit as u64) {
        return Err(AppError::PayloadTooLarge { limit });
    }
    // Bodies are read as sent: a compressed one would only fail later as bad JSON or CSV.
    if let Some(encoding) = req.headers().get(header::CONTENT_ENCODING).filter(|v| !v.as_bytes().eq_ignore_ascii_case(b"identity")) {
        let found = encoding.to_str().unwrap_or("?").to_owned();
        return Err(AppError::UnsupportedMediaType { found: format!("content-encoding {found}"), accepted: "uncompressed bodies only" });
    }
    Bytes::from_request(req, state).await.map_err(|rejection| {
        if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
            AppError::PayloadTooLarge {
                limit: state.config.max_body_bytes,
            }
        } else {
            AppError::BadRequest {
                field: None,
                message: rejection.body_text(),
            }
        }
    })
}

/// Parses JSON, naming the field where it failed.
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, AppError> {
    // A UTF-8 byte-order mark (some Windows editors write one) is no part of the document.
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(&mut *de).map_err(|err| {
        let (path, message) = (err.path().clone(), err.into_inner().to_string());
        AppError::BadRequest { field: error_field(bytes, &path, &message), message }
    })?;
    // One document per body: `{..} xx` or `{..}{..}` is not what the client meant to send.
    de.end().map_err(|err| AppError::BadRequest { field: None, message: format!("after the JSON document: {err}") })?;
    Ok(value)
}

/// The field a JSON parse error is about: its path without the segments serde could not name
/// (`?`, e.g. in a syntax error), the field a missing, unknown or duplicate field error names
/// appended, and inside an edit op the op's own field. None at the document's root.
fn error_field(bytes: &[u8], path: &serde_path_to_error::Path, message: &str) -> Option<String> {
    let mut field = path.to_string().split('.').filter(|s| !s.is_empty() && *s != "?").collect::<Vec<_>>().join(".");
    let named = ["missing field `", "unknown field `", "duplicate field `"]
        .iter()
        .find_map(|p| message.strip_prefix(p).and_then(|rest| rest.split('`').next()));
    // An unknown field's path already ends at it; a missing one's at its parent.
    let named = named.filter(|name| field.rsplit('.').next() != Some(*name));
    if let Some(inner) = inside_edit_op(bytes, path).or(named.map(str::to_owned)) {
        field = join_field(&field, &inner);
    }
    (!field.is_empty()).then_some(field)
}

fn join_field(path: &str, name: &str) -> String {
    if path.is_empty() { name.to_owned() } else { format!("{path}.{name}") }
}

/// When a parse error's path ends at an edit op (an object with an `op`), the op's own field:
/// serde loses the path inside a tagged enum, so `edits[1]` becomes `edits[1].amount`.
fn inside_edit_op(bytes: &[u8], path: &serde_path_to_error::Path) -> Option<String> {
    use serde_path_to_error::Segment;
    let root: serde_json::Value = serde_json::from_slice(bytes).ok()?;
    let node = path.iter().try_fold(&root, |node, segment| match segment {
        Segment::Seq { index } => node.get(index),
        Segment::Map { key } => node.get(key),
        Segment::Enum { .. } | Segment::Unknown => None,
    })?;
    node.get("op")?;
    wire::op_error_field(node)
}

/// A JSON body of type `T` (requires `Content-Type: application/json`).
pub struct Json<T>(pub T);

impl<T: DeserializeOwned> FromRequest<AppState> for Json<T> {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        if !matches!(Format::of_body(req.headers()), Ok(Format::Json)) {
            let found = req.headers().get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok()).unwrap_or("").to_owned();
            return Err(AppError::UnsupportedMediaType { found, accepted: "application/json only" });
        }
        Ok(Json(parse_json(&body_bytes(req, state).await?)?))
    }
}

impl<T: Serialize> IntoResponse for Json<T> {
    fn into_response(self) -> Response {
        axum::Json(self.0).into_response()
    }
}

/// An animation body, JSON or CSV, checked against the frame limit; `reply` is the format the
/// answer should take (the `Accept` header, else the body's own format).
pub struct AnimationBody {
    pub anim: Animation,
    pub reply: Format,
}

impl FromRequest<AppState> for AnimationBody {
    type Rejection = AppError;

    async fn from_request(req: Request, state: &AppState) -> Result<Self, Self::Rejection> {
        let format = Format::of_body(req.headers())?;
        let reply = Format::accepted(req.headers(), format)?;
        let bytes = body_bytes(req, state).await?;
        let anim = match format {
            Format::Json => convert::animation_in(parse_json(&bytes)?, state.config.max_frames)?,
            Format::Csv => csv_animation(&bytes, state.config.max_frames)?,
        };
        Ok(AnimationBody { anim, reply })
    }
}

/// Parses Live Link Face CSV and checks the frame limit.
pub fn csv_animation(bytes: &[u8], max_frames: usize) -> Result<Animation, AppError> {
    let text = std::str::from_utf8(bytes).map_err(|e| AppError::BadRequest {
        field: None,
        message: format!("CSV is not UTF-8: {e}"),
    })?;
    // Over the limit in rows already: refused before a full parse (a hostile body must not
    // cost one, nor be judged on what the parse finds first). Tracking-lost rows count: each
    // stretches the timeline the networks run over as a frame does, so a body of them alone
    // would buy unbounded work.
    let rows = text.lines().filter(|l| !l.trim().is_empty()).count().saturating_sub(1);
    if rows > max_frames {
        return Err(AppError::TooManyFrames { field: "frames".into(), frames: rows, limit: max_frames });
    }
    let anim = livelink::parse(text, None)?;
    if anim.len() + anim.lost.len() > max_frames {
        return Err(AppError::TooManyFrames {
            field: "frames".into(),
            frames: anim.len() + anim.lost.len(),
            limit: max_frames,
        });
    }
    Ok(anim)
}

/// The animation of a body that carries it either as JSON (`animation`) or as CSV text
/// (`animation_csv`): exactly one of them. Returns it with the format it came in.
pub fn animation_source(
    animation: Option<wire::Animation>,
    csv: Option<String>,
    max_frames: usize,
) -> Result<(Animation, Format), AppError> {
    match (animation, csv) {
        (Some(a), None) => {
            let anim = convert::animation_in(a, max_frames).map_err(|e| e.within("animation"))?;
            Ok((anim, Format::Json))
        }
        (None, Some(csv)) => {
            let anim =
                csv_animation(csv.as_bytes(), max_frames).map_err(|e| e.within("animation_csv"))?;
            Ok((anim, Format::Csv))
        }
        _ => Err(AppError::invalid(
            "animation",
            "give exactly one of animation or animation_csv",
        )),
    }
}

/// A route that answers JSON only: 406 before anything else unless `Accept` (when given) takes
/// JSON ([`Format::require_json`]).
pub struct JsonOnly;

impl<S: Send + Sync> FromRequestParts<S> for JsonOnly {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        Format::require_json(&parts.headers).map(|()| JsonOnly)
    }
}

/// A query string of type `T`; a rejection names the parameter when it can.
pub struct Query<T>(pub T);

impl<T: DeserializeOwned + Send, S: Send + Sync> FromRequestParts<S> for Query<T> {
    type Rejection = AppError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, Self::Rejection> {
        let pairs = form_urlencoded::parse(parts.uri.query().unwrap_or("").as_bytes());
        serde_path_to_error::deserialize(serde_urlencoded::Deserializer::new(pairs)).map(Query).map_err(|err| {
            // The parameter's name when the error is about one (`strength`, also an unknown or
            // repeated one), else the query.
            let (path, message) = (err.path().to_string(), err.into_inner().to_string());
            let named = ["unknown field `", "duplicate field `"].iter().find_map(|p| message.strip_prefix(p)?.split('`').next());
            let field = match (path.as_str(), named) {
                ("" | ".", Some(name)) => name.to_owned(),
                ("" | ".", None) => "query".to_owned(),
                (path, _) => path.to_owned(),
            };
            AppError::BadRequest { field: Some(field), message: format!("query string: {message}") }
        })
    }
}

/// An animation answer in the requested format; CSV keeps timecodes and rotation columns.
pub struct AnimationReply {
    pub anim: Animation,
    pub format: Format,
}

impl IntoResponse for AnimationReply {
    fn into_response(self) -> Response {
        match self.format {
            Format::Json => axum::Json(convert::animation_out(&self.anim)).into_response(),
            Format::Csv => match livelink::write(&self.anim) {
                Ok(text) => {
                    ([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], text).into_response()
                }
                Err(err) => AppError::from(err).into_response(),
            },
        }
    }
}
