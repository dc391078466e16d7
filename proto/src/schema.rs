//! Builds the OpenAPI 3.1 document of the REST routes and the JSON Schema of the WebSocket
//! messages from the wire types, so the documents cannot drift from the code: the committed
//! `proto/openapi.json` and `proto/ws.schema.json` are compared with these by tests
//! (`UPDATE_SCHEMAS=1 cargo test -p facedit-proto` rewrites them).

use schemars::generate::{SchemaGenerator, SchemaSettings};
use schemars::JsonSchema;
use serde_json::{json, Map, Value};

use crate::{anim, edit, error, info, rig, ws};

/// The committed OpenAPI document, as served at `GET /v1/openapi.json`.
pub const OPENAPI_JSON: &str = include_str!("../openapi.json");

/// The committed WebSocket JSON Schema.
pub const WS_SCHEMA_JSON: &str = include_str!("../ws.schema.json");

/// The OpenAPI 3.1 document of every REST route.
pub fn openapi() -> Value {
    let settings = SchemaSettings::draft2020_12().with(|s| {
        s.definitions_path = "/components/schemas".into();
        s.meta_schema = None;
    });
    let mut gen = SchemaGenerator::new(settings);
    let mut paths = paths(&mut gen);
    add_access_control(&mut paths, &mut gen);
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "facedit",
            "version": crate::API_VERSION,
            "description": "Facial-animation editing through intuitive control curves. \
                Animations travel as JSON or as Live Link Face CSV (`text/csv`); every error is \
                `{\"error\": {\"code\", \"message\", \"field\"}}`. The editing session is a \
                WebSocket at `/v1/session`, described by `ws.schema.json`."
        },
        "paths": paths,
        "components": {
            "schemas": gen.take_definitions(true),
            "securitySchemes": {
                "bearer": {"type": "http", "scheme": "bearer",
                    "description": "An API key, when the service runs with --api-keys-file"},
                "apiKey": {"type": "apiKey", "in": "header", "name": "X-API-Key"},
                "apiKeyQuery": {"type": "apiKey", "in": "query", "name": "api_key",
                    "description": "The WebSocket upgrade only: browsers cannot set its headers"},
            },
        },
    })
}

/// Every `/v1` route needs a key when access control is on (off by default: the empty
/// requirement), and may then answer 401 (no or unknown key), 403 (origin not allowed) or 429
/// (the key's rate); see the service's `http::auth`.
fn add_access_control(paths: &mut Value, gen: &mut SchemaGenerator) {
    let Some(paths) = paths.as_object_mut() else { return };
    for (path, item) in paths.iter_mut().filter(|(p, _)| p.starts_with("/v1/")) {
        let mut security = vec![json!({}), json!({"bearer": []}), json!({"apiKey": []})];
        if path == "/v1/session" {
            security.push(json!({"apiKeyQuery": []}));
        }
        for op in item.as_object_mut().into_iter().flat_map(|m| m.values_mut()) {
            op["security"] = Value::Array(security.clone());
            add_errors(&mut op["responses"], gen, &["401", "403", "429"]);
        }
    }
}

/// The JSON Schema (2020-12) of every WebSocket text message, client and server.
pub fn ws_schema() -> Value {
    let mut gen = SchemaGenerator::new(SchemaSettings::draft2020_12());
    let client = gen.subschema_for::<ws::ClientMessage>();
    let server = gen.subschema_for::<ws::ServerMessage>();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "facedit /v1/session messages",
        "description": "Text messages of the WebSocket session; binary messages carry weights as \
            little-endian u64 seq, u32 start, u32 end, u32 channels, then f32 weights row-major.",
        "oneOf": [client, server],
        "$defs": gen.take_definitions(true),
    })
}

/// Every route: the editing routes here, the rest in [`add_info_paths`].
fn paths(gen: &mut SchemaGenerator) -> Value {
    let anim_in = animation_body(gen);
    let anim_out = animation_answer(gen);
    let mut p = Map::new();
    p.insert(
        "/v1/controls".into(),
        post(
            "Animation → control curves",
            anim_in.clone(),
            answer(gen.subschema_for::<anim::ControlCurves>()),
            gen,
            vec![],
        ),
    );
    p.insert(
        "/v1/edit".into(),
        post(
            "Animation + edits + mode → edited animation",
            json_body(gen.subschema_for::<edit::EditRequest>()),
            anim_out.clone(),
            gen,
            vec![],
        ),
    );
    p.insert(
        "/v1/clean".into(),
        post(
            "Noisy animation → cleaned through controls and networks",
            anim_in,
            anim_out.clone(),
            gen,
            vec![strength_param()],
        ),
    );
    p.insert(
        "/v1/synthesize".into(),
        post(
            "Control curves → animation",
            json_body(gen.subschema_for::<anim::ControlCurves>()),
            anim_out,
            gen,
            vec![],
        ),
    );
    add_info_paths(&mut p, gen);
    Value::Object(p)
}

