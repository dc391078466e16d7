//! Edits on control curves: `set` (constant or per frame), `offset`, `scale` and `smooth` over a
//! frame range, each eased in and out over `ramp` frames; presets built on them; locks.
//!
//! Frame indices are the caller's frames (the input rate), ranges are end-exclusive. An edit
//! changes only frames in `range.start - ramp .. range.end + ramp`; everything else of the curve
//! stays bit-identical, which is what lets the engine leave far frames untouched.

use ndarray::{Array2, ArrayViewMut1};

use super::controls::ControlRig;
use super::engine::PipelineError;

/// Largest accepted `ramp` and `smooth` radius (frames), against absurd requests.
pub const MAX_RAMP: usize = 100_000;
/// Largest accepted control value or offset (cm), against absurd requests.
pub const MAX_CM: f32 = 100.0;

/// Preset closure targets are at most this fraction of the closure threshold.
pub const CLOSED_FRACTION: f32 = 0.8;

/// Caller frames `start..end` (end exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRange {
    pub start: usize,
    pub end: usize,
}

/// The value a `set` writes.
#[derive(Debug, Clone, PartialEq)]
pub enum SetValue {
    /// The same value on every frame of the range (cm).
    Constant(f32),
    /// One value per frame of the range (cm).
    PerFrame(Vec<f32>),
}

/// What an edit does to the curve inside its range.
#[derive(Debug, Clone, PartialEq)]
pub enum EditOp {
    /// Replace the values.
    Set(SetValue),
    /// Add centimetres.
    Offset(f32),
    /// Scale the excursion from the control's neutral value.
    Scale(f32),
    /// Box-filter over `2 * radius + 1` frames.
    Smooth { radius: usize },
    /// Lower the values above this one to it (what the closing presets do); lower values stay.
    AtMost(f32),
}

/// One edit on one control.
#[derive(Debug, Clone, PartialEq)]
pub struct Edit {
    /// Control id (e.g. `lips_inner_vertical`).
    pub control: String,
    pub range: FrameRange,
    pub op: EditOp,
    /// Ease-in/out length in frames on each side of the range (0 = hard edges).
    pub ramp: usize,
}

/// Common edits, expanded into plain `Edit`s.
#[derive(Debug, Clone, PartialEq)]
pub enum Preset {
    /// Lips together: `lips_inner_vertical` down to `closure.mouth_closed_cm` (at most 0.8 ×
    /// `closure.mouth_threshold_cm`); frames already closer stay as they are.
    CloseMouth,
    /// `lips_inner_vertical` set to `value` cm.
    OpenMouth { value: f32 },
    /// Both eyelids down to `closure.eyelid_closed_cm` (at most 0.8 × `eyelid_threshold_cm`)
    /// over the range; with `ramp` 0 the ramp is half the bundle's typical blink (in seconds, so
    /// as many frames as that is at the animation's rate), which gives a natural close and open
    /// around the range.
    InsertBlink,
    /// Mouth corners pulled away from the upper-lip centre by `amount` cm.
    Smile { amount: f32 },
    /// The four brow distances raised by `amount` cm.
    RaiseBrows { amount: f32 },
}

/// Freezes channels and/or frames to the input.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Lock {
    /// Channel names (ARKit or the caller's spelling) or region names; empty = all channels.
    pub channels: Vec<String>,
    /// Frames; None = all frames.
    pub range: Option<FrameRange>,
}

/// How edited regions are composed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// original + f(edited) − f(original) on the edited regions: detail survives.
    #[default]
    Preserve,
    /// The networks' output for the edited controls (the paper).
    Regenerate,
}

/// One edit request.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EditRequest {
    pub edits: Vec<Edit>,
    pub locks: Vec<Lock>,
    pub mode: Mode,
}

