//! Router tests of `/v1/rig`: with the real ARKit rig of the data directory, without a rig, and
//! behind access control. Driven with `oneshot`, like `http::tests`.

use std::sync::Arc;

use axum::body::{to_bytes, Body};
use axum::http::{header, Request, StatusCode};
use axum::Router;
use facedit_proto as wire;
use tower::ServiceExt;

use crate::config::Config;
use crate::http::auth::hash_key;
use crate::pipeline::engine::Engine;
use crate::pipeline::testutil::{synthetic_bundle, synthetic_models};
use crate::rig::{tests::real_rig_dir, Rig};
use crate::AppState;

fn state(config: Config) -> AppState {
    let bundle = synthetic_bundle();
    let models = synthetic_models(&bundle);
    let engine = Engine::new(Arc::new(bundle), Arc::new(models)).expect("synthetic engine");
    AppState::with_engine(config, engine)
}

/// The router serving the real rig, or None (with a message) when the data directory is absent.
fn app_with_rig(config: Config) -> Option<(Router, Rig)> {
    let rig = Rig::load(&real_rig_dir()?).expect("the ARKit rig loads");
    Some((crate::router(state(config).with_rig(&rig)), rig))
}

async fn get(
    app: &Router,
    uri: &str,
    headers: &[(&str, &str)],
) -> (StatusCode, header::HeaderMap, Vec<u8>) {
    let mut req = Request::get(uri);
    for (k, v) in headers {
        req = req.header(*k, *v);
    }
    let res = app
        .clone()
        .oneshot(req.body(Body::empty()).expect("request"))
        .await
        .expect("infallible");
    let (parts, body) = res.into_parts();
    (
        parts.status,
        parts.headers,
        to_bytes(body, usize::MAX).await.expect("body").to_vec(),
    )
}

fn json<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> T {
    serde_json::from_slice(bytes)
        .unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(bytes)))
}

#[tokio::test]
async fn the_rig_is_described_and_its_geometry_decodes() {
    let Some((app, rig)) = app_with_rig(Config::from_defaults()) else {
        return;
    };
    let (status, _, body) = get(&app, "/v1/rig", &[]).await;
    assert_eq!(status, StatusCode::OK);
    let info: wire::RigInfo = json(&body);
    assert_eq!(
        (info.vertices, info.triangles, info.shapes.len()),
        (1220, 2304, 51)
    );
    assert_eq!(
        (info.units.as_str(), info.geometry.as_str()),
        ("m", "/v1/rig/geometry")
    );
    assert!(
        info.shapes.iter().any(|s| s == "jawOpen")
            && info
                .shapes
                .iter()
                .all(|s| s.starts_with(|c: char| c.is_ascii_lowercase()))
    );
    let (status, headers, body) = get(&app, &info.geometry, &[]).await;
    assert_eq!(status, StatusCode::OK);
    assert_eq!(
        headers.get(header::CONTENT_TYPE).map(|v| v.as_bytes()),
        Some(wire::OCTET_STREAM.as_bytes())
    );
    assert_eq!(body.len() as u64, info.geometry_bytes);
    let geometry = wire::RigGeometry::decode(&body).expect("the body decodes");
    assert_eq!(geometry.vertex_count(), 1220);
    assert_eq!(geometry.triangles.len(), 3 * 2304);
    // Sparse is the point: clearly smaller than dense deltas would be.
    let dense = 51 * 1220 * 12;
    let sparse: usize = geometry
        .shapes
        .iter()
        .map(|s| 4 + 4 * (s.indices.len() + s.deltas.len()))
        .sum();
    assert!(sparse * 3 < dense * 2, "sparse {sparse} B, dense {dense} B");
    eprintln!(
        "rig geometry: {} bytes ({sparse} of shapes, dense would be {dense})",
        body.len()
    );
    // The wire values are the loaded ones, shape by shape.
    let jaw = info
        .shapes
        .iter()
        .position(|s| s == "jawOpen")
        .expect("jawOpen");
    let (wire_jaw, loaded) = (&geometry.shapes[jaw], &rig.shapes[jaw]);
    assert_eq!(wire_jaw.indices, loaded.indices);
    assert_eq!(wire_jaw.deltas[..3], loaded.deltas[0]);
    assert_eq!(geometry.neutral[..3], rig.neutral[0]);
}

#[tokio::test]
async fn without_a_rig_both_routes_answer_404_with_the_error_body() {
    let app = crate::router(state(Config::from_defaults()));
    for uri in ["/v1/rig", "/v1/rig/geometry"] {
        let (status, _, body) = get(&app, uri, &[]).await;
        assert_eq!(status, StatusCode::NOT_FOUND, "{uri}");
        let err: wire::ErrorBody = json(&body);
        assert_eq!(err.error.code, wire::ErrorCode::NotFound);
        assert!(
            err.error.message.contains("--rig-dir"),
            "{}",
            err.error.message
        );
        assert_eq!(err.error.field, None);
    }
}

#[tokio::test]
async fn the_rig_needs_a_key_when_access_control_is_on() {
    let key = "rig-test-key";
    let hex: String = hash_key(key).iter().map(|b| format!("{b:02x}")).collect();
    let file = std::env::temp_dir().join(format!("facedit-rig-keys-{}", std::process::id()));
    std::fs::write(&file, format!("editor {hex}\n")).expect("keys file");
    let config = Config {
        api_keys_file: Some(file.clone()),
        ..Config::from_defaults()
    };
    let Some((app, _)) = app_with_rig(config.clone()) else {
        return;
    };
    for uri in ["/v1/rig", "/v1/rig/geometry"] {
        let (status, headers, body) = get(&app, uri, &[]).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{uri}");
        assert!(headers.contains_key(header::WWW_AUTHENTICATE));
        assert_eq!(
            json::<wire::ErrorBody>(&body).error.code,
            wire::ErrorCode::Unauthorized
        );
        let (status, _, _) = get(&app, uri, &[("authorization", "Bearer wrong")]).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{uri}");
        let bearer = format!("Bearer {key}");
        let (status, _, _) = get(&app, uri, &[("authorization", &bearer)]).await;
        assert_eq!(status, StatusCode::OK, "{uri}");
        // The query form is for the WebSocket upgrade only.
        let (status, _, _) = get(&app, &format!("{uri}?api_key={key}"), &[]).await;
        assert_eq!(status, StatusCode::UNAUTHORIZED, "{uri}");
    }
    // Without a rig the key is still checked first: no key says 401, not 404.
    let bare = crate::router(state(config));
    let (status, _, _) = get(&bare, "/v1/rig", &[]).await;
    assert_eq!(status, StatusCode::UNAUTHORIZED);
    let _ = std::fs::remove_file(file);
}