/// The description, version, session and operational routes.
fn add_info_paths(p: &mut Map<String, Value>, gen: &mut SchemaGenerator) {
    p.insert(
        "/v1/model".into(),
        get(
            "The loaded model: regions, controls, fps",
            answer(gen.subschema_for::<info::ModelInfo>()),
            gen,
        ),
    );
    p.insert(
        "/v1/version".into(),
        get(
            "Service, API and bundle versions",
            answer(gen.subschema_for::<info::VersionInfo>()),
            gen,
        ),
    );
    p.insert(
        "/v1/openapi.json".into(),
        get(
            "This document",
            json!({"200": {
        "description": "OpenAPI 3.1", "content": {"application/json": {}}}}),
            gen,
        ),
    );
    p.insert("/v1/session".into(), session_path(gen));
    add_rig_paths(p, gen);
    p.insert(
        "/healthz".into(),
        get("Liveness", answer(gen.subschema_for::<info::Health>()), gen),
    );
    p.insert(
        "/readyz".into(),
        get(
            "Readiness: 200 once the bundle is loaded, 503 while loading \
        or shutting down",
            answer(gen.subschema_for::<info::Readiness>()),
            gen,
        ),
    );
    p.insert(
        "/metrics".into(),
        get(
            "Prometheus metrics",
            json!({"200": {
        "description": "OpenMetrics text format (which Prometheus scrapes)",
        "content": {"application/openmetrics-text; version=1.0.0; charset=utf-8": {}}}}),
            gen,
        ),
    );
}

/// The reference rig: its description and its binary geometry (404 without `--rig-dir`).
fn add_rig_paths(p: &mut Map<String, Value>, gen: &mut SchemaGenerator) {
    let mut info = answer(gen.subschema_for::<rig::RigInfo>());
    add_errors(&mut info, gen, &["404"]);
    p.insert(
        "/v1/rig".into(),
        json!({"get": {"summary": "The reference rig: vertex and triangle counts, blendshape \
            names (ARKit camelCase), units, bounds; 404 when the service runs without --rig-dir",
            "responses": info}}),
    );
    let mut geometry = json!({"200": {"description": "Little-endian: magic `FRIG`, u32 version \
        (1), u32 V, u32 F, u32 S; f32 x 3V neutral positions (m); u32 x 3F triangle indices; then \
        per shape (order of RigInfo.shapes) u32 n, u32 x n ascending vertex indices, f32 x 3n \
        deltas (m). Pose = neutral + sum of w x delta.",
        "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}}});
    add_errors(&mut geometry, gen, &["404"]);
    p.insert(
        "/v1/rig/geometry".into(),
        json!({"get": {"summary": "The rig's mesh and sparse blendshape deltas (binary)",
            "responses": geometry}}),
    );
}

fn post(
    summary: &str,
    body: Value,
    ok: Value,
    gen: &mut SchemaGenerator,
    params: Vec<Value>,
) -> Value {
    let mut responses = ok;
    add_errors(&mut responses, gen, &["400", "406", "413", "415", "422", "503"]);
    json!({"post": {"summary": summary, "parameters": params, "requestBody": body, "responses": responses}})
}

fn get(summary: &str, ok: Value, gen: &mut SchemaGenerator) -> Value {
    let mut responses = ok;
    add_errors(&mut responses, gen, &["503"]);
    json!({"get": {"summary": summary, "responses": responses}})
}

fn add_errors(responses: &mut Value, gen: &mut SchemaGenerator, codes: &[&str]) {
    let schema = gen.subschema_for::<error::ErrorBody>();
    for code in codes {
        responses[*code] =
            json!({"description": "Error", "content": {"application/json": {"schema": schema}}});
    }
}

fn json_body(schema: impl Into<Value>) -> Value {
    json!({"required": true, "content": {"application/json": {"schema": schema.into()}}})
}

fn answer(schema: impl Into<Value>) -> Value {
    json!({"200": {"description": "OK", "content": {"application/json": {"schema": schema.into()}}}})
}

fn animation_body(gen: &mut SchemaGenerator) -> Value {
    let schema: Value = gen.subschema_for::<anim::Animation>().into();
    json!({"required": true, "content": {
        "application/json": {"schema": schema},
        "text/csv": {"schema": {"type": "string", "description": "Live Link Face CSV"}}}})
}

fn animation_answer(gen: &mut SchemaGenerator) -> Value {
    let schema: Value = gen.subschema_for::<anim::Animation>().into();
    json!({"200": {"description": "The animation, in the request's format unless `Accept` says \
        otherwise; CSV keeps timecodes and rotation columns", "content": {
        "application/json": {"schema": schema},
        "text/csv": {"schema": {"type": "string"}}}}})
}

fn strength_param() -> Value {
    let schema: Value = schema_of::<edit::CleanQuery>()["properties"]["strength"].clone();
    json!({"name": "strength", "in": "query", "required": false, "schema": schema})
}

fn session_path(gen: &mut SchemaGenerator) -> Value {
    let mut responses = json!({"101": {"description": "Switching to the WebSocket protocol; \
        messages are described by ws.schema.json"}});
    add_errors(&mut responses, gen, &["400", "503"]);
    json!({"get": {"summary": "Interactive editing session (WebSocket)", "responses": responses}})
}

fn schema_of<T: JsonSchema>() -> Value {
    SchemaGenerator::new(SchemaSettings::draft2020_12())
        .into_root_schema_for::<T>()
        .into()
}