impl Preset {
    /// The plain edits this preset stands for, on an animation at `fps`.
    pub fn expand(&self, range: FrameRange, ramp: usize, rig: &ControlRig, fps: f64) -> Vec<Edit> {
        let closure = rig.closure();
        // A preset must end below the bundle's closure threshold, or the mouth / lid it closes
        // does not count as closed; a bundle whose target sits above its threshold gets a target
        // just under the threshold instead.
        let mouth = closure.mouth_closed_cm.min(CLOSED_FRACTION * closure.mouth_threshold_cm);
        let lid = closure.eyelid_closed_cm.min(CLOSED_FRACTION * closure.eyelid_threshold_cm);
        let edit = |control: &str, op: EditOp, ramp: usize| Edit { control: control.to_owned(), range, op, ramp };
        let set = |v: f32| EditOp::Set(SetValue::Constant(v));
        match self {
            // "At most": a mouth or lid already closer than the target stays as it is.
            Preset::CloseMouth => vec![edit("lips_inner_vertical", EditOp::AtMost(mouth), ramp)],
            Preset::OpenMouth { value } => vec![edit("lips_inner_vertical", set(*value), ramp)],
            Preset::InsertBlink => {
                let ramp = if ramp == 0 { rig.half_blink_frames(fps) } else { ramp };
                ["eyelid_left", "eyelid_right"].map(|c| edit(c, EditOp::AtMost(lid), ramp)).to_vec()
            }
            Preset::Smile { amount } => {
                ["lip_corner_left", "lip_corner_right"].map(|c| edit(c, EditOp::Offset(*amount), ramp)).to_vec()
            }
            Preset::RaiseBrows { amount } => ["brow_inner_left", "brow_outer_left", "brow_inner_right", "brow_outer_right"]
                .map(|c| edit(c, EditOp::Offset(*amount), ramp))
                .to_vec(),
        }
    }
}

/// Checks a frame range against `len` frames, naming `field.start` / `field.end` / `field`.
pub(crate) fn validate_range(field: &str, r: FrameRange, len: usize) -> Result<(), PipelineError> {
    if r.start >= r.end {
        return Err(PipelineError::invalid(field, format!("empty range {}..{}", r.start, r.end)));
    }
    if r.end > len {
        return Err(PipelineError::invalid(format!("{field}.end"), format!("{} is past the last frame ({len} frames)", r.end)));
    }
    Ok(())
}

fn check_cm(field: String, v: f32) -> Result<(), PipelineError> {
    if !v.is_finite() || v.abs() > MAX_CM {
        return Err(PipelineError::invalid(field, format!("{v} is not within ±{MAX_CM} cm")));
    }
    Ok(())
}

/// Validates edit `i` against `len` frames; returns the control index.
pub(crate) fn validate_edit(i: usize, e: &Edit, len: usize, rig: &ControlRig) -> Result<usize, PipelineError> {
    let f = |s: &str| format!("edits[{i}].{s}");
    let k = rig
        .index(&e.control)
        .ok_or_else(|| PipelineError::invalid(f("control"), format!("unknown control id {:?}", e.control)))?;
    validate_range(&f("range"), e.range, len)?;
    if e.ramp > MAX_RAMP {
        return Err(PipelineError::invalid(f("ramp"), format!("at most {MAX_RAMP} frames")));
    }
    match &e.op {
        EditOp::Set(SetValue::Constant(v)) => check_cm(f("op.value"), *v)?,
        EditOp::Set(SetValue::PerFrame(vals)) => {
            let n = e.range.end - e.range.start;
            if vals.len() != n {
                return Err(PipelineError::invalid(f("op.values"), format!("{} values for {n} frames", vals.len())));
            }
            for (j, v) in vals.iter().enumerate() {
                check_cm(f(&format!("op.values[{j}]")), *v)?;
            }
        }
        EditOp::Offset(v) | EditOp::AtMost(v) => check_cm(f("op.value"), *v)?,
        EditOp::Scale(s) => check_cm(f("op.value"), *s)?,
        EditOp::Smooth { radius } if *radius == 0 || *radius > MAX_RAMP => {
            return Err(PipelineError::invalid(f("op.radius"), format!("radius must be in 1..={MAX_RAMP}")));
        }
        EditOp::Smooth { .. } => {}
    }
    Ok(k)
}

/// Ease weight of frame `t` for a range with ramps: 1 inside, smoothstep on the ramps, 0 outside.
pub(crate) fn ease(t: usize, r: FrameRange, ramp: usize) -> f32 {
    let u = if t >= r.start && t < r.end {
        return 1.0;
    } else if t < r.start && t + ramp >= r.start {
        (t + ramp + 1 - r.start) as f32 / (ramp + 1) as f32
    } else if t >= r.end && t < r.end + ramp {
        (r.end + ramp - t) as f32 / (ramp + 1) as f32
    } else {
        return 0.0;
    };
    u * u * (3.0 - 2.0 * u)
}

/// Frames an edit may change, clipped to `len`.
pub(crate) fn touched(e: &Edit, len: usize) -> (usize, usize) {
    (e.range.start.saturating_sub(e.ramp), (e.range.end.saturating_add(e.ramp)).min(len))
}

