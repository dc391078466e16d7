//! Access-control tests: the whole router with `oneshot`, keys in a temporary file.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use axum::body::{to_bytes, Body};
use axum::http::{header, Request, StatusCode};
use axum::Router;
use facedit_proto::{self as wire, ErrorBody, ErrorCode};
use tower::ServiceExt;

use super::*;
use crate::pipeline::engine::Engine;
use crate::pipeline::testutil::{synthetic_bundle, synthetic_models};
use crate::AppState;

const KEY: &str = "editor-secret-1";
const NEW_KEY: &str = "editor-secret-2";

fn hex(key: &str) -> String {
    hash_key(key).iter().map(|b| format!("{b:02x}")).collect()
}

/// A fresh keys file with `lines`.
fn keys_file(lines: &str) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let path = std::env::temp_dir().join(format!("facedit-keys-{}-{n}", std::process::id()));
    std::fs::write(&path, lines).expect("write keys");
    path
}

fn app(file: Option<PathBuf>, origins: &[&str], per_sec: u32) -> Router {
    let mut config = Config::from_defaults();
    config.api_keys_file = file;
    config.cors_origins = origins.iter().map(|s| s.to_string()).collect();
    config.key_requests_per_sec = per_sec;
    let bundle = synthetic_bundle();
    let models = synthetic_models(&bundle);
    let engine = Engine::new(Arc::new(bundle), Arc::new(models)).expect("engine");
    crate::router(AppState::with_engine(config, engine))
}

async fn call(app: &Router, req: Request<Body>) -> (StatusCode, axum::http::HeaderMap, Vec<u8>) {
    let res = app.clone().oneshot(req).await.expect("infallible");
    let (parts, body) = res.into_parts();
    (parts.status, parts.headers, to_bytes(body, usize::MAX).await.expect("body").to_vec())
}

fn get(uri: &str, headers: &[(&str, &str)]) -> Request<Body> {
    let mut req = Request::get(uri);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    req.body(Body::empty()).expect("request")
}

/// Every protected route, as a request carrying `headers`.
fn protected(headers: &[(&str, &str)]) -> Vec<Request<Body>> {
    let mut reqs: Vec<Request<Body>> = ["/v1/model", "/v1/version", "/v1/openapi.json"].iter().map(|u| get(u, headers)).collect();
    let upgrade = [("connection", "upgrade"), ("upgrade", "websocket"), ("sec-websocket-version", "13"),
        ("sec-websocket-key", "dGhlIHNhbXBsZSBub25jZQ==")];
    let mut ws: Vec<(&str, &str)> = upgrade.to_vec();
    ws.extend_from_slice(headers);
    reqs.push(get("/v1/session", &ws));
    for route in ["/v1/edit", "/v1/controls", "/v1/clean", "/v1/synthesize"] {
        let mut req = Request::post(route).header(header::CONTENT_TYPE, wire::JSON);
        for (k, v) in headers {
            req = req.header(*k, *v);
        }
        reqs.push(req.body(Body::from("{}")).expect("request"));
    }
    reqs
}

fn code(body: &[u8]) -> ErrorCode {
    serde_json::from_slice::<ErrorBody>(body).map(|b| b.error.code).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(body)))
}

#[test]
fn keys_file_lines_parse_and_bad_ones_are_named() {
    let text = format!("# editors\neditor {}\nci {} 200  # more for CI\n\n", hex(KEY), hex(NEW_KEY));
    let keys = parse_keys(&text).expect("parses");
    assert_eq!(keys.iter().map(|k| (k.id.as_str(), k.per_sec)).collect::<Vec<_>>(), [("editor", None), ("ci", Some(200))]);
    assert_eq!(keys[0].hash, hash_key(KEY));
    for bad in ["editor nothex", "editor", &format!("a {} x", hex(KEY)), &format!("a {h}\na {h}", h = hex(KEY))] {
        assert!(matches!(parse_keys(bad), Err(KeysError::Line { .. })), "{bad:?} should be refused");
    }
}

#[tokio::test]
async fn without_a_valid_key_every_v1_route_is_401_and_tells_nothing() {
    let app = app(Some(keys_file(&format!("editor {}\n", hex(KEY)))), &[], 50);
    let wrong = format!("Bearer {NEW_KEY}");
    for headers in [vec![], vec![("authorization", wrong.as_str())], vec![("x-api-key", "")], vec![("authorization", "Basic abc")]] {
        for req in protected(&headers) {
            let uri = req.uri().clone();
            let (status, res_headers, body) = call(&app, req).await;
            assert_eq!(status, StatusCode::UNAUTHORIZED, "{uri} with {headers:?}");
            assert_eq!(code(&body), ErrorCode::Unauthorized);
            assert_eq!(res_headers[header::WWW_AUTHENTICATE], "Bearer");
            assert!(!String::from_utf8_lossy(&body).contains("lips_inner"), "{uri}: the refusal leaks model info");
        }
    }
}

