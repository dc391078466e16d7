//! Edit scripts: the wire's edit operations and locks (`facedit_proto`) → a pipeline
//! [`EditRequest`], checked against the animation they edit. The HTTP edge (REST and sessions)
//! and the batch CLI all convert here, so that a script means the same thing in-process and with
//! `--server`, and an error names the field as the client spelled it (`edits[1].amount`, not
//! the pipeline's name for it or the index of a preset's expansion).

use facedit_proto as wire;

use crate::pipeline::controls::ControlRig;
use crate::pipeline::edit::{Edit, EditOp, EditRequest, FrameRange, Lock, Mode, Preset, SetValue, MAX_CM, MAX_RAMP};
use crate::pipeline::{Animation, Engine, PipelineError};

/// Presets accepted as edit `op`s, as listed by `GET /v1/model`.
pub const PRESETS: [&str; 5] = ["close_mouth", "open_mouth", "insert_blink", "smile", "raise_brows"];

/// Largest accepted `scale` factor magnitude.
pub const MAX_FACTOR: f32 = 100.0;

/// What edits are checked against: the rig's control ids, the animation's length and rate, and
/// which regions it carries channels of.
pub struct EditTarget<'a> {
    pub rig: &'a ControlRig,
    /// Frames of the animation being edited.
    pub frames: usize,
    /// Its frame rate (a blink's default length is in seconds).
    pub fps: f64,
    /// Most edits (and most locks) in one request.
    pub max_edits: usize,
    engine: &'a Engine,
    /// Per control, the region it drives when the animation has none of its channels
    /// ([`Engine::unwritten_regions`]).
    unwritten: Vec<Option<usize>>,
}

impl<'a> EditTarget<'a> {
    /// Edits of `anim` on `engine`'s controls, at most `max_edits` of them. Refused on `names`
    /// when none of the animation's names is a channel of the model.
    pub fn of(engine: &'a Engine, anim: &Animation, max_edits: usize) -> Result<Self, PipelineError> {
        Ok(Self::with_unwritten(engine, anim, max_edits, engine.unwritten_regions(&anim.names)?))
    }

    /// [`Self::of`] with `anim`'s unwritten regions already known (a session works them out
    /// once, not on every edit of a drag).
    pub(crate) fn with_unwritten(engine: &'a Engine, anim: &Animation, max_edits: usize, unwritten: Vec<Option<usize>>) -> Self {
        EditTarget { rig: engine.rig(), frames: anim.len(), fps: anim.fps, max_edits, engine, unwritten }
    }

    /// Refuses `edits` (one op's) when one drives a region the animation has no channel of:
    /// it could change nothing, and an unchanged answer would read as an edit that worked.
    fn writes(&self, edits: &[Edit]) -> Result<(), PipelineError> {
        let unwritten = edits.iter().find_map(|e| self.rig.index(&e.control).and_then(|k| self.unwritten[k]));
        match unwritten.map(|r| &self.engine.regions()[r].name) {
            Some(region) => Err(PipelineError::invalid("op", format!("the animation has none of the {region} channels this edit moves (are its names ARKit blendshapes?): it would change nothing"))),
            None => Ok(()),
        }
    }

    /// Checks `start..end` (end exclusive) against the animation and the ramp against its length.
    fn range(&self, start: usize, end: usize, ramp: usize) -> Result<FrameRange, PipelineError> {
        if end > self.frames {
            return Err(PipelineError::invalid("end", format!("frame {end} is past the end ({} frames)", self.frames)));
        }
        if start >= end {
            return Err(PipelineError::invalid("start", format!("start {start} must be before end {end}")));
        }
        let most = self.frames.min(MAX_RAMP);
        if ramp > most {
            return Err(PipelineError::invalid("ramp", format!("ramp must be at most {most} frames")));
        }
        Ok(FrameRange { start, end })
    }

    /// Checks a control id against the rig.
    fn control(&self, id: &str) -> Result<String, PipelineError> {
        match self.rig.index(id) {
            Some(_) => Ok(id.to_owned()),
            None => Err(PipelineError::invalid("control", format!("unknown control id {id:?}; see GET /v1/model"))),
        }
    }
}

/// The wire mode → the pipeline mode.
pub fn mode(mode: wire::Mode) -> Mode {
    match mode {
        wire::Mode::Preserve => Mode::Preserve,
        wire::Mode::Regenerate => Mode::Regenerate,
    }
}

/// Wire edits and locks → a pipeline edit request; `ops_field` is `edits` (REST, scripts) or
/// `ops` (session). Lock channels are resolved (and refused when unknown) by the pipeline, with
/// its rules: the caller's column names, ARKit names in either case style, region names.
pub fn edit_request(
    ops: &[wire::EditOp],
    locks: &[wire::Lock],
    mode: Mode,
    target: &EditTarget<'_>,
    ops_field: &str,
) -> Result<EditRequest, PipelineError> {
    for (field, n) in [(ops_field, ops.len()), ("locks", locks.len())] {
        if n > target.max_edits {
            return Err(PipelineError::invalid(field, format!("{n} is more than the limit of {} per request", target.max_edits)));
        }
    }
    let mut edits = Vec::with_capacity(ops.len());
    for (i, op) in ops.iter().enumerate() {
        let op_edits = edit_op(op, target).and_then(|e| target.writes(&e).map(|()| e));
        edits.extend(op_edits.map_err(|e| e.within(&format!("{ops_field}[{i}]")))?);
    }
    let locks = locks
        .iter()
        .enumerate()
        .map(|(i, l)| lock(l, target).map_err(|e| e.within(&format!("locks[{i}]"))))
        .collect::<Result<_, _>>()?;
    Ok(EditRequest { edits, locks, mode })
}

