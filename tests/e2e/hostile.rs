//! Hostile input, table-driven: malformed CSV and JSON bodies, absurd numbers, bad ranges, deep
//! nesting, wrong content types and oversize bodies. Every case must get a 4xx whose body is the
//! project's JSON error (`{"error": {"code", "message", "field"}}`), and the server must keep
//! serving: `/healthz` after each case and one valid edit at the end. Malformed WebSocket
//! messages get an `error` naming their field (and `seq` when valid), the session open.

use facedit_proto::{self as wire, ClientMessage, EditOp, EditRequest, ErrorBody, ErrorCode, ExportFormat, ServerMessage, SessionOptions};
use facedit_service::config::Config;
use facedit_tests::{animation, model, Server};

/// One malformed request and the statuses it may get.
struct Case {
    name: &'static str,
    method: &'static str,
    path: String,
    content_type: Option<&'static str>,
    body: Vec<u8>,
    /// Acceptable statuses (all 4xx).
    expect: &'static [u16],
}

const BAD: &[u16] = &[400, 422];

/// Cases that fail today, with the owner's fix; reported by the test but not counted, so that
/// the suite stays green until the fix lands (then the test says to drop the entry).
const KNOWN: &[(&str, &str)] = &[];
const TOO_BIG: &[u16] = &[413];

fn json(name: &'static str, path: &str, body: impl Into<Vec<u8>>, expect: &'static [u16]) -> Case {
    Case {
        name,
        method: "POST",
        path: path.into(),
        content_type: Some(wire::JSON),
        body: body.into(),
        expect,
    }
}

fn csv(name: &'static str, body: impl Into<Vec<u8>>, expect: &'static [u16]) -> Case {
    Case {
        name,
        method: "POST",
        path: "/v1/controls".into(),
        content_type: Some(wire::CSV),
        body: body.into(),
        expect,
    }
}

/// A valid Live Link Face CSV of `frames` frames over `names` (PascalCase), `sep`-separated.
fn livelink_csv(names: &[String], frames: usize, sep: &str) -> String {
    let mut out = format!("Timecode{sep}BlendShapeCount");
    for n in names {
        out.push_str(sep);
        out.push_str(&pascal(n));
    }
    out.push('\n');
    for t in 0..frames {
        out.push_str(&format!(
            "00:00:{:02}:{:02}.000{sep}{}",
            t / 60,
            t % 60,
            names.len()
        ));
        for c in 0..names.len() {
            out.push_str(&format!("{sep}{:.3}", 0.2 + 0.01 * ((t + c) % 10) as f32));
        }
        out.push('\n');
    }
    out
}

fn pascal(name: &str) -> String {
    let mut chars = name.chars();
    chars
        .next()
        .map(|c| c.to_uppercase().chain(chars).collect())
        .unwrap_or_default()
}

/// The JSON of `anim` with the first weight replaced by the raw token `token`.
fn with_first_weight(anim: &wire::Animation, token: &str) -> Vec<u8> {
    let mut a = anim.clone();
    a.frames[0][0] = 0.123_456_7;
    let text = serde_json::to_string(&a).expect("serialise");
    text.replacen("0.1234567", token, 1).into_bytes()
}

/// An edit request on `anim` with one op given as raw JSON (to reach values proto cannot build).
fn edit_with_raw_op(anim: &wire::Animation, op: &str) -> Vec<u8> {
    let req = EditRequest {
        animation: Some(anim.clone()),
        ..Default::default()
    };
    let text = serde_json::to_string(&req).expect("serialise");
    text.replacen("\"edits\":[]", &format!("\"edits\":[{op}]"), 1)
        .into_bytes()
}

fn edit_body(anim: &wire::Animation, op: EditOp) -> Vec<u8> {
    let req = EditRequest {
        animation: Some(anim.clone()),
        edits: vec![op],
        ..Default::default()
    };
    serde_json::to_vec(&req).expect("serialise")
}