#[tokio::test]
async fn a_valid_key_opens_every_route_and_probes_stay_open() {
    let app = app(Some(keys_file(&format!("editor {}\n", hex(KEY)))), &[], 0);
    let bearer = format!("Bearer {KEY}");
    for headers in [[("authorization", bearer.as_str())], [("x-api-key", KEY)]] {
        let (status, _, body) = call(&app, get("/v1/model", &headers)).await;
        assert_eq!(status, StatusCode::OK, "{}", String::from_utf8_lossy(&body));
        for req in protected(&headers) {
            let uri = req.uri().clone();
            assert_ne!(call(&app, req).await.0, StatusCode::UNAUTHORIZED, "{uri}");
        }
    }
    // The upgrade may carry the key in the query (browsers cannot set headers on a WebSocket).
    let (status, ..) = call(&app, get(&format!("/v1/session?api_key={KEY}"), &[])).await;
    assert_ne!(status, StatusCode::UNAUTHORIZED);
    let (status, ..) = call(&app, get(&format!("/v1/model?api_key={KEY}"), &[])).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED, "the query key is for the upgrade only");
    for open in ["/healthz", "/readyz", "/metrics"] {
        assert_eq!(call(&app, get(open, &[])).await.0, StatusCode::OK, "{open} is for probes");
    }
}

#[tokio::test]
async fn keys_rotate_without_a_restart() {
    let file = keys_file(&format!("old {}\n", hex(KEY)));
    let app = app(Some(file.clone()), &[], 0);
    let (old, new) = (format!("Bearer {KEY}"), format!("Bearer {NEW_KEY}"));
    assert_eq!(call(&app, get("/v1/model", &[("authorization", &old)])).await.0, StatusCode::OK);
    // Rotation step 1: both keys valid; step 2: the old one removed.
    std::fs::write(&file, format!("old {}\nnew {}\n", hex(KEY), hex(NEW_KEY))).expect("write");
    tokio::time::sleep(RECHECK + Duration::from_millis(100)).await;
    assert_eq!(call(&app, get("/v1/model", &[("authorization", &new)])).await.0, StatusCode::OK);
    assert_eq!(call(&app, get("/v1/model", &[("authorization", &old)])).await.0, StatusCode::OK);
    std::fs::write(&file, format!("new {}\n", hex(NEW_KEY))).expect("write");
    tokio::time::sleep(RECHECK + Duration::from_millis(100)).await;
    assert_eq!(call(&app, get("/v1/model", &[("authorization", &old)])).await.0, StatusCode::UNAUTHORIZED);
    // A broken file keeps the keys in force.
    std::fs::write(&file, "garbage line that does not parse").expect("write");
    tokio::time::sleep(RECHECK + Duration::from_millis(100)).await;
    assert_eq!(call(&app, get("/v1/model", &[("authorization", &new)])).await.0, StatusCode::OK);
}

#[tokio::test]
async fn each_key_has_its_own_rate() {
    let file = keys_file(&format!("slow {} 2\nfast {}\n", hex(KEY), hex(NEW_KEY)));
    let app = app(Some(file), &[], 100);
    let (slow, fast) = (format!("Bearer {KEY}"), format!("Bearer {NEW_KEY}"));
    let mut statuses = Vec::new();
    for _ in 0..3 {
        statuses.push(call(&app, get("/v1/version", &[("authorization", &slow)])).await.0);
    }
    assert_eq!(statuses, [StatusCode::OK, StatusCode::OK, StatusCode::TOO_MANY_REQUESTS]);
    let (_, headers, body) = call(&app, get("/v1/version", &[("authorization", &slow)])).await;
    assert_eq!((code(&body), &headers[header::RETRY_AFTER]), (ErrorCode::RateLimited, &HeaderValue::from_static("1")));
    assert_eq!(call(&app, get("/v1/version", &[("authorization", &fast)])).await.0, StatusCode::OK, "another key is not limited");
}

#[tokio::test]
async fn only_listed_origins_get_cors_and_others_are_403() {
    let app = app(Some(keys_file(&format!("editor {}\n", hex(KEY)))), &["https://editor.example"], 0);
    let bearer = format!("Bearer {KEY}");
    let ok = [("authorization", bearer.as_str()), ("origin", "https://editor.example")];
    let (status, headers, _) = call(&app, get("/v1/model", &ok)).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(headers[header::ACCESS_CONTROL_ALLOW_ORIGIN], "https://editor.example");
    let evil = [("authorization", bearer.as_str()), ("origin", "https://evil.example")];
    let (status, headers, body) = call(&app, get("/v1/model", &evil)).await;
    assert_eq!((status, code(&body)), (StatusCode::FORBIDDEN, ErrorCode::Forbidden));
    assert!(!headers.contains_key(header::ACCESS_CONTROL_ALLOW_ORIGIN));
    // A preflight from the editor is answered without a key.
    let preflight = Request::options("/v1/edit").header("origin", "https://editor.example")
        .header("access-control-request-method", "POST").header("access-control-request-headers", "authorization,content-type")
        .body(Body::empty()).expect("request");
    let (status, headers, _) = call(&app, preflight).await;
    assert!(status.is_success(), "{status}");
    assert_eq!(headers[header::ACCESS_CONTROL_ALLOW_ORIGIN], "https://editor.example");
}

#[tokio::test]
async fn off_by_default_and_closed_when_the_file_is_missing() {
    let open = app(None, &[], 50);
    assert_eq!(call(&open, get("/v1/model", &[])).await.0, StatusCode::OK);
    let closed = app(Some(PathBuf::from("/nonexistent/facedit-keys")), &[], 50);
    let bearer = format!("Bearer {KEY}");
    assert_eq!(call(&closed, get("/v1/model", &[("authorization", &bearer)])).await.0, StatusCode::UNAUTHORIZED);
    assert_eq!(call(&closed, get("/healthz", &[])).await.0, StatusCode::OK);
}
