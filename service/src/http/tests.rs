//! Router tests: the whole router driven with `oneshot`, on the synthetic bundle of
//! `pipeline::testutil` (function networks, no files), with requests built from `proto` types.

use std::sync::Arc;

use axum::body::{to_bytes, Body};
use axum::http::{header, HeaderValue, Request, StatusCode};
use axum::response::Response;
use axum::Router;
use facedit_proto as wire;
use serde::de::DeserializeOwned;
use serde::Serialize;
use tower::ServiceExt;

use crate::config::Config;
use crate::pipeline::engine::Engine;
use crate::pipeline::testutil::{synthetic_bundle, synthetic_models, ARKIT};
use crate::AppState;

fn engine() -> Engine {
    let bundle = synthetic_bundle();
    let models = synthetic_models(&bundle);
    Engine::new(Arc::new(bundle), Arc::new(models)).expect("synthetic engine")
}

fn state_with(config: Config) -> AppState {
    AppState::with_engine(config, engine())
}

fn app() -> Router {
    crate::router(state_with(Config::from_defaults()))
}

/// A smooth animation over the 52 ARKit channels.
fn animation(frames: usize) -> wire::Animation {
    let row = |t: usize| {
        (0..ARKIT.len())
            .map(|c| 0.3 + 0.2 * ((t as f32 * 0.1) + c as f32).sin())
            .collect()
    };
    wire::Animation {
        fps: 60.0,
        names: ARKIT.iter().map(|s| s.to_string()).collect(),
        frames: (0..frames).map(row).collect(),
        timecodes: None,
    }
}

fn edit_request(anim: wire::Animation, edits: Vec<wire::EditOp>) -> wire::EditRequest {
    wire::EditRequest {
        animation: Some(anim),
        edits,
        ..Default::default()
    }
}

fn post<T: Serialize>(uri: &str, body: &T) -> Request<Body> {
    let bytes = serde_json::to_vec(body).expect("serialise");
    Request::post(uri)
        .header(header::CONTENT_TYPE, wire::JSON)
        .body(Body::from(bytes))
        .expect("request")
}

fn get(uri: &str) -> Request<Body> {
    Request::get(uri).body(Body::empty()).expect("request")
}

async fn send(app: Router, req: Request<Body>) -> Response {
    app.oneshot(req).await.expect("infallible")
}

async fn body<T: DeserializeOwned>(res: Response) -> T {
    let bytes = to_bytes(res.into_body(), usize::MAX).await.expect("body");
    serde_json::from_slice(&bytes)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&bytes)))
}

/// Sends `req` and checks it fails with `status`, `code` and `field`.
async fn expect_error(
    app: Router,
    req: Request<Body>,
    status: StatusCode,
    code: wire::ErrorCode,
    field: Option<&str>,
) {
    let res = send(app, req).await;
    assert_eq!(res.status(), status);
    let err: wire::ErrorBody = body(res).await;
    assert_eq!(err.error.code, code, "{}", err.error.message);
    assert_eq!(err.error.field.as_deref(), field, "{}", err.error.message);
}

#[tokio::test]
async fn health_and_readiness() {
    let res = send(app(), get("/healthz")).await;
    assert_eq!(res.status(), StatusCode::OK);
    assert_eq!(body::<wire::Health>(res).await.status, "ok");
    let res = send(app(), get("/readyz")).await;
    assert_eq!(res.status(), StatusCode::OK);
    assert!(body::<wire::Readiness>(res).await.ready);
}

