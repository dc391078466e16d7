//! Conversions between the wire types of `facedit-proto` (the JSON files the CLI reads and
//! writes, and the edit script) and the pipeline's types, for the in-process backend. Edit
//! scripts convert through `facedit_service::script`, as at the service's HTTP edge, so a script
//! means the same thing in both modes.

use facedit_proto as proto;
use facedit_service::http::error::AppError;
use facedit_service::http::extract::parse_json_document;
use facedit_service::pipeline::anim::frames_from_rows;
use facedit_service::pipeline::{Animation, ControlCurves};
use ndarray::Array2;

use crate::backend::JobError;

/// Reads a JSON animation (`{"fps", "names", "frames", "timecodes"?}`).
pub fn read_animation(input: &[u8]) -> Result<Animation, JobError> {
    let wire: proto::Animation = read_json(input, "the take").map_err(JobError::Input)?;
    // Ragged rows fail here (naming the row); validate() then checks fps, NaN/Inf and timecodes.
    let frames = frames_from_rows(&wire.frames, wire.names.len()).map_err(invalid)?;
    let anim = Animation { fps: wire.fps, names: wire.names, frames, timecodes: wire.timecodes, lost: vec![], source: None };
    anim.validate().map_err(invalid)?;
    Ok(anim)
}

/// Reads JSON control curves (`{"fps", "names": [control ids], "frames"}`).
pub fn read_curves(input: &[u8]) -> Result<ControlCurves, JobError> {
    let wire: proto::ControlCurves = read_json(input, "the curves").map_err(JobError::Input)?;
    let frames = frames_from_rows(&wire.frames, wire.names.len()).map_err(invalid)?;
    let curves = ControlCurves { fps: wire.fps, names: wire.names, frames, timecodes: wire.timecodes };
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
    let wire = proto::ControlCurves { fps: curves.fps, names: curves.names.clone(), frames: rows(&curves.frames), timecodes: curves.timecodes.clone() };
    serde_json::to_vec(&wire).map_err(|e| JobError::Pipeline(e.to_string()))
}

fn rows(frames: &Array2<f32>) -> Vec<Vec<f32>> {
    frames.rows().into_iter().map(|r| r.to_vec()).collect()
}

/// Reads an edit script file's content: the `POST /v1/edit` body without an animation.
pub fn parse_script(text: &str) -> Result<proto::EditRequest, String> {
    let script: proto::EditRequest = read_json(text.as_bytes(), "the script")?;
    if script.animation.is_some() || script.animation_csv.is_some() {
        return Err("an edit script must not carry an animation: the takes are the animations".into());
    }
    Ok(script)
}

/// One JSON document read as the service reads a body (the same field paths and messages, an
/// array refused where an object belongs), so a file means the same in-process and with
/// `--server`; the error as `field: message`.
fn read_json<T: serde::de::DeserializeOwned>(bytes: &[u8], what: &str) -> Result<T, String> {
    parse_json_document(bytes, what).map_err(|err| match err {
        AppError::BadRequest { field: Some(field), message } => format!("{field}: {message}"),
        other => other.to_string(),
    })
}

fn invalid(err: facedit_service::pipeline::PipelineError) -> JobError {
    JobError::Input(err.to_string())
}
