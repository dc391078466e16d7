//! Conversions between the wire types (`facedit_proto`) and the pipeline's types, done here at
//! the HTTP edge only. Every check that can name a request field is done here, so that a client
//! error points at `edits[2].end` or `frames[10][3]` as the client spelled it.

use facedit_proto as wire;
use ndarray::Array2;

use super::error::AppError;
use crate::bundle::Bundle;
use crate::pipeline::anim::{Animation, ControlCurves};
use crate::pipeline::controls::ControlRig;
use crate::pipeline::edit::{Edit, EditOp, EditRequest, FrameRange, Lock, Mode, Preset, SetValue};

/// Presets accepted as edit `op`s, as listed by `GET /v1/model`.
pub const PRESETS: [&str; 5] = [
    "close_mouth",
    "open_mouth",
    "insert_blink",
    "smile",
    "raise_brows",
];

/// A wire animation → a pipeline animation, checking shape, values and the frame limit.
pub fn animation_in(wire: wire::Animation, max_frames: usize) -> Result<Animation, AppError> {
    check_fps(wire.fps)?;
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
    };
    anim.validate()?;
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
    check_fps(wire.fps)?;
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
    }
}

fn check_fps(fps: f64) -> Result<(), AppError> {
    if fps.is_finite() && fps > 0.0 {
        Ok(())
    } else {
        Err(AppError::invalid(
            "fps",
            "fps must be a finite number above 0",
        ))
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

/// The wire mode → the pipeline mode.
pub fn mode(mode: wire::Mode) -> Mode {
    match mode {
        wire::Mode::Preserve => Mode::Preserve,
        wire::Mode::Regenerate => Mode::Regenerate,
    }
}

/// What edits are checked against: the rig's control ids and the animation's shape.
pub struct EditTarget<'a> {
    pub rig: &'a ControlRig,
    /// Frames of the animation being edited.
    pub frames: usize,
    /// Its column names (what locks may name).
    pub names: &'a [String],
    /// Most edits (and most locks) in one request.
    pub max_edits: usize,
}

/// Wire edits and locks → a pipeline edit request; `ops_field` is `edits` (REST) or `ops` (session).
pub fn edit_request(
    ops: &[wire::EditOp],
    locks: &[wire::Lock],
    mode: Mode,
    target: &EditTarget<'_>,
    ops_field: &str,
) -> Result<EditRequest, AppError> {
    for (field, n) in [(ops_field, ops.len()), ("locks", locks.len())] {
        if n > target.max_edits {
            let message = format!(
                "{n} is more than the limit of {} per request",
                target.max_edits
            );
            return Err(AppError::invalid(field, message));
        }
    }
    let mut edits = Vec::with_capacity(ops.len());
    for (i, op) in ops.iter().enumerate() {
        edits.extend(edit_op(op, target).map_err(|e| e.within(&format!("{ops_field}[{i}]")))?);
    }
    let locks = locks
        .iter()
        .enumerate()
        .map(|(i, l)| lock(l, target).map_err(|e| e.within(&format!("locks[{i}]"))))
        .collect::<Result<_, _>>()?;
    Ok(EditRequest { edits, locks, mode })
}

/// One wire op → one edit, or the edits a preset expands to. Field paths are relative to the op.
fn edit_op(op: &wire::EditOp, t: &EditTarget<'_>) -> Result<Vec<Edit>, AppError> {
    let (start, end, ramp) = span(op);
    let range = t.range(start, end, ramp)?;
    match asked(op, t.frames, end - start)? {
        Asked::Curve(control, op) => Ok(vec![Edit {
            control: t.control(control)?,
            range,
            op,
            ramp,
        }]),
        Asked::Preset(preset) => Ok(preset.expand(range, ramp, t.rig)),
    }
}

/// What a wire op asks for, its values checked: an operation on one curve, or a preset.
enum Asked<'a> {
    Curve(&'a str, EditOp),
    Preset(Preset),
}

/// The range and ramp every op has.
fn span(op: &wire::EditOp) -> (usize, usize, usize) {
    use wire::EditOp as W;
    match *op {
        W::Set {
            start, end, ramp, ..
        }
        | W::Offset {
            start, end, ramp, ..
        }
        | W::Scale {
            start, end, ramp, ..
        }
        | W::Smooth {
            start, end, ramp, ..
        }
        | W::CloseMouth { start, end, ramp }
        | W::OpenMouth {
            start, end, ramp, ..
        }
        | W::InsertBlink { start, end, ramp }
        | W::Smile {
            start, end, ramp, ..
        }
        | W::RaiseBrows {
            start, end, ramp, ..
        } => (start, end, ramp),
    }
}

/// Checks an op's own values (`len` = frames in its range) and maps it to the pipeline's terms.
fn asked(op: &wire::EditOp, frames: usize, len: usize) -> Result<Asked<'_>, AppError> {
    use wire::EditOp as W;
    Ok(match op {
        W::Set {
            control,
            value,
            values,
            ..
        } => Asked::Curve(
            control,
            EditOp::Set(set_value(*value, values.as_deref(), len)?),
        ),
        W::Offset {
            control, amount, ..
        } => Asked::Curve(control, EditOp::Offset(finite(*amount, "amount")?)),
        W::Scale {
            control, factor, ..
        } => Asked::Curve(control, EditOp::Scale(finite(*factor, "factor")?)),
        W::Smooth {
            control, radius, ..
        } if (1..=frames).contains(radius) => {
            Asked::Curve(control, EditOp::Smooth { radius: *radius })
        }
        W::Smooth { .. } => {
            return Err(AppError::invalid(
                "radius",
                format!("radius must be 1 to {frames} frames"),
            ))
        }
        W::CloseMouth { .. } => Asked::Preset(Preset::CloseMouth),
        W::OpenMouth { value, .. } => Asked::Preset(Preset::OpenMouth {
            value: non_negative(*value, "value")?,
        }),
        W::InsertBlink { .. } => Asked::Preset(Preset::InsertBlink),
        W::Smile { amount, .. } => Asked::Preset(Preset::Smile {
            amount: finite(*amount, "amount")?,
        }),
        W::RaiseBrows { amount, .. } => Asked::Preset(Preset::RaiseBrows {
            amount: finite(*amount, "amount")?,
        }),
    })
}