#[tokio::test]
async fn not_ready_before_the_bundle_and_during_shutdown() {
    let loading = AppState::new(Config::from_defaults());
    let res = send(crate::router(loading.clone()), get("/readyz")).await;
    assert_eq!(res.status(), StatusCode::SERVICE_UNAVAILABLE);
    expect_error(
        crate::router(loading),
        post("/v1/controls", &animation(4)),
        StatusCode::SERVICE_UNAVAILABLE,
        wire::ErrorCode::NotReady,
        None,
    )
    .await;
    let state = state_with(Config::from_defaults());
    state.shutdown.cancel();
    let res = send(crate::router(state), get("/readyz")).await;
    assert_eq!(res.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert!(!body::<wire::Readiness>(res).await.ready);
}

#[tokio::test]
async fn unknown_route_and_method() {
    expect_error(
        app(),
        get("/v1/nope"),
        StatusCode::NOT_FOUND,
        wire::ErrorCode::NotFound,
        None,
    )
    .await;
    expect_error(
        app(),
        get("/v1/edit"),
        StatusCode::METHOD_NOT_ALLOWED,
        wire::ErrorCode::MethodNotAllowed,
        None,
    )
    .await;
    let delete = Request::delete("/nope")
        .body(Body::empty())
        .expect("request");
    expect_error(
        app(),
        delete,
        StatusCode::NOT_FOUND,
        wire::ErrorCode::NotFound,
        None,
    )
    .await;
}

#[tokio::test]
async fn the_editor_is_served_at_the_root() {
    let dir = std::env::temp_dir().join(format!("facedit-static-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    std::fs::write(dir.join("index.html"), "<title>facedit</title>").expect("index");
    let app = crate::router(state_with(Config {
        static_dir: dir.clone(),
        ..Config::from_defaults()
    }));
    let res = send(app, get("/")).await;
    assert_eq!(res.status(), StatusCode::OK);
    let html = to_bytes(res.into_body(), usize::MAX).await.expect("body");
    assert!(html.starts_with(b"<title>"));
    let _ = std::fs::remove_dir_all(dir);
}

#[tokio::test]
async fn controls_are_measured_at_the_callers_rate() {
    let res = send(app(), post("/v1/controls", &animation(30))).await;
    assert_eq!(res.status(), StatusCode::OK);
    assert!(res.headers().contains_key("x-request-id"));
    let curves: wire::ControlCurves = body(res).await;
    assert_eq!(curves.frames.len(), 30);
    assert_eq!(curves.fps, 60.0);
    assert_eq!(curves.names.len(), 12);
}

#[tokio::test]
async fn edit_without_edits_returns_the_input() {
    let anim = animation(40);
    let res = send(app(), post("/v1/edit", &edit_request(anim.clone(), vec![]))).await;
    assert_eq!(res.status(), StatusCode::OK);
    assert_eq!(body::<wire::Animation>(res).await, anim);
}

#[tokio::test]
async fn edit_changes_the_edited_range() {
    let anim = animation(64);
    let op = wire::EditOp::CloseMouth {
        start: 10,
        end: 30,
        ramp: 2,
    };
    let res = send(
        app(),
        post("/v1/edit", &edit_request(anim.clone(), vec![op])),
    )
    .await;
    assert_eq!(res.status(), StatusCode::OK);
    let out: wire::Animation = body(res).await;
    assert_eq!(
        (out.names.len(), out.frames.len()),
        (anim.names.len(), anim.frames.len())
    );
    assert_ne!(out.frames[20], anim.frames[20]);
}

#[tokio::test]
async fn bad_edits_name_their_field() {
    let unknown = wire::EditOp::Offset {
        control: "nose_length".into(),
        start: 0,
        end: 4,
        amount: 1.0,
        ramp: 0,
    };
    expect_error(
        app(),
        post("/v1/edit", &edit_request(animation(8), vec![unknown])),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("edits[0].control"),
    )
    .await;
    let past_end = wire::EditOp::CloseMouth {
        start: 2,
        end: 9,
        ramp: 0,
    };
    let ok = wire::EditOp::CloseMouth {
        start: 0,
        end: 2,
        ramp: 0,
    };
    expect_error(
        app(),
        post("/v1/edit", &edit_request(animation(8), vec![ok, past_end])),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("edits[1].end"),
    )
    .await;
    let both = wire::EditOp::Set {
        control: "lips_inner_vertical".into(),
        start: 0,
        end: 2,
        value: Some(1.0),
        values: Some(vec![1.0, 2.0]),
        ramp: 0,
    };
    expect_error(
        app(),
        post("/v1/edit", &edit_request(animation(8), vec![both])),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("edits[0].value"),
    )
    .await;
}

#[tokio::test]
async fn too_many_edits_are_refused() {
    let app = crate::router(state_with(Config {
        max_edits: 3,
        ..Config::from_defaults()
    }));
    let ops = vec![
        wire::EditOp::CloseMouth {
            start: 0,
            end: 2,
            ramp: 0
        };
        4
    ];
    expect_error(
        app,
        post("/v1/edit", &edit_request(animation(8), ops)),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("edits"),
    )
    .await;
}

#[tokio::test]
async fn bad_animations_name_their_field() {
    let mut ragged = animation(5);
    ragged.frames[3].pop();
    expect_error(
        app(),
        post("/v1/edit", &edit_request(ragged, vec![])),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("animation.frames[3]"),
    )
    .await;
    // JSON has no infinity: a number too large for f32 is how one arrives.
    let mut huge = serde_json::to_value(animation(5)).expect("json");
    huge["frames"][2][7] = serde_json::json!(1e39);
    expect_error(
        app(),
        post("/v1/controls", &huge),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("frames[2][7]"),
    )
    .await;
    let wrong_fps = wire::Animation {
        fps: 0.0,
        ..animation(3)
    };
    expect_error(
        app(),
        post("/v1/controls", &wrong_fps),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("fps"),
    )
    .await;
}

#[tokio::test]
async fn malformed_bodies_are_400_with_a_path() {
    let mut value = serde_json::to_value(edit_request(animation(4), vec![])).expect("json");
    value["edits"] = serde_json::json!([{"op": "set", "control": 3}]);
    let res = send(app(), post("/v1/edit", &value)).await;
    assert_eq!(res.status(), StatusCode::BAD_REQUEST);
    let err: wire::ErrorBody = body(res).await;
    assert_eq!(err.error.code, wire::ErrorCode::BadRequest);
    // Inside an internally tagged enum serde buffers the op; the op itself names the field.
    assert_eq!(
        err.error.field.as_deref(),
        Some("edits[0].control"),
        "{}",
        err.error.message
    );
    assert!(
        err.error.message.contains("expected a string"),
        "{}",
        err.error.message
    );
}

#[tokio::test]
async fn limits_answer_413_and_415() {
    let config = Config {
        max_body_bytes: 2048,
        max_frames: 10,
        ..Config::from_defaults()
    };
    let app = crate::router(state_with(config));
    expect_error(
        app.clone(),
        post("/v1/controls", &animation(40)),
        StatusCode::PAYLOAD_TOO_LARGE,
        wire::ErrorCode::PayloadTooLarge,
        None,
    )
    .await;
    let few_names = wire::Animation {
        names: vec!["jawOpen".into()],
        frames: vec![vec![0.5]; 11],
        ..animation(0)
    };
    expect_error(
        app.clone(),
        post("/v1/controls", &few_names),
        StatusCode::PAYLOAD_TOO_LARGE,
        wire::ErrorCode::TooManyFrames,
        Some("frames"),
    )
    .await;
    // Tracking-lost rows count: each stretches the timeline the networks run over, so a body of
    // them would otherwise buy unbounded work. Seven frames and three lost rows fit ten.
    let take = |rows: usize| {
        let mut csv = String::from("Timecode,BlendShapeCount,JawOpen\n");
        for t in 0..rows {
            let row = if t % 4 == 3 { format!("00:00:00:{t:02}.000,0\n") } else { format!("00:00:00:{t:02}.000,1,0.5\n") };
            csv.push_str(&row);
        }
        csv
    };
    assert_eq!(send(app.clone(), raw("/v1/controls", wire::CSV, &take(10))).await.status(), StatusCode::OK);
    expect_error(app.clone(), raw("/v1/controls", wire::CSV, &take(11)), StatusCode::PAYLOAD_TOO_LARGE, wire::ErrorCode::TooManyFrames, Some("frames")).await;
    let text = Request::post("/v1/controls")
        .header(header::CONTENT_TYPE, "text/plain")
        .body(Body::from("x"))
        .expect("req");
    expect_error(
        app,
        text,
        StatusCode::UNSUPPORTED_MEDIA_TYPE,
        wire::ErrorCode::UnsupportedMediaType,
        None,
    )
    .await;
}

#[tokio::test]
async fn clean_checks_strength() {
    expect_error(
        app(),
        post("/v1/clean?strength=1.5", &animation(8)),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("strength"),
    )
    .await;
    let res = send(app(), post("/v1/clean?strength=0.5", &animation(8))).await;
    assert_eq!(res.status(), StatusCode::OK);
    assert_eq!(body::<wire::Animation>(res).await.frames.len(), 8);
}

#[tokio::test]
async fn synthesize_from_measured_controls() {
    let curves: wire::ControlCurves =
        body(send(app(), post("/v1/controls", &animation(16))).await).await;
    let res = send(app(), post("/v1/synthesize", &curves)).await;
    assert_eq!(res.status(), StatusCode::OK);
    let out: wire::Animation = body(res).await;
    assert_eq!(out.frames.len(), 16);
    assert_eq!(out.names.len(), 52);
    // As CSV, laid out as a Live Link Face capture: its 61 columns in its order, rotations at 0.
    let mut req = post("/v1/synthesize", &curves);
    req.headers_mut().insert(header::ACCEPT, HeaderValue::from_static("text/csv"));
    let res = send(app(), req).await;
    assert_eq!(res.status(), StatusCode::OK);
    let bytes = to_bytes(res.into_body(), usize::MAX).await.expect("body");
    let take = crate::pipeline::livelink::parse(std::str::from_utf8(&bytes).expect("utf-8"), None).expect("a take");
    assert_eq!(take.names, crate::pipeline::livelink::CAPTURE_COLUMNS);
    for (j, name) in take.names.iter().enumerate() {
        match out.names.iter().position(|n| n.eq_ignore_ascii_case(name)) {
            Some(c) => assert!(take.frames.column(j).iter().zip(&out.frames).all(|(v, row)| *v == row[c]), "{name}"),
            None => assert!(take.frames.column(j).iter().all(|v| *v == 0.0), "{name} is not synthesized: 0"),
        }
    }
    let first_row = std::str::from_utf8(&bytes).expect("utf-8").lines().nth(1).expect("a row").to_owned();
    assert_eq!(first_row.split(',').nth(1), Some("61"), "BlendShapeCount counts the columns");
    let unknown = wire::ControlCurves {
        names: vec!["nose_length".into()],
        frames: vec![vec![1.0]],
        fps: 30.0,
        timecodes: None,
    };
    expect_error(
        app(),
        post("/v1/synthesize", &unknown),
        StatusCode::UNPROCESSABLE_ENTITY,
        wire::ErrorCode::Invalid,
        Some("names[0]"),
    )
    .await;
}

#[tokio::test]
async fn model_and_version_describe_the_bundle() {
    let info: wire::ModelInfo = body(send(app(), get("/v1/model")).await).await;
    assert_eq!(info.controls.len(), 12);
    assert!(info
        .controls
        .iter()
        .all(|c| c.unit == "cm" && c.typical_range[0] <= c.typical_range[1]));
    assert_eq!(info.presets.len(), 5);
    // The synthetic bundle declares no per-region receptive field: each region reports the bundle's.
    assert!(info.regions.iter().all(|r| r.receptive_field == info.receptive_field));
    let res = send(app(), get("/v1/version")).await;
    let named = res.headers().get(wire::BUNDLE_HEADER).and_then(|v| v.to_str().ok()).map(str::to_owned);
    let version: wire::VersionInfo = body(res).await;
    assert_eq!(version.api, "v1");
    let bundle = version.bundle.expect("a bundle");
    assert_eq!(bundle.name, "synthetic");
    assert_eq!(named, Some(bundle.sha256), "answers name the model behind them");
    let res = send(app(), get("/v1/openapi.json")).await;
    assert_eq!(res.status(), StatusCode::OK);
}

#[tokio::test]
async fn overload_answers_503() {
    let config = Config {
        inference_concurrency: 1,
        queue_timeout_ms: 10,
        ..Config::from_defaults()
    };
    let state = state_with(config);
    let _held = state.inference.acquire().await.expect("the only slot");
    let res = send(
        crate::router(state.clone()),
        post("/v1/controls", &animation(4)),
    )
    .await;
    assert_eq!(res.status(), StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(
        res.headers().get(header::RETRY_AFTER).map(|v| v.as_bytes()),
        Some(&b"1"[..])
    );
    assert_eq!(
        body::<wire::ErrorBody>(res).await.error.code,
        wire::ErrorCode::Overloaded
    );
}

#[tokio::test]
async fn metrics_expose_latency_per_route() {
    let state = state_with(Config::from_defaults());
    let _ = send(
        crate::router(state.clone()),
        post("/v1/controls", &animation(4)),
    )
    .await;
    let res = send(crate::router(state), get("/metrics")).await;
    assert_eq!(res.status(), StatusCode::OK);
    let text = String::from_utf8(
        to_bytes(res.into_body(), usize::MAX)
            .await
            .expect("body")
            .to_vec(),
    )
    .expect("utf-8");
    assert!(
        text.contains("facedit_http_request_duration_seconds_bucket"),
        "{text}"
    );
    assert!(text.contains("route=\"/v1/controls\""), "{text}");
    assert!(
        text.contains("facedit_inference_duration_seconds"),
        "{text}"
    );
    assert!(text.contains("facedit_active_sessions"), "{text}");
    assert!(
        text.contains("facedit_frames_processed_total{op=\"controls\"} 4"),
        "{text}"
    );
}

#[tokio::test]
async fn a_model_that_throws_answers_500_and_the_service_recovers() {
    use crate::pipeline::testutil::{faulty_engine, Fault};
    use std::sync::atomic::{AtomicU8, Ordering};
    let switch = Arc::new(AtomicU8::new(Fault::None as u8));
    let app = crate::router(AppState::with_engine(Config::from_defaults(), faulty_engine(switch.clone())));
    let op = wire::EditOp::CloseMouth { start: 10, end: 30, ramp: 2 };
    let request = || post("/v1/edit", &edit_request(animation(64), vec![op.clone()]));
    for fault in [Fault::NonFinite, Fault::Panic] {
        switch.store(fault as u8, Ordering::SeqCst);
        let res = send(app.clone(), request()).await;
        assert_eq!(res.status(), StatusCode::INTERNAL_SERVER_ERROR, "{fault:?}");
        let err: wire::ErrorBody = body(res).await;
        assert_eq!(err.error.code, wire::ErrorCode::Internal, "{fault:?}: {}", err.error.message);
        // The slot the failed call held is free again and the next request succeeds.
        switch.store(Fault::None as u8, Ordering::SeqCst);
        let res = send(app.clone(), request()).await;
        assert_eq!(res.status(), StatusCode::OK, "after {fault:?}");
    }
}

#[tokio::test]
async fn a_body_holds_one_json_document() {
    let doc = serde_json::to_string(&animation(2)).expect("json");
    for tail in [" xx", "{\"fps\": 1}"] {
        let req = Request::post("/v1/controls")
            .header(header::CONTENT_TYPE, wire::JSON)
            .body(Body::from(format!("{doc}{tail}")))
            .expect("req");
        let res = send(app(), req).await;
        assert_eq!(res.status(), StatusCode::BAD_REQUEST, "tail {tail:?}");
    }
}

#[tokio::test]
async fn a_json_only_route_says_so_to_csv() {
    for ty in [wire::CSV, "text/plain"] {
        let req = Request::post("/v1/synthesize").header(header::CONTENT_TYPE, ty).body(Body::from("x")).expect("req");
        let res = send(app(), req).await;
        assert_eq!(res.status(), StatusCode::UNSUPPORTED_MEDIA_TYPE);
        let err: wire::ErrorBody = body(res).await;
        assert!(err.error.message.contains("application/json only"), "{ty}: {}", err.error.message);
    }
}

#[tokio::test]
async fn get_routes_refuse_parameters_they_do_not_take() {
    for (uri, field) in [("/v1/openapi.json?v=2", "v"), ("/v1/model?x=1", "x"), ("/v1/session?foo=1", "foo"), ("/v1/session?api_key=k&foo=1", "foo")] {
        expect_error(app(), get(uri), StatusCode::BAD_REQUEST, wire::ErrorCode::BadRequest, Some(field)).await;
    }
}

#[tokio::test]
async fn a_json_body_may_start_with_a_byte_order_mark() {
    let text = format!("\u{feff}{}", serde_json::to_string(&animation(3)).expect("json"));
    assert_eq!(send(app(), raw("/v1/controls", wire::JSON, &text)).await.status(), StatusCode::OK);
}

#[tokio::test]
async fn bodies_are_judged_by_their_headers_first() {
    // A declared length over the limit: 413 at once, without waiting for a body.
    let mut req = raw("/v1/controls", wire::JSON, "{}");
    req.headers_mut().insert(header::CONTENT_LENGTH, HeaderValue::from_static("99999999"));
    expect_error(app(), req, StatusCode::PAYLOAD_TOO_LARGE, wire::ErrorCode::PayloadTooLarge, None).await;
    // A compressed body is no JSON or CSV this service reads.
    for encoding in ["gzip", "br"] {
        let mut req = raw("/v1/controls", wire::JSON, "{}");
        req.headers_mut().insert(header::CONTENT_ENCODING, HeaderValue::from_static(encoding));
        expect_error(app(), req, StatusCode::UNSUPPORTED_MEDIA_TYPE, wire::ErrorCode::UnsupportedMediaType, None).await;
    }
    let mut plain = post("/v1/controls", &animation(3));
    plain.headers_mut().insert(header::CONTENT_ENCODING, HeaderValue::from_static("identity"));
    assert_eq!(send(app(), plain).await.status(), StatusCode::OK);
}

#[tokio::test]
async fn accept_weighs_q_values() {
    for (accept, csv) in [
        ("text/csv;q=0, application/json", false),
        ("TEXT/CSV;Q=0, application/json", false),
        ("application/json;q=0.5, text/csv", true),
        ("text/csv;q=0.4, application/json;q=0.9", false),
        ("text/csv, application/json", true),
        ("*/*", false),
        ("text/*", true),
        ("*/*;q=0.1, text/csv;q=0", false),
        ("application/json;q=0.5, */*", true),
        ("text/csv;q=0.5, */*;q=0.9", false),
    ] {
        let mut req = post("/v1/edit", &edit_request(animation(3), vec![]));
        req.headers_mut().insert(header::ACCEPT, accept.parse().expect("header"));
        let res = send(app(), req).await;
        assert_eq!(res.status(), StatusCode::OK);
        let ty = res.headers()[header::CONTENT_TYPE].to_str().expect("ascii").to_owned();
        assert_eq!(ty.starts_with("text/csv"), csv, "{accept}: {ty}");
    }
}

#[tokio::test]
async fn an_accept_that_takes_no_answer_format_is_406() {
    let cases = [
        ("/v1/edit", "text/csv;q=0", "application/json or text/csv"),
        ("/v1/edit", "image/png", "application/json or text/csv"),
        ("/v1/edit", "application/json;q=0, text/csv;q=0, */*", "application/json or text/csv"),
        ("/v1/controls", "text/csv", "application/json only"),
        ("/v1/controls", "application/json;q=0, */*", "application/json only"),
        ("/v1/controls", "text/html", "application/json only"),
        ("/v1/model", "text/csv", "application/json only"),
        ("/v1/version", "text/csv", "application/json only"),
    ];
    for (path, accept, offered) in cases {
        let mut req = match path {
            "/v1/edit" => post(path, &edit_request(animation(3), vec![])),
            "/v1/model" | "/v1/version" => get(path),
            _ => post(path, &animation(3)),
        };
        req.headers_mut().insert(header::ACCEPT, accept.parse().expect("header"));
        let res = send(app(), req).await;
        assert_eq!(res.status(), StatusCode::NOT_ACCEPTABLE, "{path} {accept}");
        let err: wire::ErrorBody = body(res).await;
        assert_eq!(err.error.code, wire::ErrorCode::NotAcceptable);
        assert!(err.error.message.contains(offered), "{path} {accept}: {}", err.error.message);
    }
    let mut req = post("/v1/controls", &animation(3));
    req.headers_mut().insert(header::ACCEPT, "text/csv, application/json;q=0.2".parse().expect("header"));
    assert_eq!(send(app(), req).await.status(), StatusCode::OK, "JSON is still acceptable");
}

/// A raw body to `uri` with `content_type`.
fn raw(uri: &str, content_type: &str, body: &str) -> Request<Body> {
    Request::post(uri).header(header::CONTENT_TYPE, content_type).body(Body::from(body.to_owned())).expect("request")
}

#[tokio::test]
async fn errors_name_the_field_the_client_sent() {
    const CSV: &str = "text/csv";
    let json = wire::JSON;
    let (bad, invalid) = (StatusCode::BAD_REQUEST, StatusCode::UNPROCESSABLE_ENTITY);
    let (b, i) = (wire::ErrorCode::BadRequest, wire::ErrorCode::Invalid);
    let cases = [
        // Syntax errors name what serde could place, never a `?`.
        ("/v1/controls", json, r#"{"fps":30,"#, bad, b, None),
        ("/v1/edit", json, r#"{"edits":[{"op":"close_mouth","start":0,"end":1,}]}"#, bad, b, Some("edits[0]")),
        // Missing, unknown and duplicate fields are named.
        ("/v1/controls", json, r#"{"names":["jawOpen"],"frames":[[0.1]]}"#, bad, b, Some("fps")),
        ("/v1/controls", json, r#"{"fps":30,"fps":30,"names":["jawOpen"],"frames":[[0.1]]}"#, bad, b, Some("fps")),
        ("/v1/controls", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1]],"speed":2}"#, bad, b, Some("speed")),
        ("/v1/edit", json, r#"{"edits":[{"op":"close_mouth","start":0,"end":1,"start":2}]}"#, bad, b, Some("edits[0].start")),
        ("/v1/edit", json, r#"{"edits":[{"op":"close_mouth","op":"set","start":0,"end":1}]}"#, bad, b, Some("edits[0].op")),
        // JSON timecodes are held to what a CSV's are: they must increase.
        ("/v1/clean", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1],[0.2]],"timecodes":["00:00:00:05.000","00:00:00:01.000"]}"#, invalid, i, Some("timecodes[1]")),
        ("/v1/controls", CSV, "Timecode,JawOpen\n00:00:00:01.000,0.1\n00:99:00:02.000,0.2\n", invalid, i, Some("timecodes[1]")),
        ("/v1/controls", CSV, "Timecode,JawOpen\n00:00:00:01.000,0.1\n00:00:00:99.000,0.2\n", invalid, i, Some("timecodes[1]")),
        ("/v1/controls", CSV, "Timecode,JawOpen\n00:00:00:00.000,0.1\n23:59:59:59.000,0.2\n", invalid, i, Some("timecodes")),
        // Control curves are distances of a face, not any float.
        ("/v1/synthesize", json, r#"{"fps":30,"names":["lips_inner_vertical"],"frames":[[1],[3e38]]}"#, invalid, i, Some("frames[1][0]")),
        ("/v1/synthesize", json, r#"{"fps":30,"names":["lips_inner_vertical"],"frames":[[1],[-5]]}"#, invalid, i, Some("frames[1][0]")),
        // Inside an edit request the animation's fields carry its name.
        ("/v1/edit", json, r#"{"animation":{"fps":30,"names":["jawOpen"],"frames":[[0.1],[1e20]]},"edits":[]}"#, invalid, i, Some("animation.frames[1][0]")),
        ("/v1/edit", json, r#"{"animation":{"fps":30,"names":["jawOpen","jawOpen"],"frames":[[0.1,0.1]]},"edits":[]}"#, invalid, i, Some("animation.names[1]")),
        ("/v1/edit", json, r#"{"animation_csv":"Timecode,JawOpen\n00:00:00:00.000,0.1\n00:00:00:01.000,1e20\n","edits":[]}"#, invalid, i, Some("animation_csv.frames[1][0]")),
        // A distance is not negative.
        ("/v1/edit", json, r#"{"animation":{"fps":30,"names":["jawOpen"],"frames":[[0.1],[0.2]]},"edits":[{"op":"set","control":"lips_inner_vertical","start":0,"end":2,"value":-5}]}"#, invalid, i, Some("edits[0].value")),
        // Inside a per-frame array, the element.
        ("/v1/edit", json, r#"{"animation":{"fps":30,"names":["jawOpen"],"frames":[[0.1],[0.2]]},"edits":[{"op":"set","control":"lips_inner_vertical","start":0,"end":2,"values":[1,null]}]}"#, bad, b, Some("edits[0].values[1]")),
        // JSON timecodes give the frame rate fps says: written to CSV they are all that tells it.
        ("/v1/clean", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1],[0.1],[0.1]],"timecodes":["00:00:00:00.000","00:00:00:00.030","00:00:00:00.060"]}"#, invalid, i, Some("timecodes")),
        ("/v1/controls", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1],[0.1],[0.1]],"timecodes":["00:00:00:58.000","00:00:00:59.000","00:00:01:00.000"]}"#, invalid, i, Some("timecodes")),
        // The query's parameter, not the query.
        ("/v1/clean?strength=abc", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1]]}"#, bad, b, Some("strength")),
        ("/v1/clean?strenght=0.5", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1]]}"#, bad, b, Some("strenght")),
        // Messages say what was sent: an fps far out of range in exponent form.
        ("/v1/controls", json, r#"{"fps":1e308,"names":["jawOpen"],"frames":[[0.1]]}"#, invalid, i, Some("fps")),
        // A parameter a route does not take is refused, not ignored; a repeated one is named.
        ("/v1/edit?mode=regenerate", json, r#"{"animation":{"fps":30,"names":["jawOpen"],"frames":[[0.1]]}}"#, bad, b, Some("mode")),
        ("/v1/controls?foo=1", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1]]}"#, bad, b, Some("foo")),
        ("/v1/clean?strength=0.5&strength=1", json, r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1]]}"#, bad, b, Some("strength")),
        // A column needs a name, also in a CSV with a trailing comma on every line.
        ("/v1/controls", CSV, "Timecode,JawOpen,\n00:00:00:00.000,0.1,\n00:00:00:01.000,0.2,\n", invalid, i, Some("names[1]")),
        ("/v1/controls", json, r#"{"fps":30,"names":["jawOpen",""],"frames":[[0.1,0.2]]}"#, invalid, i, Some("names[1]")),
        // A frame rate is at least one frame a second.
        ("/v1/controls", json, r#"{"fps":1e-30,"names":["jawOpen"],"frames":[[0.1]]}"#, invalid, i, Some("fps")),
        ("/v1/synthesize", json, r#"{"fps":0.5,"names":["lips_inner_vertical"],"frames":[[1]]}"#, invalid, i, Some("fps")),
    ];
    for (uri, ty, text, status, code, field) in cases {
        let res = send(app(), raw(uri, ty, text)).await;
        assert_eq!(res.status(), status, "{text}");
        let err: wire::ErrorBody = body(res).await;
        assert_eq!((err.error.code, err.error.field.as_deref()), (code, field), "{text}: {}", err.error.message);
    }
}

#[tokio::test]
async fn error_messages_say_what_to_fix_in_json_words() {
    let anim = r#""animation":{"fps":30,"names":["jawOpen"],"frames":[[0.1],[0.2]]}"#;
    let edit = |rest: &str| format!("{{{anim},{rest}}}");
    let cases = [
        ("/v1/edit", String::new(), None, "the body is empty: send a JSON object"),
        ("/v1/controls", " \n".into(), None, "the body is empty"),
        ("/v1/edit", "null".into(), None, "invalid type: null, expected a JSON object"),
        ("/v1/synthesize", "null".into(), None, "expected a JSON object"),
        ("/v1/controls", r#""x""#.into(), None, "expected a JSON object"),
        // An array is no object, whatever defaults its fields have.
        ("/v1/edit", "[]".into(), None, "expected a JSON object, got an array"),
        ("/v1/controls", "[30, [\"jawOpen\"], [[0.1]]]".into(), None, "expected a JSON object, got an array"),
        ("/v1/edit", r#"{"animation":[]}"#.into(), Some("animation"), "expected a JSON object, got an array"),
        ("/v1/edit", edit(r#""locks":[[]]"#), Some("locks[0]"), "expected a JSON object, got an array"),
        ("/v1/edit", edit(r#""edits":[["close_mouth",0,1,0]]"#), Some("edits[0]"), "expected a JSON object, got an array"),
        ("/v1/edit", edit(r#""edits":[5]"#), Some("edits[0]"), "invalid type: integer `5`, expected a JSON object"),
        // NaN and Infinity are no JSON: say so, at the field.
        ("/v1/controls", r#"{"fps":30,"names":["jawOpen"],"frames":[[0.1],[NaN]]}"#.into(), Some("frames[1][0]"), "JSON has no NaN or Infinity: values must be finite numbers"),
        ("/v1/controls", r#"{"fps":30,"names":["jawOpen"],"frames":[[-Infinity]]}"#.into(), Some("frames[0][0]"), "JSON has no NaN or Infinity"),
        ("/v1/controls", r#"{"fps":Infinity,"names":["jawOpen"],"frames":[[0.1]]}"#.into(), Some("fps"), "JSON has no NaN or Infinity"),
        ("/v1/controls", "{\n  \"fps\": 30,\n  \"names\": [\"jawOpen\"],\n  \"frames\": [[nan]]\n}".into(), Some("frames[0][0]"), "finite numbers at line 4 column"),
        ("/v1/edit", "xyz".into(), None, "the body is not valid JSON: expected a JSON value at line 1 column 1"),
        ("/v1/controls", r#"{"fps":30,"names":["jawOpen""#.into(), Some("names"), "the body is not valid JSON: it ends inside an array"),
        // Names the client can send, not serde's.
        ("/v1/edit", edit(r#""mode":"fast""#), Some("mode"), r#"unknown mode "fast"; expected preserve or regenerate"#),
        ("/v1/edit", edit(r#""mode":5"#), Some("mode"), "expected a string"),
        ("/v1/edit", edit(r#""edits":[{"op":"foo","start":0,"end":1}]"#), Some("edits[0].op"), r#"unknown op "foo"; expected one of set, offset, scale"#),
        ("/v1/edit", edit(r#""edits":[{"op":5,"start":0,"end":1}]"#), Some("edits[0].op"), "invalid type: integer `5`, expected a string"),
        ("/v1/edit", edit(r#""locks":{}"#), Some("locks"), "invalid type: object, expected an array"),
        // Numbers in JSON's words, not Rust's types.
        ("/v1/edit", edit(r#""edits":[{"op":"close_mouth","start":-1,"end":1}]"#), Some("edits[0].start"), "invalid value: integer `-1`, expected a whole number ≥ 0"),
        ("/v1/controls", r#"{"fps":"30","names":["jawOpen"],"frames":[[0.1]]}"#.into(), Some("fps"), r#"invalid type: string "30", expected a number"#),
        ("/v1/controls", r#"{"fps":30,"names":["jawOpen"],"frames":[[null]]}"#.into(), Some("frames[0][0]"), "invalid type: null, expected a number"),
    ];
    let mut wrong = Vec::new();
    for (uri, text, field, says) in &cases {
        let res = send(app(), raw(uri, wire::JSON, text)).await;
        let status = res.status();
        let bytes = to_bytes(res.into_body(), usize::MAX).await.expect("body");
        let Ok(err) = serde_json::from_slice::<wire::ErrorBody>(&bytes) else {
            wrong.push(format!("{uri} {text}: {status}, no error"));
            continue;
        };
        let message = err.error.message;
        let serde_words = ["struct", "variant", "internally tagged", "EOF", "ident", "sequence", "map,"];
        if status != StatusCode::BAD_REQUEST
            || err.error.field.as_deref() != *field
            || !message.contains(says)
            || serde_words.iter().any(|w| message.contains(w))
        {
            wrong.push(format!("{uri} {text}: {status}, field {:?}: {message}", err.error.field));
        }
    }
    assert!(wrong.is_empty(), "{} of {}:\n{}", wrong.len(), cases.len(), wrong.join("\n"));
}

/// A duplicate column is refused before inference (no slot taken, no frame counted), and for a
/// CSV body named by its header spelling, not by a `names[i]` no CSV has.
#[tokio::test]
async fn duplicate_columns_are_refused_before_inference_naming_the_header() {
    let state = state_with(Config::from_defaults());
    let csv = "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,eyeblinkleft\n\
               00:00:00:00.000,3,0.1,0.2,0.3\n00:00:00:01.000,3,0.1,0.2,0.3\n";
    let req = Request::post("/v1/controls")
        .header(header::CONTENT_TYPE, wire::CSV)
        .body(Body::from(csv))
        .expect("request");
    let field = Some("eyeblinkleft");
    expect_error(crate::router(state.clone()), req, StatusCode::UNPROCESSABLE_ENTITY, wire::ErrorCode::Invalid, field).await;
    let mut anim = animation(4);
    anim.names[1] = anim.names[0].clone();
    let req = post("/v1/controls", &anim);
    expect_error(crate::router(state.clone()), req, StatusCode::UNPROCESSABLE_ENTITY, wire::ErrorCode::Invalid, Some("names[1]")).await;
    let res = send(crate::router(state), get("/metrics")).await;
    let text = String::from_utf8(to_bytes(res.into_body(), usize::MAX).await.expect("body").to_vec()).expect("utf-8");
    let counted = text.lines().any(|l| l.starts_with("facedit_frames_processed_total{") || l.starts_with("facedit_inference_duration_seconds_count{"));
    assert!(!counted, "no inference ran: {text}");
}

/// A body that does not arrive within the request timeout is the client's slowness: 408
/// `request_timeout`, with no Retry-After (that is for overload), not 503 `timeout`.
#[tokio::test]
async fn a_body_still_arriving_at_the_timeout_is_408_not_503() {
    let config = Config { request_timeout_secs: 1, ..Config::from_defaults() };
    let (mut tx, rx) = futures::channel::mpsc::channel::<Result<axum::body::Bytes, std::io::Error>>(1);
    tx.try_send(Ok(axum::body::Bytes::from_static(b"{"))).expect("send");
    let req = Request::post("/v1/controls")
        .header(header::CONTENT_TYPE, wire::JSON)
        .header(header::CONTENT_LENGTH, "100")
        .body(Body::from_stream(rx))
        .expect("request");
    let res = send(crate::router(state_with(config)), req).await;
    drop(tx);
    assert_eq!(res.status(), StatusCode::REQUEST_TIMEOUT);
    assert!(res.headers().get(header::RETRY_AFTER).is_none());
    let err: wire::ErrorBody = body(res).await;
    assert_eq!(err.error.code, wire::ErrorCode::RequestTimeout, "{}", err.error.message);
}