/// Cases on CSV bodies.
fn csv_cases(names: &[String]) -> Vec<Case> {
    let good = livelink_csv(names, 30, ",");
    let mut ragged: Vec<String> = good.lines().map(str::to_owned).collect();
    ragged[5] = ragged[5]
        .rsplit_once(',')
        .map(|(a, _)| a.to_owned())
        .unwrap_or_default();
    let first_value = |token: &str| {
        let mut lines: Vec<String> = good.lines().map(str::to_owned).collect();
        let mut cells: Vec<&str> = lines[1].split(',').collect();
        cells[2] = token;
        lines[1] = cells.join(",");
        lines.join("\n")
    };
    let mut million = String::from("Timecode,BlendShapeCount,JawOpen\n");
    million.extend((0..1_000_000).map(|t| {
        format!(
            "00:{:02}:{:02}:{:02}.0,1,0\n",
            t / 3600 % 60,
            t / 60 % 60,
            t % 60
        )
    }));
    vec![
        csv(
            "csv truncated mid-row",
            &good.as_bytes()[..good.len() * 2 / 3],
            BAD,
        ),
        csv(
            "csv header only",
            good.lines().next().unwrap_or_default().to_owned(),
            BAD,
        ),
        csv("csv empty body", "", BAD),
        csv("csv semicolon delimiter", livelink_csv(names, 30, ";"), BAD),
        csv("csv tab delimiter", livelink_csv(names, 30, "\t"), BAD),
        csv("csv NaN value", first_value("NaN"), BAD),
        csv("csv inf value", first_value("inf"), BAD),
        csv("csv huge value (f32 overflow)", first_value("1e39"), BAD),
        csv("csv not a number", first_value("zero"), BAD),
        csv("csv ragged row", ragged.join("\n"), BAD),
        csv(
            "csv bad timecode",
            good.replacen("00:00:00:00.000", "noon", 1),
            BAD,
        ),
        csv(
            "csv timecodes going back",
            good.replacen("00:00:00:05.000", "00:00:00:01.000", 1),
            BAD,
        ),
        csv(
            "csv not UTF-8",
            b"Timecode,JawOpen\n\xff\xfe,0.1\n".to_vec(),
            BAD,
        ),
        csv("csv 10^6 frames", million, TOO_BIG),
    ]
}

/// Cases on JSON animation bodies.
fn animation_cases(anim: &wire::Animation) -> Vec<Case> {
    let mut ragged = anim.clone();
    ragged.frames[3].pop();
    let mut no_names = anim.clone();
    no_names.names.clear();
    let mut zero_fps = anim.clone();
    zero_fps.fps = 0.0;
    let mut neg_fps = anim.clone();
    neg_fps.fps = -60.0;
    let mut empty = anim.clone();
    empty.frames.clear();
    let million = wire::Animation {
        fps: 60.0,
        names: vec![anim.names[0].clone()],
        frames: vec![vec![0.0]; 1_000_000],
        timecodes: None,
    };
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    let deep_field = format!(
        "{{\"fps\":60,\"names\":[],\"frames\":{}{}}}",
        "[".repeat(5000),
        "]".repeat(5000)
    );
    let to_json = |a: &wire::Animation| serde_json::to_vec(a).expect("serialise");
    vec![
        json(
            "json NaN token",
            "/v1/controls",
            with_first_weight(anim, "NaN"),
            BAD,
        ),
        json(
            "json Infinity token",
            "/v1/controls",
            with_first_weight(anim, "Infinity"),
            BAD,
        ),
        json(
            "json 1e39 (inf as f32)",
            "/v1/controls",
            with_first_weight(anim, "1e39"),
            BAD,
        ),
        json(
            "json 1e400 (beyond f64)",
            "/v1/controls",
            with_first_weight(anim, "1e400"),
            BAD,
        ),
        json(
            "json string weight",
            "/v1/controls",
            with_first_weight(anim, "\"0.5\""),
            BAD,
        ),
        json(
            "json null weight",
            "/v1/controls",
            with_first_weight(anim, "null"),
            BAD,
        ),
        json("json ragged frames", "/v1/controls", to_json(&ragged), BAD),
        json(
            "json names do not match columns",
            "/v1/controls",
            to_json(&no_names),
            BAD,
        ),
        json("json fps 0", "/v1/controls", to_json(&zero_fps), BAD),
        json("json fps negative", "/v1/controls", to_json(&neg_fps), BAD),
        json(
            "json fps huge",
            "/v1/controls",
            String::from_utf8_lossy(&to_json(anim)).replacen("\"fps\":60.0", "\"fps\":1e308", 1),
            BAD,
        ),
        json("json no frames", "/v1/controls", to_json(&empty), BAD),
        json(
            "json 10^6 frames",
            "/v1/controls",
            to_json(&million),
            TOO_BIG,
        ),
        json(
            "json unknown field",
            "/v1/controls",
            String::from_utf8_lossy(&to_json(anim)).replacen('{', "{\"extra\":1,", 1),
            BAD,
        ),
        json(
            "json truncated",
            "/v1/controls",
            to_json(anim)[..200].to_vec(),
            BAD,
        ),
        json("json not an object", "/v1/controls", "[1,2,3]", BAD),
        json("json empty array as an edit request", "/v1/edit", "[]", &[400]),
        json(
            "json animation as an array of its fields",
            "/v1/controls",
            format!("[60, {:?}, [[0.1]]]", anim.names[..1].to_vec()),
            &[400],
        ),
        json("json empty body", "/v1/controls", "", BAD),
        json("json deep array nesting", "/v1/controls", deep, BAD),
        json(
            "json deep nesting in a field",
            "/v1/controls",
            deep_field,
            BAD,
        ),
        json(
            "json not UTF-8",
            "/v1/controls",
            b"{\"fps\":\xff}".to_vec(),
            BAD,
        ),
    ]
}

