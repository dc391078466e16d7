use facedit_proto as wire;

use super::*;
use crate::pipeline::engine::tests::{synthetic_engine, wave_animation};

fn convert(ops: Vec<wire::EditOp>, locks: Vec<wire::Lock>) -> Result<EditRequest, PipelineError> {
    let e = synthetic_engine();
    let a = wave_animation(40, 60.0);
    edit_request(&ops, &locks, Mode::Preserve, &EditTarget::of(&e, &a, 16).unwrap(), "edits")
}

fn field(r: Result<EditRequest, PipelineError>) -> String {
    match r {
        Err(PipelineError::Invalid { field, .. }) => field,
        other => panic!("expected Invalid, got {other:?}"),
    }
}

fn set(value: f32) -> wire::EditOp {
    wire::EditOp::Set { control: "lips_inner_vertical".into(), start: 1, end: 3, value: Some(value), values: None, ramp: 0 }
}

#[test]
fn errors_name_the_wire_op_and_field_even_after_a_preset() {
    let blink = wire::EditOp::InsertBlink { start: 1, end: 2, ramp: 0 };
    assert_eq!(field(convert(vec![blink, set(500.0)], vec![])), "edits[1].value");
    let smile = wire::EditOp::Smile { start: 1, end: 2, amount: 1000.0, ramp: 0 };
    assert_eq!(field(convert(vec![smile], vec![])), "edits[0].amount");
    let scale = wire::EditOp::Scale { control: "lips_inner_vertical".into(), start: 1, end: 2, factor: 1e4, ramp: 0 };
    assert_eq!(field(convert(vec![scale], vec![])), "edits[0].factor");
    let shut = wire::EditOp::OpenMouth { start: 1, end: 2, value: -1.0, ramp: 0 };
    assert_eq!(field(convert(vec![shut], vec![])), "edits[0].value");
    let wide = wire::EditOp::Smooth { control: "eyelid_left".into(), start: 1, end: 2, radius: 41, ramp: 0 };
    assert_eq!(field(convert(vec![wide], vec![])), "edits[0].radius");
    let long_ramp = wire::EditOp::CloseMouth { start: 1, end: 2, ramp: 41 };
    assert_eq!(field(convert(vec![long_ramp], vec![])), "edits[0].ramp");
    let per_frame = wire::EditOp::Set { control: "eyelid_left".into(), start: 1, end: 3, value: None, values: Some(vec![0.1, f32::NAN]), ramp: 0 };
    assert_eq!(field(convert(vec![per_frame], vec![])), "edits[0].values[1]");
    let half = wire::Lock { channels: vec![], start: Some(2), end: None };
    assert_eq!(field(convert(vec![], vec![half])), "locks[0].end");
    assert_eq!(field(convert(vec![set(0.1); 17], vec![])), "edits");
}

#[test]
fn locks_may_name_regions_and_either_case_and_are_resolved_by_the_pipeline() {
    let e = synthetic_engine();
    let a = wave_animation(40, 60.0);
    let locks = ["lower_face", "jawOpen", "JawOpen"]
        .map(|c| wire::Lock { channels: vec![c.into()], start: None, end: None })
        .to_vec();
    let req = convert(vec![set(0.1)], locks).unwrap();
    let out = e.edit(&a, &req).unwrap();
    assert_eq!(out.frames, a.frames, "everything the edit could change is locked");
    let unknown = vec![wire::Lock { channels: vec!["nose".into()], start: None, end: None }];
    let req = convert(vec![], unknown).unwrap();
    assert!(matches!(e.edit(&a, &req), Err(PipelineError::Invalid { field, .. }) if field == "locks[0].channels[0]"));
}

#[test]
fn presets_expand_at_the_animations_rate() {
    let e = synthetic_engine();
    let blink = || vec![wire::EditOp::InsertBlink { start: 10, end: 12, ramp: 0 }];
    let ramp_at = |fps: f64| {
        let a = wave_animation(40, fps);
        edit_request(&blink(), &[], Mode::Preserve, &EditTarget::of(&e, &a, 16).unwrap(), "edits").unwrap().edits[0].ramp
    };
    assert_eq!(ramp_at(120.0), e.rig().half_blink_frames(120.0));
    assert!(ramp_at(120.0) > ramp_at(30.0));
}

#[test]
fn an_edit_of_a_region_the_animation_does_not_carry_is_refused() {
    // The lids and brows only: a mouth edit (a curve op or a preset) could change nothing.
    let e = synthetic_engine();
    let full = wave_animation(40, 60.0);
    let keep: Vec<usize> = (0..full.names.len()).filter(|&c| full.names[c].starts_with("Eye") || full.names[c].starts_with("Brow")).collect();
    let a = Animation { names: keep.iter().map(|&c| full.names[c].clone()).collect(), frames: full.frames.select(ndarray::Axis(1), &keep), ..full };
    let convert = |ops: Vec<wire::EditOp>| edit_request(&ops, &[], Mode::Preserve, &EditTarget::of(&e, &a, 16).unwrap(), "edits");
    let close = wire::EditOp::CloseMouth { start: 1, end: 3, ramp: 0 };
    for ops in [vec![set(0.1)], vec![wire::EditOp::InsertBlink { start: 1, end: 2, ramp: 0 }, close]] {
        let i = ops.len() - 1;
        let Err(PipelineError::Invalid { field, message }) = convert(ops) else { panic!("accepted") };
        assert_eq!(field, format!("edits[{i}].op"));
        assert!(message.contains("none of the lower_face channels"), "{message}");
    }
    assert!(convert(vec![wire::EditOp::InsertBlink { start: 1, end: 2, ramp: 0 }]).is_ok(), "the lids are there");
    // Names none of which is a channel: refused on the names.
    let odd = Animation { names: vec!["jaw_open".into(), "x".into()], frames: ndarray::Array2::zeros((40, 2)), ..wave_animation(40, 60.0) };
    assert!(matches!(EditTarget::of(&e, &odd, 16), Err(PipelineError::Invalid { field, .. }) if field == "names"));
}