/// One wire op → one edit, or the edits a preset expands to. Field paths are relative to the op.
fn edit_op(op: &wire::EditOp, t: &EditTarget<'_>) -> Result<Vec<Edit>, PipelineError> {
    let (start, end, ramp) = op.span();
    let range = t.range(start, end, ramp)?;
    match asked(op, t.frames, end - start)? {
        Asked::Curve(control, op) => Ok(vec![Edit { control: t.control(control)?, range, op, ramp }]),
        Asked::Preset(preset) => Ok(preset.expand(range, ramp, t.rig, t.fps)),
    }
}

/// What a wire op asks for, its values checked: an operation on one curve, or a preset.
enum Asked<'a> {
    Curve(&'a str, EditOp),
    Preset(Preset),
}

/// Checks an op's own values (`len` = frames in its range) and maps it to the pipeline's terms.
fn asked(op: &wire::EditOp, frames: usize, len: usize) -> Result<Asked<'_>, PipelineError> {
    use wire::EditOp as W;
    Ok(match op {
        W::Set { control, value, values, .. } => Asked::Curve(control, EditOp::Set(set_value(*value, values.as_deref(), len)?)),
        W::Offset { control, amount, .. } => Asked::Curve(control, EditOp::Offset(centimetres(*amount, "amount")?)),
        W::Scale { control, factor, .. } => Asked::Curve(control, EditOp::Scale(within_limit(*factor, MAX_FACTOR, "", "factor")?)),
        W::Smooth { control, radius, .. } if (1..=frames.min(MAX_RAMP)).contains(radius) => {
            Asked::Curve(control, EditOp::Smooth { radius: *radius })
        }
        W::Smooth { .. } => {
            return Err(PipelineError::invalid("radius", format!("radius must be 1 to {} frames", frames.min(MAX_RAMP))))
        }
        W::CloseMouth { .. } => Asked::Preset(Preset::CloseMouth),
        W::OpenMouth { value, .. } => Asked::Preset(Preset::OpenMouth { value: distance(*value, "value")? }),
        W::InsertBlink { .. } => Asked::Preset(Preset::InsertBlink),
        W::Smile { amount, .. } => Asked::Preset(Preset::Smile { amount: centimetres(*amount, "amount")? }),
        W::RaiseBrows { amount, .. } => Asked::Preset(Preset::RaiseBrows { amount: centimetres(*amount, "amount")? }),
    })
}

/// `value` xor `values` (one per frame of the range, each a distance in range).
fn set_value(value: Option<f32>, values: Option<&[f32]>, len: usize) -> Result<SetValue, PipelineError> {
    match (value, values) {
        (Some(v), None) => Ok(SetValue::Constant(distance(v, "value")?)),
        (None, Some(vs)) if vs.len() != len => {
            Err(PipelineError::invalid("values", format!("{} values for a range of {len} frames", vs.len())))
        }
        (None, Some(vs)) => {
            for (i, v) in vs.iter().enumerate() {
                distance(*v, &format!("values[{i}]"))?;
            }
            Ok(SetValue::PerFrame(vs.to_vec()))
        }
        _ => Err(PipelineError::invalid("value", "give exactly one of value or values")),
    }
}

/// A control value to reach: every control is a distance, so in `0..=MAX_CM` cm.
fn distance(v: f32, field: &str) -> Result<f32, PipelineError> {
    match centimetres(v, field)? {
        v if v < 0.0 => Err(PipelineError::invalid(field, format!("{v} cm: a distance must be ≥ 0"))),
        v => Ok(v),
    }
}

/// A control value or change in centimetres: finite and within ±[`MAX_CM`].
fn centimetres(v: f32, field: &str) -> Result<f32, PipelineError> {
    within_limit(v, MAX_CM, " cm", field)
}

/// `v` when finite and within ±`limit` (`unit` ends the message), else an error on `field`.
fn within_limit(v: f32, limit: f32, unit: &str, field: &str) -> Result<f32, PipelineError> {
    if v.is_finite() && v.abs() <= limit {
        Ok(v)
    } else {
        // JSON numbers past the range of a 32-bit float arrive as infinite: say "beyond".
        let shown = if v.is_infinite() { "a number beyond ±3.4e38".to_owned() } else { v.to_string() };
        Err(PipelineError::invalid(field, format!("{shown} is not within ±{limit}{unit}")))
    }
}

/// One wire lock → a pipeline lock (its channels are resolved by the pipeline).
fn lock(l: &wire::Lock, t: &EditTarget<'_>) -> Result<Lock, PipelineError> {
    let range = match (l.start, l.end) {
        (None, None) => None,
        (Some(start), Some(end)) => Some(t.range(start, end, 0)?),
        (Some(_), None) => return Err(PipelineError::invalid("end", "give both start and end, or neither")),
        (None, Some(_)) => return Err(PipelineError::invalid("start", "give both start and end, or neither")),
    };
    Ok(Lock { channels: l.channels.clone(), range })
}

#[cfg(test)]
mod tests;