/// Applies a validated edit to column `k` of `curves` `(T, K)`. Distances stay non-negative.
pub(crate) fn apply(curves: &mut Array2<f32>, k: usize, e: &Edit, neutral: f32) {
    let len = curves.nrows();
    let before = curves.column(k).to_owned();
    let (a, b) = touched(e, len);
    // Window sums in O(1) per frame: a wide smooth over a long range must not cost range × radius.
    let prefix = match e.op {
        EditOp::Smooth { .. } => prefix_sums(&before),
        _ => Vec::new(),
    };
    let mut col: ArrayViewMut1<f32> = curves.column_mut(k);
    for t in a..b {
        let w = ease(t, e.range, e.ramp);
        let c = before[t];
        let target = match &e.op {
            EditOp::Set(SetValue::Constant(v)) => *v,
            EditOp::Set(SetValue::PerFrame(vals)) => vals[t.clamp(e.range.start, e.range.end - 1) - e.range.start],
            EditOp::Offset(d) => c + d,
            EditOp::Scale(s) => neutral + s * (c - neutral),
            EditOp::Smooth { radius } => box_mean(&prefix, t, *radius),
            EditOp::AtMost(v) => c.min(*v),
        };
        // Distances are not negative: the target is clamped, not the eased value, so that a
        // ramp towards an out-of-range target still eases over all of its frames. Inside the
        // range the target is written as it is (`c + (v − c)` may be off by a rounding).
        let target = target.max(0.0);
        col[t] = if w == 1.0 { target } else { (c + w * (target - c)).max(0.0) };
    }
}

/// Running sums `p[i] = x[0] + … + x[i-1]`, in f64 so that long takes do not drift.
fn prefix_sums(x: &ndarray::Array1<f32>) -> Vec<f64> {
    let mut p = Vec::with_capacity(x.len() + 1);
    let mut acc = 0.0f64;
    p.push(acc);
    for &v in x {
        acc += f64::from(v);
        p.push(acc);
    }
    p
}

