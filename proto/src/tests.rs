//! Freezes the wire format: snapshot tests (hand-written JSON on purpose, as a client would send
//! it) and the committed OpenAPI / WebSocket schemas against the types.

use serde_json::{json, Value};

use crate::*;

/// Serialises `value` and compares it with the expected JSON, then parses it back.
fn snapshot<T>(value: &T, expected: Value)
where
    T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug,
{
    let actual = serde_json::to_value(value).expect("serialise");
    assert_eq!(actual, expected);
    let back: T = serde_json::from_value(expected).expect("parse the snapshot back");
    assert_eq!(&back, value);
}

#[test]
fn animation_snapshot() {
    let anim = Animation {
        fps: 60.0,
        names: vec!["jawOpen".into(), "HeadYaw".into()],
        frames: vec![vec![0.25, 0.5], vec![0.0, -0.125]],
        timecodes: None,
    };
    snapshot(
        &anim,
        json!({"fps": 60.0, "names": ["jawOpen", "HeadYaw"],
        "frames": [[0.25, 0.5], [0.0, -0.125]]}),
    );
}

#[test]
fn edit_request_snapshot() {
    let req = EditRequest {
        animation: None,
        animation_csv: Some("Timecode,BlendShapeCount\n".into()),
        edits: vec![
            EditOp::Set {
                control: "lips_inner_vertical".into(),
                start: 10,
                end: 40,
                value: Some(0.5),
                values: None,
                ramp: 4,
            },
            EditOp::CloseMouth {
                start: 50,
                end: 60,
                ramp: 0,
            },
        ],
        locks: vec![Lock {
            channels: vec!["jawOpen".into()],
            start: Some(0),
            end: Some(5),
        }],
        mode: Mode::Regenerate,
    };
    snapshot(
        &req,
        json!({
        "animation_csv": "Timecode,BlendShapeCount\n",
        "edits": [
            {"op": "set", "control": "lips_inner_vertical", "start": 10, "end": 40, "value": 0.5, "ramp": 4},
            {"op": "close_mouth", "start": 50, "end": 60, "ramp": 0}],
        "locks": [{"channels": ["jawOpen"], "start": 0, "end": 5}],
        "mode": "regenerate"}),
    );
}

#[test]
fn session_messages_snapshot() {
    let edit = ClientMessage::Edit {
        seq: 3,
        ops: vec![EditOp::Offset {
            control: "mouth_corner_left".into(),
            start: 0,
            end: 8,
            amount: 0.25,
            ramp: 2,
        }],
        locks: None,
    };
    snapshot(
        &edit,
        json!({"type": "edit", "seq": 3, "ops": [{"op": "offset",
        "control": "mouth_corner_left", "start": 0, "end": 8, "amount": 0.25, "ramp": 2}]}),
    );
    let frames = ServerMessage::Frames {
        seq: 3,
        start: 0,
        end: 1,
        weights: vec![vec![0.5]],
    };
    snapshot(
        &frames,
        json!({"type": "frames", "seq": 3, "start": 0, "end": 1, "weights": [[0.5]]}),
    );
    let done = ServerMessage::Done {
        seq: 7,
        folded: vec![4, 5, 6],
        changed_frames: 12,
    };
    snapshot(
        &done,
        json!({"type": "done", "seq": 7, "folded": [4, 5, 6], "changed_frames": 12}),
    );
    // Nothing folded: still there, as the README shows it.
    let alone = ServerMessage::Done { seq: 8, folded: vec![], changed_frames: 3 };
    snapshot(&alone, json!({"type": "done", "seq": 8, "folded": [], "changed_frames": 3}));
}

#[test]
fn error_snapshot() {
    let err = ServerMessage::Error {
        seq: Some(2),
        error: ErrorDetail {
            code: ErrorCode::Invalid,
            message: "unknown control".into(),
            field: Some("ops[0].control".into()),
        },
    };
    snapshot(
        &err,
        json!({"type": "error", "seq": 2, "error": {"code": "invalid",
        "message": "unknown control", "field": "ops[0].control"}}),
    );
    let body = ErrorBody {
        error: ErrorDetail {
            code: ErrorCode::NotReady,
            message: "loading".into(),
            field: None,
        },
    };
    snapshot(
        &body,
        json!({"error": {"code": "not_ready", "message": "loading", "field": null}}),
    );
}

