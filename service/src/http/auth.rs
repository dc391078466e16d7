//! Access control for remote editing: API keys, a CORS allow-list and per-key rate limits.
//!
//! - **Keys** live in a file (`--api-keys-file` / `FACEDIT_API_KEYS_FILE`) as hashes, never in
//!   clear: one key per line, `<id> <sha256 of the key, hex> [requests per second]`, `#` starts
//!   a comment. Several keys may be valid at once, so a key is rotated by adding the new line,
//!   moving clients, then deleting the old line. The file is re-read when it changes (checked at
//!   most once a second, on a request) and on SIGHUP; a file that does not parse is refused and
//!   the previous keys stay in force. With no file configured there is no access control (local
//!   use, the default); with a file that cannot be read at start every request is refused.
//! - **Where**: every route under `/v1/` needs a key, the WebSocket upgrade `/v1/session`
//!   included: `Authorization: Bearer <key>`, or `X-API-Key: <key>`, or (the upgrade only, since
//!   browsers cannot set headers on a WebSocket) `?api_key=<key>`. `/healthz`, `/readyz`,
//!   `/metrics` and the editor's static files stay open for probes, scrapers and the page itself.
//! - **Answers**: no key or an unknown key is 401 `unauthorized` (with `WWW-Authenticate:
//!   Bearer`); a browser `Origin` outside the allow-list is 403 `forbidden`; a key over its rate
//!   is 429 `rate_limited`. All carry the JSON error body.
//! - **CORS** (`--cors-origins`): the listed origins get CORS headers (preflights answered);
//!   others get none, and their `/v1` requests, WebSocket upgrades included (which CORS does not
//!   cover), are refused with 403. An empty list means no CORS headers and no Origin check.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, RwLock};
use std::time::{Duration, Instant, SystemTime};

use axum::extract::{Request, State};
use axum::http::{header, HeaderMap, HeaderName, HeaderValue, Method, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use facedit_proto::{ErrorBody, ErrorCode, ErrorDetail};
use sha2::{Digest, Sha256};
use tower_http::cors::{AllowOrigin, CorsLayer};
use tracing::{error, info, warn};

use super::rate::TokenBucket;
use crate::config::Config;

/// Paths that never need a key (probes and scrapers).
const OPEN_PATHS: &[&str] = &["/healthz", "/readyz", "/metrics"];

/// How often, at most, the keys file is checked for a change.
const RECHECK: Duration = Duration::from_secs(1);

/// Why a keys file was refused.
#[derive(Debug, thiserror::Error)]
pub enum KeysError {
    #[error("cannot read the API keys file {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("API keys file line {line}: {message}")]
    Line { line: usize, message: String },
}

/// One accepted key: its id (for logs and rate limits) and the SHA-256 of the key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Key {
    pub id: String,
    pub hash: [u8; 32],
    /// Requests per second for this key (None: the configured default).
    pub per_sec: Option<u32>,
}

/// Parses a keys file: `<id> <sha256 hex> [requests per second]` per line, `#` comments.
pub fn parse_keys(text: &str) -> Result<Vec<Key>, KeysError> {
    let mut keys = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let bad = |message: String| KeysError::Line { line: i + 1, message };
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (id, hex, rate) = match fields.as_slice() {
            [id, hex] => (*id, *hex, None),
            [id, hex, rate] => (*id, *hex, Some(rate.parse::<u32>().map_err(|_| bad(format!("{rate:?} is not a rate")))?)),
            _ => return Err(bad("expected `<id> <sha256 hex> [requests per second]`".into())),
        };
        let hash = parse_hex(hex).ok_or_else(|| bad(format!("key {id:?}: the hash must be 64 hex digits")))?;
        if keys.iter().any(|k: &Key| k.id == id) {
            return Err(bad(format!("key id {id:?} appears twice")));
        }
        keys.push(Key { id: id.to_owned(), hash, per_sec: rate });
    }
    Ok(keys)
}

fn parse_hex(hex: &str) -> Option<[u8; 32]> {
    if hex.len() != 64 || !hex.is_ascii() {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, byte) in out.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(out)
}

/// The SHA-256 of a key, as the keys file stores it (`printf %s KEY | sha256sum`).
pub fn hash_key(key: &str) -> [u8; 32] {
    Sha256::digest(key.as_bytes()).into()
}