/// Mean of the frames within `r` of `t` (clipped to the take), from `prefix_sums`.
fn box_mean(prefix: &[f64], t: usize, r: usize) -> f32 {
    let len = prefix.len() - 1;
    let (a, b) = (t.saturating_sub(r), t.saturating_add(r).saturating_add(1).min(len));
    ((prefix[b] - prefix[a]) / (b - a) as f64) as f32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::testutil::synthetic_bundle;

    fn rig() -> ControlRig {
        ControlRig::from_bundle(&synthetic_bundle())
    }

    fn edit(op: EditOp, start: usize, end: usize, ramp: usize) -> Edit {
        Edit { control: "lips_inner_vertical".into(), range: FrameRange { start, end }, op, ramp }
    }

    #[test]
    fn set_with_ramp_eases_and_leaves_far_frames_bit_identical() {
        let mut c = Array2::from_elem((20, 12), 1.0f32);
        let orig = c.clone();
        apply(&mut c, 0, &edit(EditOp::Set(SetValue::Constant(0.0)), 8, 12, 3), 0.3);
        assert_eq!(c[[8, 0]], 0.0);
        assert_eq!(c[[11, 0]], 0.0);
        assert!(c[[6, 0]] > 0.0 && c[[6, 0]] < 1.0);
        assert!(c[[5, 0]] > c[[6, 0]]);
        for t in (0..5).chain(15..20) {
            assert_eq!(c[[t, 0]].to_bits(), orig[[t, 0]].to_bits());
        }
        assert_eq!(c.column(1), orig.column(1));
    }

    #[test]
    fn offset_scale_smooth() {
        let mut c = Array2::from_shape_fn((10, 1), |(t, _)| t as f32);
        apply(&mut c, 0, &edit(EditOp::Offset(1.0), 2, 4, 0), 0.0);
        assert_eq!(c.column(0).to_vec()[..5], [0.0, 1.0, 3.0, 4.0, 4.0]);
        apply(&mut c, 0, &edit(EditOp::Scale(2.0), 5, 6, 0), 1.0);
        assert_eq!(c[[5, 0]], 9.0);
        let mut s = Array2::from_shape_vec((5, 1), vec![0.0, 0.0, 3.0, 0.0, 0.0]).unwrap();
        apply(&mut s, 0, &edit(EditOp::Smooth { radius: 1 }, 2, 3, 0), 0.0);
        assert_eq!(s[[2, 0]], 1.0);
    }

    #[test]
    fn wide_smooth_is_the_clipped_window_mean() {
        let x: Vec<f32> = (0..200).map(|t| ((t * 37) % 11) as f32 * 0.1).collect();
        let mut c = Array2::from_shape_vec((200, 1), x.clone()).unwrap();
        apply(&mut c, 0, &edit(EditOp::Smooth { radius: 30 }, 0, 200, 0), 0.0);
        for t in [0usize, 10, 100, 185, 199] {
            let (a, b) = (t.saturating_sub(30), (t + 31).min(200));
            let naive = x[a..b].iter().sum::<f32>() / (b - a) as f32;
            assert!((c[[t, 0]] - naive).abs() < 1e-5, "frame {t}: {} vs {naive}", c[[t, 0]]);
        }
    }

    #[test]
    fn validation_names_the_field() {
        let r = rig();
        let bad = |e: Edit, field: &str| {
            let err = validate_edit(2, &e, 10, &r).unwrap_err();
            assert!(matches!(err, PipelineError::Invalid { field: ref f, .. } if f == field), "{err:?}");
        };
        bad(edit(EditOp::Offset(0.1), 3, 11, 0), "edits[2].range.end");
        bad(edit(EditOp::Offset(0.1), 3, 3, 0), "edits[2].range");
        bad(edit(EditOp::Offset(f32::NAN), 3, 4, 0), "edits[2].op.value");
        bad(edit(EditOp::Set(SetValue::PerFrame(vec![0.1])), 3, 5, 0), "edits[2].op.values");
        bad(edit(EditOp::Smooth { radius: 0 }, 3, 5, 0), "edits[2].op.radius");
        let mut e = edit(EditOp::Offset(0.1), 3, 4, 0);
        e.control = "nose_length".into();
        bad(e, "edits[2].control");
    }

    #[test]
    fn presets_expand_to_bundle_targets() {
        let r = rig();
        let range = FrameRange { start: 3, end: 5 };
        let close = Preset::CloseMouth.expand(range, 2, &r, 30.0);
        assert_eq!(close[0].op, EditOp::AtMost(r.closure().mouth_closed_cm));
        let blink = Preset::InsertBlink.expand(range, 0, &r, 30.0);
        let EditOp::AtMost(lid) = blink[0].op else { panic!("{:?}", blink[0].op) };
        assert!(lid < r.closure().eyelid_threshold_cm);
        assert_eq!(blink.len(), 2);
        assert_eq!(blink[0].ramp, (r.blink_frames() / 2).max(1));
        assert_eq!(Preset::RaiseBrows { amount: 0.2 }.expand(range, 0, &r, 30.0).len(), 4);
    }

    #[test]
    fn a_default_blink_lasts_as_long_at_any_frame_rate() {
        let r = rig();
        let half = (r.blink_frames() / 2) as f64 / synthetic_bundle().fps;
        for fps in [24.0, 30.0, 59.94, 120.0] {
            let ramp = Preset::InsertBlink.expand(FrameRange { start: 3, end: 5 }, 0, &r, fps)[0].ramp;
            assert_eq!(ramp, ((half * fps).round() as usize).max(1), "{fps} fps");
        }
        let at = |fps| Preset::InsertBlink.expand(FrameRange { start: 3, end: 5 }, 0, &r, fps)[0].ramp;
        assert!(at(120.0) >= 4 * at(30.0) - 2, "120 fps: {} frames, 30 fps: {}", at(120.0), at(30.0));
    }

    #[test]
    fn at_most_lowers_only_what_is_above() {
        let mut c = Array2::from_shape_vec((8, 1), vec![0.5, 0.5, 0.02, 0.5, 0.01, 0.5, 0.5, 0.5]).unwrap();
        let orig = c.clone();
        apply(&mut c, 0, &edit(EditOp::AtMost(0.05), 2, 5, 1), 0.3);
        assert_eq!(c[[2, 0]].to_bits(), orig[[2, 0]].to_bits(), "already closer: untouched");
        assert_eq!(c[[4, 0]].to_bits(), orig[[4, 0]].to_bits());
        assert_eq!(c[[3, 0]], 0.05);
        assert!(c[[1, 0]] < 0.5 && c[[1, 0]] > 0.05, "ramp frame eased: {}", c[[1, 0]]);
    }

    #[test]
    fn a_ramp_towards_a_negative_target_eases_over_all_its_frames() {
        // An offset that would take the distance below 0 targets 0: each ramp frame still
        // moves part of the way, none jumps there early.
        let mut c = Array2::from_elem((30, 1), 0.7f32);
        apply(&mut c, 0, &edit(EditOp::Offset(-2.0), 10, 20, 6), 0.3);
        let ramp_in: Vec<f32> = (4..10).map(|t| c[[t, 0]]).collect();
        assert!(ramp_in.windows(2).all(|w| w[1] < w[0]), "{ramp_in:?}");
        assert!(ramp_in.iter().all(|v| *v > 0.0), "{ramp_in:?}");
        assert_eq!(c[[10, 0]], 0.0);
        let ramp_out: Vec<f32> = (20..26).map(|t| c[[t, 0]]).collect();
        assert!(ramp_out.windows(2).all(|w| w[1] > w[0]) && ramp_out[0] > 0.0, "{ramp_out:?}");
    }
}