#[test]
fn defaults_fill_optional_fields() {
    let open: ClientMessage = serde_json::from_value(json!({"type": "open",
        "animation": {"fps": 30, "names": [], "frames": []}}))
    .expect("open");
    let ClientMessage::Open { options, .. } = open else {
        panic!("not open: {open:?}")
    };
    assert_eq!(options, SessionOptions::default());
    let query: CleanQuery = serde_json::from_value(json!({})).expect("query");
    assert_eq!(query.strength, 1.0);
}

#[test]
fn unknown_fields_are_refused() {
    let typo = json!({"op": "offset", "control": "x", "start": 0, "end": 1, "amout": 1.0});
    assert!(serde_json::from_value::<EditOp>(typo).is_err());
}

#[test]
fn binary_frames_round_trip() {
    let frames = BinaryFrames {
        seq: 9,
        start: 4,
        end: 6,
        channels: 2,
        weights: vec![0.0, 1.0, 0.5, -2.0],
    };
    let bytes = frames.encode();
    assert_eq!(bytes.len(), BinaryFrames::HEADER + 16);
    assert_eq!(&bytes[..8], &9u64.to_le_bytes());
    assert_eq!(BinaryFrames::decode(&bytes), Some(frames));
    assert_eq!(BinaryFrames::decode(&bytes[..bytes.len() - 1]), None);
}

/// Compares a committed schema file with the generated one; `UPDATE_SCHEMAS=1` rewrites it.
fn check_committed(file: &str, committed: &str, generated: Value) {
    let text = serde_json::to_string_pretty(&generated).expect("render") + "\n";
    if std::env::var_os("UPDATE_SCHEMAS").is_some() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(file);
        std::fs::write(path, &text).expect("write schema");
        return;
    }
    assert!(
        committed == text,
        "{file} is out of date: run UPDATE_SCHEMAS=1 cargo test -p facedit-proto"
    );
}

#[test]
fn openapi_is_in_sync() {
    check_committed("openapi.json", schema::OPENAPI_JSON, schema::openapi());
}

#[test]
fn ws_schema_is_in_sync() {
    check_committed(
        "ws.schema.json",
        schema::WS_SCHEMA_JSON,
        schema::ws_schema(),
    );
}

#[test]
fn openapi_lists_every_route() {
    let doc = schema::openapi();
    for route in [
        "/v1/controls",
        "/v1/edit",
        "/v1/clean",
        "/v1/synthesize",
        "/v1/model",
        "/v1/version",
        "/v1/session",
        "/v1/rig",
        "/v1/rig/geometry",
        "/healthz",
        "/readyz",
        "/metrics",
    ] {
        assert!(doc["paths"].get(route).is_some(), "{route} missing");
    }
}

#[test]
fn binary_frames_header_whose_length_overflows_is_refused() {
    // end - start = 2^31 rows of 2^31 channels: 4 * rows * channels wraps to 0 on 64 bits.
    let mut bytes = vec![0u8; BinaryFrames::HEADER];
    bytes[12..16].copy_from_slice(&(1u32 << 31).to_le_bytes());
    bytes[16..20].copy_from_slice(&(1u32 << 31).to_le_bytes());
    assert_eq!(BinaryFrames::decode(&bytes), None);
}

#[test]
fn rig_info_snapshot() {
    let info = RigInfo {
        vertices: 3,
        triangles: 1,
        shapes: vec!["jawOpen".into()],
        units: "m".into(),
        axes: "+x left".into(),
        bounds_min: [-1.0, 0.0, 0.5],
        bounds_max: [1.0, 2.0, 0.5],
        geometry: "/v1/rig/geometry".into(),
        geometry_bytes: 88,
    };
    snapshot(
        &info,
        json!({"vertices": 3, "triangles": 1, "shapes": ["jawOpen"], "units": "m",
        "axes": "+x left", "bounds_min": [-1.0, 0.0, 0.5], "bounds_max": [1.0, 2.0, 0.5],
        "geometry": "/v1/rig/geometry", "geometry_bytes": 88}),
    );
}