/// `value` xor `values` (one per frame of the range, finite).
fn set_value(value: Option<f32>, values: Option<&[f32]>, len: usize) -> Result<SetValue, AppError> {
    match (value, values) {
        (Some(v), None) => Ok(SetValue::Constant(finite(v, "value")?)),
        (None, Some(vs)) if vs.len() != len => Err(AppError::invalid(
            "values",
            format!("{} values for a range of {len} frames", vs.len()),
        )),
        (None, Some(vs)) => match vs.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(AppError::invalid(
                format!("values[{i}]"),
                "not a finite number",
            )),
            None => Ok(SetValue::PerFrame(vs.to_vec())),
        },
        _ => Err(AppError::invalid(
            "value",
            "give exactly one of value or values",
        )),
    }
}

fn finite(v: f32, field: &str) -> Result<f32, AppError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(AppError::invalid(field, "not a finite number"))
    }
}

fn non_negative(v: f32, field: &str) -> Result<f32, AppError> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(AppError::invalid(field, "must be a finite number ≥ 0"))
    }
}

/// One wire lock → a pipeline lock; channels must be columns of the animation.
fn lock(l: &wire::Lock, t: &EditTarget<'_>) -> Result<Lock, AppError> {
    if let Some(j) = l.channels.iter().position(|c| !t.names.contains(c)) {
        return Err(AppError::invalid(
            format!("channels[{j}]"),
            format!("{:?} is not a column of the animation", l.channels[j]),
        ));
    }
    let range = match (l.start, l.end) {
        (None, None) => None,
        (Some(start), Some(end)) => Some(t.range(start, end, 0)?),
        (Some(_), None) => {
            return Err(AppError::invalid(
                "end",
                "give both start and end, or neither",
            ))
        }
        (None, Some(_)) => {
            return Err(AppError::invalid(
                "start",
                "give both start and end, or neither",
            ))
        }
    };
    Ok(Lock {
        channels: l.channels.clone(),
        range,
    })
}

impl<'a> EditTarget<'a> {
    /// Edits of `anim`, with the controls of `rig`, at most `max_edits` of them.
    pub fn of(rig: &'a ControlRig, anim: &'a Animation, max_edits: usize) -> Self {
        EditTarget {
            rig,
            frames: anim.len(),
            names: &anim.names,
            max_edits,
        }
    }

    /// Checks `start..end` (end exclusive) against the animation and the ramp against its length.
    fn range(&self, start: usize, end: usize, ramp: usize) -> Result<FrameRange, AppError> {
        if end > self.frames {
            return Err(AppError::invalid(
                "end",
                format!("frame {end} is past the end ({} frames)", self.frames),
            ));
        }
        if start >= end {
            return Err(AppError::invalid(
                "start",
                format!("start {start} must be before end {end}"),
            ));
        }
        if ramp > self.frames {
            return Err(AppError::invalid(
                "ramp",
                format!("ramp must be at most {} frames", self.frames),
            ));
        }
        Ok(FrameRange { start, end })
    }

    /// Checks a control id against the rig.
    fn control(&self, id: &str) -> Result<String, AppError> {
        match self.rig.index(id) {
            Some(_) => Ok(id.to_owned()),
            None => Err(AppError::invalid(
                "control",
                format!("unknown control id {id:?}; see GET /v1/model"),
            )),
        }
    }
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
    }
}
