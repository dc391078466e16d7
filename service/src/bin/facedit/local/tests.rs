//! Tests of the in-process backend and the proto conversions on the synthetic bundle.

use facedit_service::pipeline::testutil::{synthetic_bundle, synthetic_models};

use super::*;
use crate::testutil::livelink_csv;

fn local() -> Local {
    let bundle = synthetic_bundle();
    let models = synthetic_models(&bundle);
    Local::new(bundle, models).unwrap()
}

fn job(format: TakeFormat, out_format: TakeFormat) -> Job {
    Job { input: "t".into(), output: "o".into(), rel: "t".into(), format, out_format, bytes: 0 }
}

const JSON_TAKE: &str = r#"{"fps": 60.0, "names": ["jawOpen", "HeadYaw"], "frames": [[0.2, 0.1], [0.4, 0.1], [0.3, 0.2], [0.1, 0.3]]}"#;

#[test]
fn clean_keeps_csv_layout_names_and_length() {
    let csv = livelink_csv(45, 4);
    let out = local().process(&Operation::Clean { strength: 1.0 }, &job(TakeFormat::Csv, TakeFormat::Csv), csv.as_bytes(), &|| false).unwrap();
    let text = String::from_utf8(out.bytes).unwrap();
    assert_eq!(text.lines().next(), csv.lines().next(), "same header");
    assert_eq!(text.lines().count(), 46);
    assert_eq!(out.frames, Some(45));
}

#[test]
fn edit_without_operations_returns_the_json_input() {
    let script = crate::convert::parse_script("{}").unwrap();
    let out = local()
        .process(&Operation::Edit(Box::new(script)), &job(TakeFormat::Json, TakeFormat::Json), JSON_TAKE.as_bytes(), &|| false)
        .unwrap();
    let back: facedit_proto::Animation = serde_json::from_slice(&out.bytes).unwrap();
    let original: facedit_proto::Animation = serde_json::from_str(JSON_TAKE).unwrap();
    assert_eq!(back, original, "preserve mode with no edits is the identity");
}

#[test]
fn controls_then_synthesize_round_trip_shapes() {
    let backend = local();
    let curves = backend.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), JSON_TAKE.as_bytes(), &|| false).unwrap();
    let wire: facedit_proto::ControlCurves = serde_json::from_slice(&curves.bytes).unwrap();
    assert_eq!((wire.names.len(), wire.frames.len()), (12, 4));
    let anim = backend.process(&Operation::Synthesize, &job(TakeFormat::Json, TakeFormat::Csv), &curves.bytes, &|| false).unwrap();
    assert!(String::from_utf8(anim.bytes).unwrap().starts_with("Timecode,BlendShapeCount,"));
}

#[test]
fn bad_inputs_are_input_errors_naming_the_place() {
    let backend = local();
    let ragged = r#"{"fps": 30.0, "names": ["jawOpen"], "frames": [[0.1], [0.1, 0.2]]}"#;
    let err = backend.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), ragged.as_bytes(), &|| false).unwrap_err();
    assert!(matches!(err, JobError::Input(_)), "{err}");
    let err = backend.process(&Operation::Controls, &job(TakeFormat::Json, TakeFormat::Json), b"{\"fps\": 1", &|| false).unwrap_err();
    assert!(err.to_string().contains("line 1"), "{err}");
    let bad_csv = b"Timecode,BlendShapeCount,JawOpen\n00:00:00:00.000,1,nan?\n";
    assert!(backend.process(&Operation::Controls, &job(TakeFormat::Csv, TakeFormat::Json), bad_csv, &|| false).is_err());
}

#[test]
fn scripts_are_checked() {
    let backend = local();
    // The mouth and a lid: a blink needs the lids' channels to change anything.
    let take = r#"{"fps": 60.0, "names": ["jawOpen", "eyeBlinkLeft"], "frames": [[0.2, 0.1], [0.4, 0.1], [0.3, 0.2], [0.1, 0.3]]}"#;
    let anim: Animation = convert::read_animation(take.as_bytes()).unwrap();
    let check = |script: &str| super::edit_request(&convert::parse_script(script).unwrap(), &backend.engine, &anim);
    assert!(convert::parse_script(&format!(r#"{{"animation": {JSON_TAKE}}}"#)).is_err(), "no animation in a script");
    let both = r#"{"edits": [{"op": "set", "control": "jaw", "start": 0, "end": 2, "value": 1.0, "values": [1.0, 2.0]}]}"#;
    let err = check(both).unwrap_err();
    assert!(err.to_string().contains("edits[0]"), "{err}");
    let half_lock = r#"{"locks": [{"channels": [], "start": 3}]}"#;
    let err = check(half_lock).unwrap_err();
    assert!(err.to_string().contains("locks[0]"), "{err}");
    // The same checks as the service's edge: a preset's values, with the wire's field names.
    let shut = r#"{"edits": [{"op": "open_mouth", "start": 0, "end": 2, "value": -1}]}"#;
    assert!(check(shut).unwrap_err().to_string().contains("edits[0].value"));
    let blink = r#"{"edits": [{"op": "insert_blink", "start": 1, "end": 2}], "mode": "regenerate"}"#;
    let req = check(blink).unwrap();
    assert_eq!((req.edits.len(), req.mode), (2, facedit_service::pipeline::Mode::Regenerate), "both eyelids");
}

#[test]
fn files_are_read_as_the_service_reads_bodies() {
    // `[[]]` read as a lock with every field defaulted locked everything in-process, while the
    // service refused it; a take written as an array of its fields likewise.
    let err = convert::parse_script(r#"{"edits": [], "locks": [[]]}"#).unwrap_err();
    assert!(err.starts_with("locks[0]: ") && err.contains("array"), "{err}");
    let err = convert::read_animation(br#"[30, ["jawOpen"], [[0.1]]]"#).unwrap_err();
    assert!(err.to_string().contains("array"), "{err}");
    let err = convert::parse_script(r#"{"edits": [{"op": "offset", "control": "jaw", "start": 0, "end": 2}]}"#).unwrap_err();
    assert!(err.starts_with("edits[0].amount: "), "{err}");
}
