//! Conversions between the wire types of `facedit-proto` (the JSON files the CLI reads and writes,
//! and the edit script) and the pipeline's types, for the in-process backend. The same mapping
//! the service applies at its HTTP edge, so a script means the same thing in both modes.

use facedit_proto as proto;
use facedit_service::bundle::Bundle;
use facedit_service::pipeline::anim::frames_from_rows;
use facedit_service::pipeline::{
    Animation, ControlCurves, ControlRig, Edit, EditOp, EditRequest, FrameRange, Lock, Mode, Preset, SetValue,
};
use ndarray::Array2;

use crate::backend::JobError;

/// Reads a JSON animation (`{"fps", "names", "frames", "timecodes"?}`).
pub fn read_animation(input: &[u8]) -> Result<Animation, JobError> {
    let wire: proto::Animation = serde_json::from_slice(input).map_err(json_error)?;
    // Ragged rows fail here (naming the row); validate() then checks fps, NaN/Inf and timecodes.
    let frames = frames_from_rows(&wire.frames, wire.names.len()).map_err(invalid)?;
    let anim = Animation { fps: wire.fps, names: wire.names, frames, timecodes: wire.timecodes };
    anim.validate().map_err(invalid)?;
    Ok(anim)
}

/// Reads JSON control curves (`{"fps", "names": [control ids], "frames"}`).
pub fn read_curves(input: &[u8]) -> Result<ControlCurves, JobError> {
    let wire: proto::ControlCurves = serde_json::from_slice(input).map_err(json_error)?;
    let frames = frames_from_rows(&wire.frames, wire.names.len()).map_err(invalid)?;
    let curves = ControlCurves { fps: wire.fps, names: wire.names, frames };
    curves.validate().map_err(invalid)?;
    Ok(curves)
}

/// Encodes an animation as the service's JSON body.
pub fn write_animation(anim: &Animation) -> Result<Vec<u8>, JobError> {
    let wire = proto::Animation {
        fps: anim.fps,
        names: anim.names.clone(),
        frames: rows(&anim.frames),
        timecodes: anim.timecodes.clone(),
    };
    serde_json::to_vec(&wire).map_err(|e| JobError::Pipeline(e.to_string()))
}

/// Encodes control curves as the service's JSON body.
pub fn write_curves(curves: &ControlCurves) -> Result<Vec<u8>, JobError> {
    let wire = proto::ControlCurves { fps: curves.fps, names: curves.names.clone(), frames: rows(&curves.frames) };
    serde_json::to_vec(&wire).map_err(|e| JobError::Pipeline(e.to_string()))
}

fn rows(frames: &Array2<f32>) -> Vec<Vec<f32>> {
    frames.rows().into_iter().map(|r| r.to_vec()).collect()
}

/// The pipeline request for an edit script; presets are expanded on the bundle's rig. Errors
/// name the offending entry (`edits[2]`).
pub fn edit_request(script: &proto::EditRequest, bundle: &Bundle) -> Result<EditRequest, JobError> {
    // Presets expand on the bundle's own rig (its closure targets, its blink length), as at the
    // service's HTTP edge, so a script edits the same way in-process and with --server.
    let rig = ControlRig::from_bundle(bundle);
    let mut edits = Vec::new();
    for (i, op) in script.edits.iter().enumerate() {
        edits.extend(edit(op, &rig).map_err(|m| JobError::Input(format!("edits[{i}]: {m}")))?);
    }
    let locks = script.locks.iter().enumerate().map(|(i, l)| lock(i, l)).collect::<Result<_, _>>()?;
    let mode = match script.mode {
        proto::Mode::Preserve => Mode::Preserve,
        proto::Mode::Regenerate => Mode::Regenerate,
    };
    Ok(EditRequest { edits, locks, mode })
}

/// One wire edit as pipeline edits (a preset gives several).
fn edit(op: &proto::EditOp, rig: &ControlRig) -> Result<Vec<Edit>, String> {
    use proto::EditOp as W;
    let plain = |control: &str, start, end, op, ramp| {
        vec![Edit { control: control.to_owned(), range: FrameRange { start, end }, op, ramp }]
    };
    let preset = |p: Preset, start, end, ramp| p.expand(FrameRange { start, end }, ramp, rig);
    Ok(match op {
        W::Set { control, start, end, value, values, ramp } => {
            plain(control, *start, *end, EditOp::Set(set_value(value, values)?), *ramp)
        }
        W::Offset { control, start, end, amount, ramp } => plain(control, *start, *end, EditOp::Offset(*amount), *ramp),
        W::Scale { control, start, end, factor, ramp } => plain(control, *start, *end, EditOp::Scale(*factor), *ramp),
        W::Smooth { control, start, end, radius, ramp } => {
            plain(control, *start, *end, EditOp::Smooth { radius: *radius }, *ramp)
        }
        W::CloseMouth { start, end, ramp } => preset(Preset::CloseMouth, *start, *end, *ramp),
        W::OpenMouth { start, end, value, ramp } => preset(Preset::OpenMouth { value: *value }, *start, *end, *ramp),
        W::InsertBlink { start, end, ramp } => preset(Preset::InsertBlink, *start, *end, *ramp),
        W::Smile { start, end, amount, ramp } => preset(Preset::Smile { amount: *amount }, *start, *end, *ramp),
        W::RaiseBrows { start, end, amount, ramp } => {
            preset(Preset::RaiseBrows { amount: *amount }, *start, *end, *ramp)
        }
    })
}

/// `set` carries a constant or per-frame values; the wire form makes both optional.
fn set_value(value: &Option<f32>, values: &Option<Vec<f32>>) -> Result<SetValue, String> {
    match (value, values) {
        (Some(v), None) => Ok(SetValue::Constant(*v)),
        (None, Some(vs)) => Ok(SetValue::PerFrame(vs.clone())),
        _ => Err("set needs exactly one of `value` or `values`".into()),
    }
}

/// A lock's frame range is both bounds or none (every frame).
fn lock(i: usize, wire: &proto::Lock) -> Result<Lock, JobError> {
    let range = match (wire.start, wire.end) {
        (Some(start), Some(end)) => Some(FrameRange { start, end }),
        (None, None) => None,
        _ => return Err(JobError::Input(format!("locks[{i}]: give both `start` and `end`, or neither"))),
    };
    Ok(Lock { channels: wire.channels.clone(), range })
}

/// Reads an edit script file's content: the `POST /v1/edit` body without an animation.
pub fn parse_script(text: &str) -> Result<proto::EditRequest, String> {
    let script: proto::EditRequest = serde_json::from_str(text).map_err(|e| e.to_string())?;
    if script.animation.is_some() || script.animation_csv.is_some() {
        return Err("an edit script must not carry an animation: the takes are the animations".into());
    }
    Ok(script)
}

fn json_error(err: serde_json::Error) -> JobError {
    JobError::Input(format!("JSON line {} column {}: {err}", err.line(), err.column()))
}

fn invalid(err: facedit_service::pipeline::PipelineError) -> JobError {
    JobError::Input(err.to_string())
}