/// Equal in time independent of where they differ.
fn same_hash(a: &[u8; 32], b: &[u8; 32]) -> bool {
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// Access control of one router; cheap to clone.
#[derive(Clone)]
pub struct Auth {
    inner: Arc<Inner>,
}

struct Inner {
    file: Option<PathBuf>,
    keys: RwLock<Vec<Key>>,
    /// When the file was last checked, and its (modified, length) then.
    seen: Mutex<(Instant, Option<(SystemTime, u64)>)>,
    buckets: Mutex<HashMap<String, TokenBucket>>,
    per_sec: u32,
    origins: Vec<HeaderValue>,
}

impl Auth {
    /// Access control as configured (off when no keys file is given).
    pub fn from_config(config: &Config) -> Auth {
        let origins = config.cors_origins.iter().filter_map(|o| HeaderValue::from_str(o.trim()).ok()).collect();
        let auth = Auth {
            inner: Arc::new(Inner {
                file: config.api_keys_file.clone(),
                keys: RwLock::new(Vec::new()),
                seen: Mutex::new((Instant::now(), None)),
                buckets: Mutex::new(HashMap::new()),
                per_sec: config.key_requests_per_sec,
                origins,
            }),
        };
        if let Err(err) = auth.reload() {
            error!(cause = %err, "no API key is accepted until the keys file is fixed");
        }
        auth.watch_sighup();
        auth
    }

    /// Whether keys are required.
    pub fn enabled(&self) -> bool {
        self.inner.file.is_some()
    }

    /// Re-reads the keys file; on error the previous keys stay. Returns the number of keys.
    pub fn reload(&self) -> Result<usize, KeysError> {
        let Some(path) = &self.inner.file else { return Ok(0) };
        let stamp = file_stamp(path);
        *lock(&self.inner.seen) = (Instant::now(), stamp);
        let text = std::fs::read_to_string(path)
            .map_err(|source| KeysError::Read { path: path.display().to_string(), source })?;
        let keys = parse_keys(&text)?;
        let n = keys.len();
        *self.inner.keys.write().unwrap_or_else(|p| p.into_inner()) = keys;
        info!(keys = n, file = %path.display(), "API keys loaded");
        Ok(n)
    }

    /// Reloads when the file changed since the last check (checked at most once a second).
    fn reload_if_changed(&self) {
        let Some(path) = &self.inner.file else { return };
        let changed = {
            let mut seen = lock(&self.inner.seen);
            if seen.0.elapsed() < RECHECK {
                return;
            }
            let stamp = file_stamp(path);
            let changed = stamp != seen.1;
            *seen = (Instant::now(), stamp);
            changed
        };
        if changed {
            if let Err(err) = self.reload() {
                warn!(cause = %err, "keeping the previous API keys");
            }
        }
    }

    /// Reloads on SIGHUP, for as long as this access control is in use.
    fn watch_sighup(&self) {
        #[cfg(unix)]
        if self.enabled() && tokio::runtime::Handle::try_current().is_ok() {
            let weak = Arc::downgrade(&self.inner);
            tokio::spawn(async move {
                use tokio::signal::unix::{signal, SignalKind};
                let Ok(mut hup) = signal(SignalKind::hangup()) else { return };
                while hup.recv().await.is_some() {
                    let Some(inner) = weak.upgrade() else { return };
                    if let Err(err) = (Auth { inner }).reload() {
                        warn!(cause = %err, "SIGHUP: keeping the previous API keys");
                    }
                }
            });
        }
    }

    /// The id of the key `token` is, if any (every key is compared, in constant time each).
    fn key_of(&self, token: &str) -> Option<(String, u32)> {
        let hash = hash_key(token);
        let keys = self.inner.keys.read().unwrap_or_else(|p| p.into_inner());
        let found = keys.iter().fold(None, |found, k| if same_hash(&k.hash, &hash) { Some(k) } else { found });
        found.map(|k| (k.id.clone(), k.per_sec.unwrap_or(self.inner.per_sec)))
    }

    /// Checks one request: Origin, key, rate.
    fn check(&self, method: &Method, path: &str, query: Option<&str>, headers: &HeaderMap) -> Result<(), Refusal> {
        if !self.origin_allowed(headers) {
            return Err(Refusal::Forbidden);
        }
        if !self.enabled() || *method == Method::OPTIONS {
            return Ok(());
        }
        self.reload_if_changed();
        let token = token(headers, if path == "/v1/session" { query } else { None }).ok_or(Refusal::NoKey)?;
        let (id, per_sec) = self.key_of(&token).ok_or(Refusal::BadKey)?;
        self.take(&id, per_sec)
    }

    /// Whether the browser origin (if any) may call the API.
    fn origin_allowed(&self, headers: &HeaderMap) -> bool {
        match headers.get(header::ORIGIN) {
            Some(origin) if !self.inner.origins.is_empty() => self.inner.origins.contains(origin),
            _ => true,
        }
    }

    /// One request of key `id` against its bucket.
    fn take(&self, id: &str, per_sec: u32) -> Result<(), Refusal> {
        if per_sec == 0 {
            return Ok(());
        }
        let mut buckets = lock(&self.inner.buckets);
        let bucket = buckets.entry(id.to_owned()).or_insert_with(|| TokenBucket::new(per_sec));
        if bucket.take(per_sec) {
            Ok(())
        } else {
            Err(Refusal::RateLimited { id: id.to_owned(), per_sec })
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// (modified, length) of the file, to notice a change (a replaced Kubernetes Secret included).
fn file_stamp(path: &Path) -> Option<(SystemTime, u64)> {
    let meta = std::fs::metadata(path).ok()?;
    Some((meta.modified().ok()?, meta.len()))
}

/// The key a request carries: `Authorization: Bearer`, `X-API-Key`, or `api_key` in `query`.
fn token(headers: &HeaderMap, query: Option<&str>) -> Option<String> {
    let bearer = headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| {
        let (scheme, rest) = v.trim().split_once(' ')?;
        scheme.eq_ignore_ascii_case("bearer").then(|| rest.trim().to_owned())
    });
    let api_key = || headers.get("x-api-key").and_then(|v| v.to_str().ok()).map(|v| v.trim().to_owned());
    let from_query = || {
        query?.split('&').find_map(|pair| pair.strip_prefix("api_key=")).map(percent_decode)
    };
    bearer.or_else(api_key).or_else(from_query).filter(|t| !t.is_empty())
}

/// Decodes `%XX` escapes and `+` (a key put in a URL by a browser).
fn percent_decode(s: &str) -> String {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = bytes.get(i + 1..i + 3).and_then(|h| std::str::from_utf8(h).ok()).and_then(|h| u8::from_str_radix(h, 16).ok());
        match (bytes[i], hex) {
            (b'%', Some(b)) => {
                out.push(b);
                i += 3;
            }
            (b'+', _) => {
                out.push(b' ');
                i += 1;
            }
            (b, _) => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Why a request was refused.
#[derive(Debug)]
enum Refusal {
    NoKey,
    BadKey,
    Forbidden,
    RateLimited { id: String, per_sec: u32 },
}

impl IntoResponse for Refusal {
    fn into_response(self) -> Response {
        let (status, code, message) = match &self {
            Refusal::NoKey => (StatusCode::UNAUTHORIZED, ErrorCode::Unauthorized,
                "an API key is required: send Authorization: Bearer <key>".to_owned()),
            Refusal::BadKey => (StatusCode::UNAUTHORIZED, ErrorCode::Unauthorized, "the API key is not valid".to_owned()),
            Refusal::Forbidden => (StatusCode::FORBIDDEN, ErrorCode::Forbidden, "this origin may not call the API".to_owned()),
            Refusal::RateLimited { id, per_sec } => (StatusCode::TOO_MANY_REQUESTS, ErrorCode::RateLimited,
                format!("key {id} made more than {per_sec} requests per second")),
        };
        tracing::debug!(code = ?code, message = %message, "refused by access control");
        let body = ErrorBody { error: ErrorDetail { code, message, field: None } };
        let mut response = (status, axum::Json(body)).into_response();
        let headers = response.headers_mut();
        match self {
            Refusal::NoKey | Refusal::BadKey => {
                headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
            }
            Refusal::RateLimited { .. } => {
                headers.insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
            }
            Refusal::Forbidden => {}
        }
        response
    }
}

/// Middleware: refuses `/v1` requests without a valid key (see the module docs).
pub async fn require_key(State(auth): State<Auth>, req: Request, next: Next) -> Response {
    let path = req.uri().path();
    if OPEN_PATHS.contains(&path) || !path.starts_with("/v1/") {
        return next.run(req).await;
    }
    match auth.check(req.method(), path, req.uri().query(), req.headers()) {
        Ok(()) => next.run(req).await,
        Err(refusal) => refusal.into_response(),
    }
}

/// The CORS layer for the configured origins (None when the list is empty).
pub fn cors(config: &Config) -> Option<CorsLayer> {
    let origins: Vec<HeaderValue> = config.cors_origins.iter().filter_map(|o| HeaderValue::from_str(o.trim()).ok()).collect();
    if origins.is_empty() {
        return None;
    }
    let layer = CorsLayer::new()
        .allow_origin(AllowOrigin::list(origins))
        .allow_methods([Method::GET, Method::POST])
        .allow_headers([header::AUTHORIZATION, header::CONTENT_TYPE, header::ACCEPT, HeaderName::from_static("x-api-key")])
        .expose_headers([HeaderName::from_static("x-request-id"), HeaderName::from_static(facedit_proto::BUNDLE_HEADER)])
        .max_age(Duration::from_secs(600));
    Some(layer)
}

#[cfg(test)]
mod tests;
