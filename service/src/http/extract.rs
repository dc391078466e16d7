//! Request extractors and response bodies whose failures are our error shape.
//!
//! - [`Json`]: a JSON body; a rejection names the offending field (`edits[0].op`).
//! - [`parse_json_document`]: the one JSON reader of REST bodies and WebSocket messages: an
//!   error names the field and says what to fix in JSON's words; an array is no object.
//! - [`AnimationBody`]: an animation sent as JSON or as Live Link Face CSV (`text/csv`).
//! - [`Query`]: a query string, rejected with the field's name.
//! - [`AnimationReply`]: an animation answered as JSON or CSV, after the request's `Accept`.

use std::collections::HashMap;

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
use crate::pipeline::names::column_key;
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
    let reading = req.extensions().get::<super::BodyReading>().cloned().unwrap_or_default();
    reading.start();
    let read = Bytes::from_request(req, state).await;
    reading.done();
    read.map_err(|rejection| {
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

/// Parses a JSON body, naming the field where it failed (see [`parse_json_document`]).
pub fn parse_json<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, AppError> {
    parse_json_document(bytes, "the body")
}

/// Parses one JSON document of type `T`, REST body or WebSocket message alike: an error names
/// the field where it failed and says what to fix in JSON's words (`client_message`); `what`
/// names the document in them (`the body`, `the message`). A JSON array is refused where `T`
/// has an object (`strict`).
pub fn parse_json_document<T: DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, AppError> {
    // A UTF-8 byte-order mark (some Windows editors write one) is no part of the document.
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let de = &mut serde_json::Deserializer::from_slice(bytes);
    let value = serde_path_to_error::deserialize(strict::Objects(&mut *de)).map_err(|err| {
        let path = err.path().clone();
        let err = err.into_inner();
        let field = error_field(bytes, &path, &err.to_string());
        AppError::BadRequest { message: client_message(bytes, what, &err, field.as_deref()), field }
    })?;
    // One document per body: `{..} xx` or `{..}{..}` is not what the client meant to send.
    de.end().map_err(|err| AppError::BadRequest { field: None, message: format!("after the JSON document: {err}") })?;
    Ok(value)
}

/// serde_json's error in words a client who sent JSON knows: no Rust type names (`struct
/// EditRequest` is `a JSON object`), an empty document or one that is not JSON said so, a
/// NaN or Infinity literal explained, an unknown name listed with the names `field` takes.
/// The one place that words JSON errors, for REST bodies and WebSocket messages alike.
fn client_message(bytes: &[u8], what: &str, err: &serde_json::Error, field: Option<&str>) -> String {
    let said = err.to_string();
    // serde_json ends a message with its position; the rewording keeps it at the end.
    let position = (err.line() > 0).then(|| said.rfind(" at line ")).flatten();
    let (said, at) = position.map_or((said.as_str(), ""), |i| said.split_at(i));
    if bytes.trim_ascii().is_empty() {
        return format!("{what} is empty: send a JSON object");
    }
    if (err.is_syntax() || err.is_eof()) && serde_json::from_slice::<serde::de::IgnoredAny>(bytes).is_err() {
        if is_non_finite(token_at(bytes, err.line(), err.column())) {
            return format!("JSON has no NaN or Infinity: values must be finite numbers{at}");
        }
        return format!("{what} is not valid JSON: {}{at}", reworded(said, SYNTAX_WORDS));
    }
    // Valid JSON, yet a syntax error: serde_json's answer to a name (an enum) given as a
    // number, null, a boolean or an array.
    if err.is_syntax() && said == "expected value" {
        return format!("expected a string{at}");
    }
    if let Some(message) = unknown_name(said, field) {
        return format!("{message}{at}");
    }
    format!("{}{at}", without_type_names(&reworded(said, DATA_WORDS)))
}

/// serde_json's words for a document that is not JSON, and the client's.
const SYNTAX_WORDS: &[(&str, &str)] = &[
    ("expected ident", "expected a JSON value"),
    ("expected value", "expected a JSON value"),
    ("EOF while parsing a list", "it ends inside an array"),
    ("EOF while parsing an object", "it ends inside an object"),
    ("EOF while parsing a string", "it ends inside a string"),
    ("EOF while parsing a value", "it ends where a value should be"),
    ("recursion limit exceeded", "it nests arrays or objects more than 128 deep"),
];

/// serde's words for JSON values of the wrong kind, and JSON's.
const DATA_WORDS: &[(&str, &str)] = &[
    ("variant identifier", "a string"),
    ("expected usize", "expected a whole number ≥ 0"),
    ("expected u64", "expected a whole number ≥ 0"),
    ("expected u32", "expected a whole number ≥ 0"),
    ("expected f32", "expected a number"),
    ("expected f64", "expected a number"),
    ("a sequence", "an array"),
    ("invalid type: sequence", "invalid type: array"),
    ("invalid type: map", "invalid type: object"),
];

fn reworded(message: &str, words: &[(&str, &str)]) -> String {
    words.iter().fold(message.to_owned(), |m, (serde, client)| m.replace(serde, client))
}

/// `expected struct Animation` (or an internally tagged enum, an op) is `expected a JSON object`.
fn without_type_names(message: &str) -> String {
    let mut out = message.to_owned();
    for kind in ["expected internally tagged enum ", "expected struct "] {
        while let Some(start) = out.find(kind) {
            let name = &out[start + kind.len()..];
            let len = name.find(|c: char| !(c.is_alphanumeric() || c == '_' || c == ':')).unwrap_or(name.len());
            out.replace_range(start..start + kind.len() + len, "expected a JSON object");
        }
    }
    out
}

/// serde's `unknown variant `xml`, expected `json` or `csv`` as `unknown format "xml";
/// expected json or csv`, named after the field (`op`, `mode`, `type`).
fn unknown_name(message: &str, field: Option<&str>) -> Option<String> {
    let (given, expected) = message.strip_prefix("unknown variant `")?.split_once("`, expected ")?;
    let noun = field.and_then(|f| f.rsplit('.').next()).and_then(|f| f.split('[').next()).filter(|n| !n.is_empty());
    Some(format!("unknown {} {given:?}; expected {}", noun.unwrap_or("name"), expected.replace('`', "")))
}

/// The word of `bytes` at serde_json's error position (1-based line, byte column, pointing
/// at or just past it): the run of letters, digits, signs and dots there.
fn token_at(bytes: &[u8], line: usize, column: usize) -> &[u8] {
    let line_start: usize = bytes.split(|&b| b == b'\n').take(line.saturating_sub(1)).map(|l| l.len() + 1).sum();
    let at = (line_start + column.saturating_sub(1)).min(bytes.len());
    let in_word = |b: &u8| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'+' | b'.');
    let start = bytes[..at].iter().rposition(|b| !in_word(b)).map_or(0, |i| i + 1);
    let end = bytes[at..].iter().position(|b| !in_word(b)).map_or(bytes.len(), |i| at + i);
    &bytes[start..end]
}

/// `NaN`, `Infinity`, `-Infinity` (Python's, JavaScript's) or `nan`, `inf` (C's): numbers JSON
/// does not have.
fn is_non_finite(token: &[u8]) -> bool {
    let unsigned = token.strip_prefix(b"-").or_else(|| token.strip_prefix(b"+")).unwrap_or(token);
    [&b"nan"[..], b"inf", b"infinity"].iter().any(|word| unsigned.eq_ignore_ascii_case(word))
}

/// The field a JSON parse error is about: its path without the segments serde could not name
/// (`?`, e.g. in a syntax error), the field a missing, unknown or duplicate field error names
/// appended, else inside an edit op the op's own field. None at the document's root.
fn error_field(bytes: &[u8], path: &serde_path_to_error::Path, message: &str) -> Option<String> {
    let mut field = path.to_string().split('.').filter(|s| !s.is_empty() && *s != "?").collect::<Vec<_>>().join(".");
    let named = ["missing field `", "unknown field `", "duplicate field `"]
        .iter()
        .find_map(|p| message.strip_prefix(p).and_then(|rest| rest.split('`').next()));
    // An unknown field's path already ends at it; a missing one's at its parent.
    let named = named.filter(|name| field.rsplit('.').next() != Some(*name));
    // The name first: the op read again as a JSON value has lost a duplicate field.
    if let Some(inner) = named.map(str::to_owned).or_else(|| inside_edit_op(bytes, path)) {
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
    check_csv_header(&anim.names)?;
    Ok(anim)
}

/// Refuses a CSV header that names one channel twice (by [`column_key`], as `ChannelMap`
/// does), naming the column as the header spells it: the pipeline would refuse it too, but
/// only after a full inference pass, and by `names[i]`, which names no CSV column.
fn check_csv_header(names: &[String]) -> Result<(), AppError> {
    let mut seen: HashMap<String, &str> = HashMap::new();
    for name in names {
        let key = column_key(name);
        if key.is_empty() {
            continue; // a blank column is livelink's and the pipeline's to name
        }
        if let Some(first) = seen.insert(key, name) {
            return Err(AppError::invalid(
                name.trim(),
                format!("duplicate column {name:?} in the CSV header (the same channel as {first:?})"),
            ));
        }
    }
    Ok(())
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

/// A deserializer that refuses a JSON array where an object is expected. serde reads a struct
/// from a sequence too, its fields by position, so `[]` would pass as an object whose fields
/// all have defaults (an edit request, a lock on everything). [`Objects`] wraps a deserializer
/// and everything it hands on (the values inside maps, arrays and options), and only changes
/// what a struct, or an internally tagged enum (an edit op), does with a sequence.
///
/// Not reached: the values serde buffers and replays itself (the fields of an internally tagged
/// enum: an op's have no struct inside) and an externally tagged enum's payload (every such
/// enum in `proto` is unit-only). The WebSocket's messages are read as plain structs
/// (`session::parse_message`), so their fields are reached.
mod strict {
    use serde::de::{self, DeserializeSeed, Deserializer, EnumAccess, MapAccess, SeqAccess, Visitor};
    use std::fmt::{self, Write};

    /// `D`, refusing arrays where an object is expected.
    pub struct Objects<D>(pub D);

    /// What a visitor was asked to read, so what it may do with an array.
    #[derive(Clone, Copy)]
    enum Asked {
        Struct,
        /// Any value: an internally tagged enum (refuses arrays), a buffer or a `Value` (takes them).
        Any,
        Other,
    }

    /// A visitor, or the map, sequence or seed it is given, whose inner values are read through
    /// [`Objects`].
    struct Wrap<V>(V, Asked);

    fn wrap<V>(inner: V) -> Wrap<V> {
        Wrap(inner, Asked::Other)
    }

    macro_rules! deserialize {
        ($($method:ident($($arg:ident: $ty:ty),*) $asked:ident;)*) => {$(
            fn $method<V: Visitor<'de>>(self, $($arg: $ty,)* visitor: V) -> Result<V::Value, D::Error> {
                self.0.$method($($arg,)* Wrap(visitor, Asked::$asked))
            }
        )*};
    }

    impl<'de, D: Deserializer<'de>> Deserializer<'de> for Objects<D> {
        type Error = D::Error;

        deserialize! {
            deserialize_any() Any;
            deserialize_struct(name: &'static str, fields: &'static [&'static str]) Struct;
            deserialize_bool() Other; deserialize_i8() Other; deserialize_i16() Other;
            deserialize_i32() Other; deserialize_i64() Other; deserialize_i128() Other;
            deserialize_u8() Other; deserialize_u16() Other; deserialize_u32() Other;
            deserialize_u64() Other; deserialize_u128() Other; deserialize_f32() Other;
            deserialize_f64() Other; deserialize_char() Other; deserialize_str() Other;
            deserialize_string() Other; deserialize_bytes() Other; deserialize_byte_buf() Other;
            deserialize_option() Other; deserialize_unit() Other; deserialize_seq() Other;
            deserialize_map() Other; deserialize_identifier() Other; deserialize_ignored_any() Other;
            deserialize_unit_struct(name: &'static str) Other;
            deserialize_newtype_struct(name: &'static str) Other;
            deserialize_tuple(len: usize) Other;
            deserialize_tuple_struct(name: &'static str, len: usize) Other;
            deserialize_enum(name: &'static str, variants: &'static [&'static str]) Other;
        }

        fn is_human_readable(&self) -> bool {
            self.0.is_human_readable()
        }
    }

    macro_rules! visit {
        ($($method:ident: $ty:ty),*) => {$(
            fn $method<E: de::Error>(self, v: $ty) -> Result<V::Value, E> {
                self.0.$method(v)
            }
        )*};
    }

    impl<'de, V: Visitor<'de>> Visitor<'de> for Wrap<V> {
        type Value = V::Value;

        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            self.0.expecting(f)
        }

        visit! {
            visit_bool: bool, visit_i8: i8, visit_i16: i16, visit_i32: i32, visit_i64: i64,
            visit_i128: i128, visit_u8: u8, visit_u16: u16, visit_u32: u32, visit_u64: u64,
            visit_u128: u128, visit_f32: f32, visit_f64: f64, visit_char: char,
            visit_str: &str, visit_borrowed_str: &'de str, visit_string: String,
            visit_bytes: &[u8], visit_borrowed_bytes: &'de [u8], visit_byte_buf: Vec<u8>
        }

        fn visit_none<E: de::Error>(self) -> Result<V::Value, E> {
            self.0.visit_none()
        }

        fn visit_unit<E: de::Error>(self) -> Result<V::Value, E> {
            self.0.visit_unit()
        }

        fn visit_some<D: Deserializer<'de>>(self, deserializer: D) -> Result<V::Value, D::Error> {
            self.0.visit_some(Objects(deserializer))
        }

        fn visit_newtype_struct<D: Deserializer<'de>>(self, deserializer: D) -> Result<V::Value, D::Error> {
            self.0.visit_newtype_struct(Objects(deserializer))
        }

        fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<V::Value, A::Error> {
            // An internally tagged enum reads any value, and a sequence's first element as its
            // tag; on the wire it is an object. serde tells it apart by nothing but its
            // description, read only here, when an array comes (the tests on `edits[0]` pin it).
            let object = match self.1 {
                Asked::Struct => true,
                Asked::Any => describes(&self.0, "internally tagged enum"),
                Asked::Other => false,
            };
            if object {
                return Err(de::Error::custom("expected a JSON object, got an array"));
            }
            self.0.visit_seq(wrap(seq))
        }

        fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<V::Value, A::Error> {
            self.0.visit_map(wrap(map))
        }

        fn visit_enum<A: EnumAccess<'de>>(self, data: A) -> Result<V::Value, A::Error> {
            self.0.visit_enum(data)
        }
    }

    impl<'de, A: SeqAccess<'de>> SeqAccess<'de> for Wrap<A> {
        type Error = A::Error;

        fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, A::Error> {
            self.0.next_element_seed(wrap(seed))
        }

        fn size_hint(&self) -> Option<usize> {
            self.0.size_hint()
        }
    }

    impl<'de, A: MapAccess<'de>> MapAccess<'de> for Wrap<A> {
        type Error = A::Error;

        fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, A::Error> {
            self.0.next_key_seed(wrap(seed))
        }

        fn next_value_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<T::Value, A::Error> {
            self.0.next_value_seed(wrap(seed))
        }

        fn size_hint(&self) -> Option<usize> {
            self.0.size_hint()
        }
    }

    impl<'de, T: DeserializeSeed<'de>> DeserializeSeed<'de> for Wrap<T> {
        type Value = T::Value;

        fn deserialize<D: Deserializer<'de>>(self, deserializer: D) -> Result<T::Value, D::Error> {
            self.0.deserialize(Objects(deserializer))
        }
    }

    /// Whether `visitor`'s description starts with `prefix`, read without allocating: the
    /// writer stops at the first byte that differs, or once the prefix is matched.
    fn describes<'de, V: Visitor<'de>>(visitor: &V, prefix: &str) -> bool {
        struct Expecting<'a, V>(&'a V);
        impl<'de, V: Visitor<'de>> fmt::Display for Expecting<'_, V> {
            fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
                self.0.expecting(f)
            }
        }
        /// The part of the prefix not yet matched.
        struct Rest<'a>(&'a [u8]);
        impl Write for Rest<'_> {
            fn write_str(&mut self, s: &str) -> fmt::Result {
                let n = s.len().min(self.0.len());
                if s.as_bytes()[..n] != self.0[..n] {
                    return Err(fmt::Error);
                }
                self.0 = &self.0[n..];
                if self.0.is_empty() { Err(fmt::Error) } else { Ok(()) }
            }
        }
        let mut rest = Rest(prefix.as_bytes());
        // An error is the writer stopping early; what it matched is the answer.
        let _ = write!(rest, "{}", Expecting(visitor));
        rest.0.is_empty()
    }
}