/// Cases on edit, clean and synthesize bodies.
fn edit_cases(anim: &wire::Animation, control: &str) -> Vec<Case> {
    let n = anim.frames.len();
    let set = |start, end, value, ramp| EditOp::Set {
        control: control.into(),
        start,
        end,
        value: Some(value),
        values: None,
        ramp,
    };
    let unknown = EditOp::Offset {
        control: "no_such_control".into(),
        start: 0,
        end: 10,
        amount: 0.1,
        ramp: 0,
    };
    let bad_values = EditOp::Set {
        control: control.into(),
        start: 0,
        end: 10,
        value: None,
        values: Some(vec![0.1; 3]),
        ramp: 0,
    };
    let both = EditOp::Set {
        control: control.into(),
        start: 0,
        end: 10,
        value: Some(0.1),
        values: Some(vec![0.1; 10]),
        ramp: 0,
    };
    let smooth0 = EditOp::Smooth {
        control: control.into(),
        start: 0,
        end: 10,
        radius: 0,
        ramp: 0,
    };
    let smooth_huge = EditOp::Smooth {
        control: control.into(),
        start: 0,
        end: 10,
        radius: usize::MAX,
        ramp: 0,
    };
    let lock = EditRequest {
        animation: Some(anim.clone()),
        locks: vec![wire::Lock {
            channels: vec!["noSuchChannel".into()],
            start: None,
            end: None,
        }],
        ..Default::default()
    };
    let lock_range = EditRequest {
        animation: Some(anim.clone()),
        locks: vec![wire::Lock {
            channels: vec![],
            start: Some(20),
            end: Some(10),
        }],
        ..Default::default()
    };
    let both_bodies = EditRequest {
        animation: Some(anim.clone()),
        animation_csv: Some("Timecode\n".into()),
        ..Default::default()
    };
    let neither = EditRequest::default();
    let curves = wire::ControlCurves {
        fps: 60.0,
        names: vec!["no_such_control".into()],
        frames: vec![vec![0.0]; 10],
        timecodes: None,
    };
    let anim_json = serde_json::to_vec(anim).expect("serialise");
    vec![
        json(
            "edit unknown control",
            "/v1/edit",
            edit_body(anim, unknown),
            BAD,
        ),
        json(
            "edit reversed range",
            "/v1/edit",
            edit_body(anim, set(20, 10, 0.1, 0)),
            BAD,
        ),
        json(
            "edit empty range",
            "/v1/edit",
            edit_body(anim, set(10, 10, 0.1, 0)),
            BAD,
        ),
        json(
            "edit range past the end",
            "/v1/edit",
            edit_body(anim, set(n - 5, n + 5, 0.1, 0)),
            BAD,
        ),
        json(
            "edit range far past the end",
            "/v1/edit",
            edit_body(anim, set(usize::MAX - 1, usize::MAX, 0.1, 0)),
            BAD,
        ),
        json(
            "edit huge ramp",
            "/v1/edit",
            edit_body(anim, set(10, 20, 0.1, usize::MAX)),
            BAD,
        ),
        json(
            "edit negative start",
            "/v1/edit",
            edit_with_raw_op(
                anim,
                &format!(r#"{{"op":"set","control":"{control}","start":-5,"end":10,"value":0.1}}"#),
            ),
            BAD,
        ),
        json(
            "edit start beyond u64",
            "/v1/edit",
            edit_with_raw_op(
                anim,
                &format!(
                    r#"{{"op":"set","control":"{control}","start":1e20,"end":10,"value":0.1}}"#
                ),
            ),
            BAD,
        ),
        json(
            "edit value 1e39 (inf as f32)",
            "/v1/edit",
            edit_with_raw_op(
                anim,
                &format!(
                    r#"{{"op":"offset","control":"{control}","start":0,"end":10,"amount":1e39}}"#
                ),
            ),
            BAD,
        ),
        json(
            "edit scale factor 1e39",
            "/v1/edit",
            edit_with_raw_op(
                anim,
                &format!(
                    r#"{{"op":"scale","control":"{control}","start":0,"end":10,"factor":1e39}}"#
                ),
            ),
            BAD,
        ),
        json(
            "edit unknown op",
            "/v1/edit",
            edit_with_raw_op(anim, r#"{"op":"explode","start":0,"end":10}"#),
            BAD,
        ),
        json(
            "edit values length mismatch",
            "/v1/edit",
            edit_body(anim, bad_values),
            BAD,
        ),
        json(
            "edit value and values",
            "/v1/edit",
            edit_body(anim, both),
            BAD,
        ),
        json(
            "edit smooth radius 0",
            "/v1/edit",
            edit_body(anim, smooth0),
            BAD,
        ),
        json(
            "edit smooth radius huge",
            "/v1/edit",
            edit_body(anim, smooth_huge),
            BAD,
        ),
        json(
            "edit open mouth negative",
            "/v1/edit",
            edit_body(
                anim,
                EditOp::OpenMouth {
                    start: 0,
                    end: 10,
                    value: -1.0,
                    ramp: 0,
                },
            ),
            BAD,
        ),
        json(
            "edit lock unknown channel",
            "/v1/edit",
            serde_json::to_vec(&lock).expect("serialise"),
            BAD,
        ),
        json(
            "edit lock reversed range",
            "/v1/edit",
            serde_json::to_vec(&lock_range).expect("serialise"),
            BAD,
        ),
        json(
            "edit lock as an empty array",
            "/v1/edit",
            serde_json::to_string(&EditRequest { animation: Some(anim.clone()), ..Default::default() })
                .expect("serialise")
                .replacen("\"locks\":[]", "\"locks\":[[]]", 1),
            &[400],
        ),
        json(
            "edit animation and animation_csv",
            "/v1/edit",
            serde_json::to_vec(&both_bodies).expect("serialise"),
            BAD,
        ),
        json(
            "edit no animation",
            "/v1/edit",
            serde_json::to_vec(&neither).expect("serialise"),
            BAD,
        ),
        json(
            "edit 10^5 ops",
            "/v1/edit",
            serde_json::to_vec(&EditRequest {
                animation: Some(anim.clone()),
                edits: vec![set(0, 1, 0.1, 0); 100_000],
                ..Default::default()
            })
            .expect("serialise"),
            &[400, 413, 422],
        ),
        json(
            "clean strength 2",
            "/v1/clean?strength=2",
            anim_json.clone(),
            BAD,
        ),
        json(
            "clean strength NaN",
            "/v1/clean?strength=NaN",
            anim_json.clone(),
            BAD,
        ),
        json(
            "clean strength -1",
            "/v1/clean?strength=-1",
            anim_json.clone(),
            BAD,
        ),
        json(
            "clean strength not a number",
            "/v1/clean?strength=lots",
            anim_json.clone(),
            BAD,
        ),
        json(
            "synthesize unknown control",
            "/v1/synthesize",
            serde_json::to_vec(&curves).expect("serialise"),
            BAD,
        ),
    ]
}

/// Cases on headers, methods and sizes.
fn envelope_cases(anim: &wire::Animation) -> Vec<Case> {
    let body = serde_json::to_vec(anim).expect("serialise");
    let with_type = |name, ct: Option<&'static str>| Case {
        name,
        method: "POST",
        path: "/v1/controls".into(),
        content_type: ct,
        body: body.clone(),
        expect: &[415],
    };
    let big = vec![b' '; 33 * 1024 * 1024];
    vec![
        with_type("content type text/plain", Some("text/plain")),
        with_type("content type application/xml", Some("application/xml")),
        with_type("no content type", None),
        with_type("content type garbage", Some(";;;")),
        Case {
            name: "JSON sent as text/csv",
            method: "POST",
            path: "/v1/controls".into(),
            content_type: Some(wire::CSV),
            body: body.clone(),
            expect: BAD,
        },
        Case {
            name: "edit body as text/csv",
            method: "POST",
            path: "/v1/edit".into(),
            content_type: Some(wire::CSV),
            body: body.clone(),
            expect: &[400, 415, 422],
        },
        Case {
            name: "oversize body (33 MiB > 32 MiB)",
            method: "POST",
            path: "/v1/edit".into(),
            content_type: Some(wire::JSON),
            body: big,
            expect: TOO_BIG,
        },
        Case {
            name: "GET on a POST route",
            method: "GET",
            path: "/v1/edit".into(),
            content_type: None,
            body: vec![],
            expect: &[405],
        },
        Case {
            name: "DELETE on the model",
            method: "DELETE",
            path: "/v1/model".into(),
            content_type: None,
            body: vec![],
            expect: &[405],
        },
        Case {
            name: "unknown route",
            method: "POST",
            path: "/v1/nothing".into(),
            content_type: Some(wire::JSON),
            body: body.clone(),
            expect: &[404],
        },
        Case {
            name: "session route without upgrade",
            method: "GET",
            path: "/v1/session".into(),
            content_type: None,
            body: vec![],
            expect: &[400, 426],
        },
    ]
}

/// Sends `case`; returns why it failed, if it did.
async fn check(server: &Server, case: &Case) -> Option<String> {
    let mut headers = vec![("accept", wire::JSON)];
    if let Some(ct) = case.content_type {
        headers.push(("content-type", ct));
    }
    let reply = match server
        .request(case.method, &case.path, &headers, case.body.clone())
        .await
    {
        Ok(reply) => reply,
        Err(e) => return Some(format!("{}: no answer ({e})", case.name)),
    };
    let text: String = reply.text().chars().take(200).collect();
    if !case.expect.contains(&reply.status) {
        return Some(format!(
            "{}: status {} (expected {:?}): {text}",
            case.name, reply.status, case.expect
        ));
    }
    let content_type = reply
        .headers
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("");
    if !content_type.starts_with(wire::JSON)
        || serde_json::from_slice::<ErrorBody>(&reply.body).is_err()
    {
        return Some(format!(
            "{}: {} without the JSON error body ({content_type}): {text}",
            case.name, reply.status
        ));
    }
    match server.request("GET", "/healthz", &[], Vec::new()).await {
        Ok(r) if r.status == 200 => None,
        _ => Some(format!(
            "{}: the server stopped serving after it",
            case.name
        )),
    }
}

#[tokio::test]
async fn malformed_requests_get_a_4xx_json_error_and_the_server_keeps_serving() {
    let server = Server::start_with(Config::from_defaults()).await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 120, 60.0);
    let control = info.controls[0].id.clone();
    let mut cases = csv_cases(&info.channels);
    cases.extend(animation_cases(&anim));
    cases.extend(edit_cases(&anim, &control));
    cases.extend(envelope_cases(&anim));
    let mut failures = Vec::new();
    for case in &cases {
        let known = KNOWN.iter().find(|(name, _)| *name == case.name);
        match (check(&server, case).await, known) {
            (Some(failure), None) => failures.push(failure),
            (Some(failure), Some((_, fix))) => eprintln!("known failure: {failure}\n  fix: {fix}"),
            (None, Some((name, _))) => eprintln!("{name:?} passes now: remove it from KNOWN"),
            (None, None) => {}
        }
    }
    // Still serving real work after all of it.
    let req = EditRequest {
        animation: Some(anim.clone()),
        edits: vec![EditOp::CloseMouth {
            start: 40,
            end: 60,
            ramp: 3,
        }],
        ..Default::default()
    };
    let reply = server.post_json("/v1/edit", &req, wire::JSON).await;
    assert_eq!(
        reply.status,
        200,
        "a valid edit after the hostile cases: {}",
        reply.text()
    );
    assert!(
        failures.is_empty(),
        "{} of {} hostile cases failed:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
    server
        .stop(std::time::Duration::from_secs(10))
        .await
        .expect("stop");
}

/// A keys file holding the hash of `key` (the service's own hash function).
fn keys_file(key: &str) -> std::path::PathBuf {
    let hex: String = facedit_service::http::auth::hash_key(key).iter().map(|b| format!("{b:02x}")).collect();
    let path = std::env::temp_dir().join(format!("facedit-e2e-keys-{}", std::process::id()));
    std::fs::write(&path, format!("e2e {hex}\n")).expect("keys file");
    path
}

#[tokio::test]
async fn strangers_get_nothing_on_a_real_port() {
    let key = "e2e-key-that-is-long-enough";
    let mut config = Config::from_defaults();
    config.api_keys_file = Some(keys_file(key));
    let server = Server::start_with(config).await;
    // No key, a wrong key: 401 with the JSON error, on REST and on the WebSocket upgrade.
    for headers in [vec![], vec![("authorization", "Bearer wrong-key")]] {
        let reply = server.request("GET", "/v1/model", &headers, Vec::new()).await.expect("GET");
        assert_eq!(reply.status, 401, "{}", reply.text());
        assert!(!reply.headers.contains_key(wire::BUNDLE_HEADER), "nor which model runs here");
        assert_eq!(reply.json::<ErrorBody>().error.code, wire::ErrorCode::Unauthorized);
    }
    let refused = tokio_tungstenite::connect_async(format!("ws://{}/v1/session", server.addr)).await;
    match refused {
        Err(tokio_tungstenite::tungstenite::Error::Http(res)) => assert_eq!(res.status().as_u16(), 401),
        other => panic!("the upgrade without a key was not refused: {:?}", other.map(|(_, r)| r.status())),
    }
    // The right key gets in, through the header and, for the upgrade, through the query.
    let bearer = format!("Bearer {key}");
    assert_eq!(server.request("GET", "/v1/model", &[("authorization", &bearer)], Vec::new()).await.expect("GET").status, 200);
    let url = format!("ws://{}/v1/session?api_key={key}", server.addr);
    assert!(tokio_tungstenite::connect_async(url).await.is_ok(), "the upgrade with the key");
    assert_eq!(server.get("/healthz").await.status, 200, "probes stay open");
    server.stop(std::time::Duration::from_secs(10)).await.expect("stop");
}

/// `msg` as JSON text with the field at `pointer` (`/animation/fps`) set to the raw JSON `token`
/// (which may be no JSON at all: `NaN`), or removed when `None`.
fn message_with(msg: &ClientMessage, pointer: &str, token: Option<&str>) -> String {
    const MARK: &str = "\u{1}token\u{1}";
    let mut json = serde_json::to_value(msg).expect("serialise");
    let (parent, key) = pointer.rsplit_once('/').expect("a JSON pointer");
    match (json.pointer_mut(parent).expect("the field's parent"), token) {
        (serde_json::Value::Object(fields), Some(_)) => {
            fields.insert(key.into(), MARK.into());
        }
        (serde_json::Value::Object(fields), None) => {
            fields.remove(key);
        }
        (serde_json::Value::Array(items), Some(_)) => items[key.parse::<usize>().expect("an index")] = MARK.into(),
        (other, _) => panic!("{pointer}: no field in {other}"),
    }
    json.to_string().replacen(&serde_json::to_string(MARK).expect("serialise"), token.unwrap_or(""), 1)
}

/// A malformed message: a valid one, the field changed (a JSON pointer) and its raw value (or
/// None: removed); then the `seq` its error carries, the field it names, words of its message.
type MessageCase<'a> = (&'a ClientMessage, &'a str, Option<&'a str>, Option<u64>, Option<&'a str>, &'a str);