fn small_rig() -> RigGeometry {
    RigGeometry {
        neutral: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        triangles: vec![0, 1, 2],
        shapes: vec![
            SparseDelta {
                indices: vec![2],
                deltas: vec![0.0, -0.5, 0.25],
            },
            SparseDelta::default(),
        ],
    }
}

#[test]
fn rig_geometry_layout_and_round_trip() {
    let rig = small_rig();
    let bytes = rig.encode();
    // header 20, neutral 36, triangles 12, shape 0: 4 + 4 + 12, shape 1: 4.
    assert_eq!(bytes.len(), 92);
    assert_eq!(bytes.len(), rig.encoded_len());
    assert_eq!(&bytes[..4], b"FRIG");
    assert_eq!(&bytes[4..8], &1u32.to_le_bytes());
    assert_eq!(&bytes[8..20], &[3, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0]);
    assert_eq!(&bytes[20..24], &0f32.to_le_bytes());
    assert_eq!(&bytes[56..60], &0u32.to_le_bytes()); // first triangle index
    assert_eq!(&bytes[68..72], &1u32.to_le_bytes()); // shape 0 moves one vertex
    assert_eq!(&bytes[72..76], &2u32.to_le_bytes()); // ... vertex 2
    assert_eq!(&bytes[80..84], &(-0.5f32).to_le_bytes());
    assert_eq!(RigGeometry::decode(&bytes), Some(rig));
}

#[test]
fn rig_geometry_decode_refuses_bad_bodies() {
    let bytes = small_rig().encode();
    assert_eq!(RigGeometry::decode(&bytes[..bytes.len() - 1]), None);
    let mut longer = bytes.clone();
    longer.extend_from_slice(&[0; 4]);
    assert_eq!(RigGeometry::decode(&longer), None);
    let mut magic = bytes.clone();
    magic[0] = b'X';
    assert_eq!(RigGeometry::decode(&magic), None);
    let mut index = bytes.clone();
    index[56..60].copy_from_slice(&3u32.to_le_bytes()); // vertex 3 of 3
    assert_eq!(RigGeometry::decode(&index), None);
    let mut huge = bytes;
    huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
    assert_eq!(RigGeometry::decode(&huge), None);
}

#[test]
fn a_bad_edit_op_names_its_field() {
    use crate::edit::op_error_field;
    let field = |v: serde_json::Value| op_error_field(&v);
    let set = |k: &str, v: serde_json::Value| {
        let mut op = json!({"op": "set", "control": "lips_inner_vertical", "start": 0, "end": 9, "value": 0.5});
        op[k] = v;
        op
    };
    assert_eq!(field(set("value", json!("wide"))), Some("value".into()));
    assert_eq!(field(set("start", json!(-1))), Some("start".into()));
    assert_eq!(field(set("end", json!(2.5))), Some("end".into()));
    assert_eq!(field(set("ramp", json!(true))), Some("ramp".into()));
    assert_eq!(field(set("bogus", json!(1))), Some("bogus".into()));
    let per_frame = |values: serde_json::Value| json!({"op": "set", "control": "lips_inner_vertical", "start": 0, "end": 3, "values": values});
    assert_eq!(field(per_frame(json!([0.1, null, 0.3]))), Some("values[1]".into()), "the element");
    assert_eq!(field(per_frame(json!([0.1, 0.2, "x", null]))), Some("values[2]".into()), "the first one");
    assert_eq!(field(per_frame(json!("flat"))), Some("values".into()), "not an array: the field");
    assert_eq!(field(json!({"op": "offset", "control": "x", "start": 0, "end": 9})), Some("amount".into()));
    assert_eq!(field(json!({"op": "teleport", "start": 0})), Some("op".into()));
    assert_eq!(field(json!({"start": 0, "end": 9})), Some("op".into()));
    assert_eq!(field(set("value", json!(0.2))), None, "a valid op has no bad field");
    assert_eq!(field(json!(3)), None, "not an object: the caller's path already names it");
}
