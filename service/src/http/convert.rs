//! Conversions between the wire types (`facedit_proto`) and the pipeline's types at the HTTP
//! edge (edit scripts: `crate::script`, shared with the CLI). Every check that can name a
//! request field is done here, so that a client error points at `frames[10][3]` as the client
//! spelled it.

use facedit_proto as wire;
use ndarray::Array2;

use super::error::AppError;
use crate::bundle::Bundle;
use crate::pipeline::anim::{validate_fps, Animation, ControlCurves};
use crate::pipeline::controls::ControlRig;
use crate::pipeline::names::ChannelMap;
use crate::script::PRESETS;

/// A wire animation → a pipeline animation, checking shape, values and the frame limit.
pub fn animation_in(wire: wire::Animation, max_frames: usize) -> Result<Animation, AppError> {
    // The pipeline's own rule, before the frames are converted.
    validate_fps(wire.fps)?;
    check_len(wire.frames.len(), max_frames)?;
    if let Some(tc) = &wire.timecodes {
        if tc.len() != wire.frames.len() {
            return Err(AppError::invalid(
                "timecodes",
                format!("{} timecodes for {} frames", tc.len(), wire.frames.len()),
            ));
        }
    }
    let frames = matrix(&wire.frames, wire.names.len(), "frames")?;
    let anim = Animation {
        fps: wire.fps,
        names: wire.names,
        frames,
        timecodes: wire.timecodes,
        lost: vec![],
        source: None,
    };
    anim.validate()?;
    // Blank and duplicate names are the pipeline's refusals too, but there only after a full
    // inference pass: refused here, before a slot is taken or any frame counted.
    ChannelMap::new(&[], &anim.names)?;
    Ok(anim)
}

/// A pipeline animation → its wire form.
pub fn animation_out(anim: &Animation) -> wire::Animation {
    wire::Animation {
        fps: anim.fps,
        names: anim.names.clone(),
        frames: rows(&anim.frames),
        timecodes: anim.timecodes.clone(),
    }
}

/// Wire control curves → pipeline control curves, checking ids, shape, values and the limit.
pub fn curves_in(
    wire: wire::ControlCurves,
    rig: &ControlRig,
    max_frames: usize,
) -> Result<ControlCurves, AppError> {
    // The pipeline's own rule, before the frames are converted.
    validate_fps(wire.fps)?;
    check_len(wire.frames.len(), max_frames)?;
    for (k, id) in wire.names.iter().enumerate() {
        if rig.index(id).is_none() {
            return Err(AppError::invalid(
                format!("names[{k}]"),
                format!("unknown control id {id:?}"),
            ));
        }
    }
    let frames = matrix(&wire.frames, wire.names.len(), "frames")?;
    let curves = ControlCurves {
        fps: wire.fps,
        names: wire.names,
        frames,
        timecodes: wire.timecodes,
    };
    curves.validate()?;
    Ok(curves)
}

/// Pipeline control curves → their wire form.
pub fn curves_out(curves: &ControlCurves) -> wire::ControlCurves {
    wire::ControlCurves {
        fps: curves.fps,
        names: curves.names.clone(),
        frames: rows(&curves.frames),
        timecodes: curves.timecodes.clone(),
    }
}

fn check_len(frames: usize, limit: usize) -> Result<(), AppError> {
    if frames > limit {
        return Err(AppError::TooManyFrames {
            field: "frames".into(),
            frames,
            limit,
        });
    }
    if frames == 0 {
        return Err(AppError::invalid("frames", "at least one frame is needed"));
    }
    Ok(())
}

/// Rows of `cols` finite values → a `(T, cols)` matrix; names the first bad row or value.
fn matrix(rows: &[Vec<f32>], cols: usize, field: &str) -> Result<Array2<f32>, AppError> {
    let mut flat = Vec::with_capacity(rows.len() * cols);
    for (t, row) in rows.iter().enumerate() {
        if row.len() != cols {
            let message = format!(
                "{} values in this frame, expected {cols} (one per name)",
                row.len()
            );
            return Err(AppError::invalid(format!("{field}[{t}]"), message));
        }
        if let Some(c) = row.iter().position(|v| !v.is_finite()) {
            return Err(AppError::invalid(
                format!("{field}[{t}][{c}]"),
                "not a finite number",
            ));
        }
        flat.extend_from_slice(row);
    }
    Array2::from_shape_vec((rows.len(), cols), flat).map_err(AppError::internal)
}

/// A `(T, C)` matrix → rows.
pub fn rows(frames: &Array2<f32>) -> Vec<Vec<f32>> {
    frames.rows().into_iter().map(|r| r.to_vec()).collect()
}

/// The loaded bundle → the body of `GET /v1/model`.
pub fn model_info(bundle: &Bundle) -> wire::ModelInfo {
    let controls = bundle.controls.iter().map(control_info).collect();
    let regions = bundle
        .regions
        .iter()
        .map(|r| wire::RegionInfo {
            name: r.name.clone(),
            inputs: r.inputs.clone(),
            outputs: r.outputs.clone(),
            receptive_field: bundle.receptive_field_of(r),
        })
        .collect();
    wire::ModelInfo {
        name: bundle.name.clone(),
        fps: bundle.fps,
        window: bundle.window,
        padding_multiple: bundle.padding_multiple,
        receptive_field: bundle.receptive_field,
        channels: bundle.channels.clone(),
        pass_through: bundle.pass_through.clone(),
        controls,
        regions,
        presets: PRESETS.iter().map(|p| p.to_string()).collect(),
        closure: closure(bundle),
        blink: wire::BlinkInfo {
            duration_frames: bundle.blink.duration_frames,
        },
        geometry: geometry(bundle),
    }
}

fn control_info(c: &crate::bundle::ControlSpec) -> wire::ControlInfo {
    wire::ControlInfo {
        id: c.id.clone(),
        unit: c.unit.clone(),
        region: c.region.clone(),
        pairs: c.pairs.clone(),
        neutral: c.neutral,
        typical_range: c.typical_range,
        description: c.description.clone(),
    }
}

fn closure(bundle: &Bundle) -> wire::ClosureInfo {
    let c = &bundle.closure;
    wire::ClosureInfo {
        mouth_threshold_cm: c.mouth_threshold_cm,
        eyelid_threshold_cm: c.eyelid_threshold_cm,
        mouth_closed_cm: c.mouth_closed_cm,
        eyelid_closed_cm: c.eyelid_closed_cm,
    }
}

fn geometry(bundle: &Bundle) -> wire::GeometryInfo {
    let g = &bundle.geometry;
    wire::GeometryInfo {
        units: g.units.clone(),
        channels: g.channels.clone(),
        landmarks: g
            .landmarks
            .iter()
            .map(|l| wire::LandmarkInfo {
                landmark: l.landmark,
                neutral: l.neutral,
                deltas: l.deltas.clone(),
            })
            .collect(),
    }
}

/// The loaded bundle → its identity in `GET /v1/version`.
pub fn bundle_version(bundle: &Bundle) -> wire::BundleVersion {
    wire::BundleVersion {
        name: bundle.name.clone(),
        format_version: bundle.format_version,
        created: bundle.created.clone(),
        sha256: bundle.digest.clone(),
    }
}