#[tokio::test]
async fn malformed_messages_get_an_error_naming_their_field_and_the_session_keeps_serving() {
    let server = Server::start().await;
    let info = model(&server).await;
    let anim = animation(&info.channels, 32, info.fps);
    let open = ClientMessage::Open { animation: Some(anim.clone()), animation_csv: None, options: SessionOptions::default() };
    let lock = wire::Lock { channels: vec![anim.names[0].clone()], start: Some(0), end: Some(4) };
    let edit = ClientMessage::Edit { seq: 7, ops: vec![EditOp::CloseMouth { start: 0, end: 4, ramp: 0 }], locks: Some(vec![lock]) };
    let export = ClientMessage::Export { seq: 8, format: ExportFormat::Json };
    let cases: &[MessageCase] = &[
        (&open, "/animation/fps", Some("\"30\""), None, Some("animation.fps"), "invalid type: string \"30\", expected a number"),
        (&edit, "/locks/0/start", Some("\"4\""), Some(7), Some("locks[0].start"), "expected a whole number ≥ 0"),
        (&open, "/animation/fps", None, None, Some("animation.fps"), "missing field `fps`"),
        (&open, "/options/mode", Some("\"fast\""), None, Some("options.mode"), "unknown mode \"fast\"; expected preserve or regenerate"),
        (&open, "/options/binary", Some("\"yes\""), None, Some("options.binary"), "expected a boolean"),
        (&open, "/options/colour", Some("1"), None, Some("options.colour"), "unknown field `colour`"),
        (&open, "/options", Some("[]"), None, Some("options"), "expected a JSON object, got an array"),
        (&open, "/animation/frames/0", Some("[NaN]"), None, Some("animation.frames[0][0]"), "JSON has no NaN or Infinity"),
        (&edit, "/locks/0/channels", Some("\"jawOpen\""), Some(7), Some("locks[0].channels"), "expected an array"),
        (&edit, "/locks/0/start", Some("-1"), Some(7), Some("locks[0].start"), "invalid value: integer `-1`"),
        (&edit, "/ops", Some("\"close_mouth\""), Some(7), Some("ops"), "expected an array"),
        (&edit, "/ops/0/op", Some("\"wiggle\""), Some(7), Some("ops[0].op"), "unknown op \"wiggle\"; expected one of set, offset,"),
        // Broken before its `seq` (keys in alphabetical order), the message has none.
        (&edit, "/ops/0/end", Some("Infinity"), None, Some("ops[0].end"), "JSON has no NaN or Infinity"),
        (&edit, "/seq", Some("-1"), None, Some("seq"), "invalid value: integer `-1`"),
        (&edit, "/seq", Some("1.5"), None, Some("seq"), "1.5"),
        (&edit, "/seq", Some("\"20\""), None, Some("seq"), "invalid type: string \"20\""),
        (&edit, "/type", Some("\"wiggle\""), Some(7), Some("type"), "unknown type \"wiggle\"; expected one of open, edit, export"),
        (&export, "/format", Some("\"xml\""), Some(8), Some("format"), "unknown format \"xml\"; expected json or csv"),
    ];
    let mut client = server.session().await.expect("session");
    let mut failures = Vec::new();
    let raw = [("not json", "the message is not valid JSON"), ("[]", "expected a JSON object, got an array"), ("", "the message is empty")];
    let sent = cases
        .iter()
        .map(|&(msg, pointer, token, seq, field, says)| (message_with(msg, pointer, token), seq, field, says))
        .chain(raw.iter().map(|&(text, says)| (text.to_owned(), None, None, says)));
    for (text, seq, field, says) in sent {
        client.send_raw(&text).await.expect("send");
        match client.recv_json().await.expect("an answer") {
            ServerMessage::Error { seq: got, error }
                if (got, error.code, error.field.as_deref()) == (seq, ErrorCode::BadRequest, field) && error.message.contains(says) => {}
            other => {
                let text: String = text.chars().take(160).collect();
                failures.push(format!("{text}\n  expected seq {seq:?}, field {field:?}, {says:?}; got {other:?}"))
            }
        }
    }
    assert!(failures.is_empty(), "{} of {} messages:\n{}", failures.len(), cases.len() + raw.len(), failures.join("\n"));
    // None of them opened or changed the session: it opens and edits as usual.
    client.send(&open).await.expect("send");
    assert!(matches!(client.recv_json().await.expect("opened"), ServerMessage::Opened { .. }));
    client.send(&edit).await.expect("send");
    loop {
        match client.recv_json().await.expect("an answer") {
            ServerMessage::Frames { .. } => continue,
            ServerMessage::Done { seq, .. } => break assert_eq!(seq, 7),
            other => panic!("expected the edit's frames and done, got {other:?}"),
        }
    }
    client.close().await.expect("close");
    server.stop(std::time::Duration::from_secs(10)).await.expect("stop");
}
