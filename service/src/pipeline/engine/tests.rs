//! Engine tests: identities, locality, locks, errors on the synthetic bundle; fidelity and
//! identities on the committed bundle with a real take.

use std::sync::Arc;

use ndarray::{s, Array2};

use super::*;
use crate::pipeline::edit::{Edit, EditOp, FrameRange, Preset, SetValue};
use crate::pipeline::testutil::{self, synthetic_bundle, synthetic_models, ARKIT};

pub(crate) fn synthetic_engine() -> Engine {
    let b = synthetic_bundle();
    let m = synthetic_models(&b);
    Engine::new(Arc::new(b), Arc::new(m)).unwrap()
}

pub(crate) fn default_engine() -> Option<Engine> {
    let dir = testutil::default_bundle_dir()?;
    let b = Bundle::load(&dir).unwrap();
    let m = Models::load(&dir, &b).unwrap();
    Some(Engine::new(Arc::new(b), Arc::new(m)).unwrap())
}

/// All 52 channels (PascalCase, as Live Link Face) plus a rotation, smooth waves in [0, 1].
pub(crate) fn wave_animation(t: usize, fps: f64) -> Animation {
    let mut names: Vec<String> = ARKIT.iter().map(|n| crate::pipeline::names::to_pascal(n)).collect();
    names.push("HeadYaw".into());
    let frames = Array2::from_shape_fn((t, names.len()), |(i, c)| {
        0.5 + 0.4 * ((i as f32 / fps as f32) * (1.0 + c as f32 * 0.37) + c as f32).sin()
    });
    Animation { fps, names, frames, timecodes: None, lost: vec![], source: None }
}

/// The first `n` frames of an animation.
pub(crate) fn head(anim: &Animation, n: usize) -> Animation {
    let n = n.min(anim.len());
    Animation {
        fps: anim.fps,
        names: anim.names.clone(),
        frames: anim.frames.slice(s![..n, ..]).to_owned(),
        timecodes: anim.timecodes.as_ref().map(|t| t[..n].to_vec()),
        lost: anim.lost.iter().filter(|l| l.before <= n).cloned().collect(),
        source: None,
    }
}

fn set(control: &str, start: usize, end: usize, v: f32, ramp: usize) -> Edit {
    Edit { control: control.into(), range: FrameRange { start, end }, op: EditOp::Set(SetValue::Constant(v)), ramp }
}

fn req(edits: Vec<Edit>, mode: Mode) -> EditRequest {
    EditRequest { edits, locks: vec![], mode }
}

fn bits(a: &Array2<f32>) -> Vec<u32> {
    a.iter().map(|v| v.to_bits()).collect()
}

fn assert_invalid<T: std::fmt::Debug>(r: Result<T, PipelineError>, field: &str) {
    match r {
        Err(PipelineError::Invalid { field: f, .. }) => assert_eq!(f, field),
        other => panic!("expected Invalid {{ {field} }}, got {other:?}"),
    }
}

#[test]
fn no_edits_return_the_input_exactly() {
    let e = synthetic_engine();
    for fps in [30.0, 59.94] {
        let a = wave_animation(200, fps);
        for mode in [Mode::Preserve, Mode::Regenerate] {
            assert_eq!(bits(&e.edit(&a, &req(vec![], mode)).unwrap().frames), bits(&a.frames));
        }
        // An edit that changes nothing is no edit either.
        let noop = Edit { control: "eyelid_left".into(), range: FrameRange { start: 3, end: 9 }, op: EditOp::Offset(0.0), ramp: 2 };
        assert_eq!(bits(&e.edit(&a, &req(vec![noop], Mode::Preserve)).unwrap().frames), bits(&a.frames));
    }
}

#[test]
fn preserve_mode_is_local_and_leaves_other_channels_alone() {
    let e = synthetic_engine();
    let a = wave_animation(300, 30.0);
    let out = e.edit(&a, &req(vec![set("lips_inner_vertical", 100, 120, 0.05, 3)], Mode::Preserve)).unwrap();
    let rf = e.bundle().receptive_field;
    let jaw = a.names.iter().position(|n| n == "JawOpen").unwrap();
    assert_ne!(out.frames[[110, jaw]], a.frames[[110, jaw]]);
    for t in (0..100 - 3 - rf - 2).chain(120 + 3 + rf + 2..300) {
        assert_eq!(bits(&out.frames.slice(s![t..t + 1, ..]).to_owned()), bits(&a.frames.slice(s![t..t + 1, ..]).to_owned()), "frame {t}");
    }
    // Channels of other regions, pass-through channels and rotations never change (a mouth
    // edit eases no gaze).
    let lower = &e.bundle().region("lower_face").unwrap().outputs;
    for (c, name) in a.names.iter().enumerate() {
        let is_lower = lower.iter().any(|o| o.eq_ignore_ascii_case(name));
        if !is_lower {
            assert_eq!(out.frames.column(c), a.frames.column(c), "{name}");
        }
    }
}

#[test]
fn regenerate_replaces_edited_regions_only() {
    let e = synthetic_engine();
    let a = wave_animation(100, 30.0);
    let out = e.edit(&a, &req(vec![set("eyelid_left", 40, 50, 0.05, 0)], Mode::Regenerate)).unwrap();
    let wide = a.names.iter().position(|n| n == "EyeWideRight").unwrap();
    let jaw = a.names.iter().position(|n| n == "JawOpen").unwrap();
    assert_ne!(out.frames[[5, wide]], a.frames[[5, wide]]); // whole region regenerated
    assert_eq!(out.frames.column(jaw), a.frames.column(jaw));
}

#[test]
fn locks_freeze_channels_and_ranges() {
    let e = synthetic_engine();
    let a = wave_animation(100, 30.0);
    let mut r = req(vec![set("lips_inner_vertical", 20, 60, 0.05, 0)], Mode::Preserve);
    r.locks = vec![
        Lock { channels: vec!["jawOpen".into()], range: None },
        Lock { channels: vec![], range: Some(FrameRange { start: 30, end: 40 }) },
    ];
    let out = e.edit(&a, &r).unwrap();
    let jaw = a.names.iter().position(|n| n == "JawOpen").unwrap();
    assert_eq!(out.frames.column(jaw), a.frames.column(jaw));
    assert_eq!(out.frames.slice(s![30..40, ..]), a.frames.slice(s![30..40, ..]));
    r.locks = vec![Lock { channels: vec!["noseLength".into()], range: None }];
    assert_invalid(e.edit(&a, &r), "locks[0].channels[0]");
}

#[test]
fn bad_requests_name_their_field() {
    let e = synthetic_engine();
    let a = wave_animation(50, 30.0);
    assert_invalid(e.edit(&a, &req(vec![set("lips_inner_vertical", 0, 5, 0.1, 0), set("lips", 0, 5, 0.1, 0)], Mode::Preserve)), "edits[1].control");
    assert_invalid(e.edit(&a, &req(vec![set("lips_inner_vertical", 40, 51, 0.1, 0)], Mode::Preserve)), "edits[0].range.end");
    let mut nan = a.clone();
    nan.frames[[17, 3]] = f32::INFINITY;
    assert_invalid(e.edit(&nan, &EditRequest::default()), "frames[17][3]");
    // Finite but far beyond a weight: the rig would measure an infinite distance.
    let mut huge = a.clone();
    huge.frames[[9, 2]] = -3e38;
    assert_invalid(e.edit(&huge, &EditRequest::default()), "frames[9][2]");
    assert!(matches!(e.controls(&huge), Err(PipelineError::Invalid { field, .. }) if field == "frames[9][2]"));
    // A pass-through column (HeadYaw) carries any finite value, untouched.
    let mut yaw = a.clone();
    let last = yaw.names.len() - 1;
    yaw.frames[[9, last]] = 3e38;
    assert_eq!(e.edit(&yaw, &EditRequest::default()).unwrap().frames[[9, last]], 3e38);
    let mut bad_fps = a.clone();
    bad_fps.fps = f64::NAN;
    assert_invalid(e.edit(&bad_fps, &EditRequest::default()), "fps");
    assert_invalid(e.clean(&a, 1.5), "strength");
    let empty = head(&a, 0);
    assert_invalid(e.edit(&empty, &EditRequest::default()), "frames");
}

#[test]
fn an_animation_without_one_arkit_name_is_refused_not_returned_as_edited() {
    let e = synthetic_engine();
    let names = vec!["jaw_open".to_string(), "HeadYaw".to_string()];
    let a = Animation { fps: 30.0, frames: Array2::from_elem((20, 2), 0.3), names, timecodes: None, lost: vec![], source: None };
    assert_invalid(e.controls(&a), "names");
    assert_invalid(e.edit(&a, &req(vec![set("lips_inner_vertical", 0, 10, 0.1, 0)], Mode::Preserve)), "names");
    assert_invalid(e.clean(&a, 1.0), "names");
    let PipelineError::Invalid { message, .. } = e.controls(&a).unwrap_err() else { unreachable!() };
    assert!(message.contains("jaw_open, HeadYaw"), "{message}");
}

#[test]
fn clean_and_synthesize() {
    let e = synthetic_engine();
    let a = wave_animation(64, 30.0);
    assert_eq!(e.clean(&a, 0.0).unwrap(), a);
    let cleaned = e.clean(&a, 1.0).unwrap();
    assert_eq!(cleaned.frames.dim(), a.frames.dim());
    let c = e.controls(&a).unwrap();
    let synth = e.synthesize(&c).unwrap();
    assert_eq!(synth.frames.dim(), (64, 52));
    let bad = ControlCurves { fps: 30.0, names: vec!["mouth".into()], frames: Array2::zeros((4, 1)), timecodes: None };
    assert!(matches!(e.synthesize(&bad), Err(PipelineError::Invalid { field, .. }) if field == "names[0]"));
}

#[test]
fn a_partial_clean_blends_the_input_with_the_full_one() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let a = head(&take, 300);
    let full = e.clean(&a, 1.0).unwrap();
    for s in [0.25f32, 0.5, 0.75] {
        let part = e.clean(&a, s).unwrap();
        let worst = ndarray::Zip::from(&part.frames).and(&a.frames).and(&full.frames).fold(0.0f32, |m, p, x, f| m.max((p - (x + s * (f - x))).abs()));
        assert!(worst < 1e-6, "strength {s}: {worst} off the blend");
    }
}

/// `anim` (30 fps) without frames `a..b`, its timecodes showing the drop.
fn with_dropped_frames(anim: &Animation, a: usize, b: usize) -> Animation {
    let kept: Vec<usize> = (0..anim.len()).filter(|t| !(a..b).contains(t)).collect();
    let timecode = |t: usize| format!("00:00:{:02}:{:02}.000", t / 30, t % 30);
    Animation {
        frames: anim.frames.select(ndarray::Axis(0), &kept),
        timecodes: Some(kept.iter().map(|&t| timecode(t)).collect()),
        ..anim.clone()
    }
}

#[test]
fn control_curves_carry_the_takes_timing_into_a_synthesis() {
    // The committed networks: they look 99 model frames around each frame, so a lost timing
    // shows (the synthetic ones are pointwise).
    let Some(e) = default_engine() else { return };
    let full = wave_animation(400, 30.0);
    let gappy = with_dropped_frames(&full, 150, 170);
    let curves = e.controls(&gappy).unwrap();
    assert_eq!(curves.timecodes, gappy.timecodes, "the curves keep the take's timecodes");
    let synth = e.synthesize(&curves).unwrap();
    assert_eq!(synth.timecodes, gappy.timecodes, "and so does their synthesis");
    // Beyond the receptive field of the drop, each row is synthesized at its own time: as the
    // whole take's row of that time, not as the row 20 frames later that a uniform timeline
    // would make of it.
    let reference = e.synthesize(&e.controls(&full).unwrap()).unwrap();
    let uniform = e.synthesize(&ControlCurves { timecodes: None, ..curves.clone() }).unwrap();
    let worst = |synth: &Animation| {
        let diff = |t: usize| (synth.frames.row(t - 20).to_owned() - reference.frames.row(t)).fold(0.0f32, |m, v| m.max(v.abs()));
        (280..380).map(diff).fold(0.0f32, f32::max)
    };
    // Not bit for bit: the fidelity correction measures each frame on the rig, and an output a
    // rounding apart can take its projection one more step.
    assert!(worst(&synth) < 1e-4, "with timecodes: off by {}", worst(&synth));
    assert!(worst(&uniform) > 0.02, "without them the timing is lost: off by {}", worst(&uniform));
}

/// The committed bundle's engine, the first 600 frames of S07-001 and their control curves,
/// when both exist: the take the hold tests edit.
fn s07_head() -> Option<(Engine, Animation, ControlCurves)> {
    let e = default_engine()?;
    let a = head(&testutil::real_take("alexdjulin/S07-001.csv")?, 600);
    let before = e.controls(&a).unwrap();
    Some((e, a, before))
}

#[test]
fn a_wink_keeps_the_other_eye_open() {
    // The networks couple the lids: a wink closed the other eye too (S07-001: the right lid
    // 0.73 cm off its value). The other lid is held.
    let Some((e, a, before)) = s07_head() else { return };
    let closed = e.bundle().closure.eyelid_closed_cm;
    for (lid, other) in [("eyelid_left", "eyelid_right"), ("eyelid_right", "eyelid_left")] {
        for mode in [Mode::Preserve, Mode::Regenerate] {
            let after = e.controls(&e.edit(&a, &req(vec![set(lid, 300, 320, closed, 3)], mode)).unwrap()).unwrap();
            let (k, o) = (e.rig().index(lid).unwrap(), e.rig().index(other).unwrap());
            let drift = (300..320).map(|t| (after.frames[[t, o]] - before.frames[[t, o]]).abs()).fold(0.0f32, f32::max);
            // The gaze eased to close one lid is both eyes' (it stays conjugate); the other
            // lid's own channels then hold it, to the hold's tolerance (0.02 cm).
            assert!(drift < 0.03, "{lid} {mode:?}: {other} moved {drift} cm");
            let shut = (300..320).map(|t| after.frames[[t, k]]).fold(0.0f32, f32::max);
            assert!(shut < e.bundle().closure.eyelid_threshold_cm, "{lid} {mode:?}: not closed ({shut} cm)");
        }
    }
}

#[test]
fn an_edit_keeps_the_controls_it_does_not_edit() {
    // The networks couple a region's controls: on S07-001 a smile opened the mouth by 0.17 cm,
    // one lip corner opened it by 0.39 and pulled the other corner 0.14, one brow raised the
    // other 0.28. The controls not edited are held (now all under 0.01 cm).
    let Some((e, a, before)) = s07_head() else { return };
    let offset = |control: &str, v: f32| Edit { control: control.into(), range: FrameRange { start: 300, end: 330 }, op: EditOp::Offset(v), ramp: 4 };
    let cases = [
        (vec![offset("lip_corner_left", 0.3), offset("lip_corner_right", 0.3)], "lips_inner_vertical"),
        (vec![offset("lip_corner_left", 0.3)], "lips_inner_vertical"),
        (vec![offset("lip_corner_left", 0.3)], "lip_corner_right"),
        (vec![offset("brow_inner_left", 0.3)], "brow_inner_right"),
    ];
    for (edits, held) in cases {
        for mode in [Mode::Preserve, Mode::Regenerate] {
            let after = e.controls(&e.edit(&a, &req(edits.clone(), mode)).unwrap()).unwrap();
            let h = e.rig().index(held).unwrap();
            let drift = (300..330).map(|t| (after.frames[[t, h]] - before.frames[[t, h]]).abs()).fold(0.0f32, f32::max);
            assert!(drift < 0.03, "{} {mode:?}: {held} moved {drift} cm", edits[0].control);
            for edit in &edits {
                let k = e.rig().index(&edit.control).unwrap();
                let miss = (300..330).map(|t| (after.frames[[t, k]] - before.frames[[t, k]] - 0.3).abs()).fold(0.0f32, f32::max);
                assert!(miss < 0.01, "{} {mode:?}: missed by {miss} cm", edit.control);
            }
        }
    }
}

#[test]
fn frames_beside_an_edit_keep_their_controls() {
    // The networks spread an edit across their receptive field: beside a closed mouth on
    // S07-001, on frames no edit asked to change, the lip gap moved by up to 0.107 cm. In
    // preserve mode those frames are held on their curves, to half the projection's
    // tolerance; farther than the receptive field they are the input's.
    let Some((e, a, before)) = s07_head() else { return };
    let after = e.controls(&e.edit(&a, &req(vec![set("lips_inner_vertical", 300, 330, 0.0, 4)], Mode::Preserve)).unwrap()).unwrap();
    let ks: Vec<&String> = e.bundle().region("lower_face").unwrap().inputs.iter().filter(|i| e.rig().index(i).is_some()).collect();
    assert_eq!(ks.len(), 6);
    let mut worst = (0.0f32, "");
    for t in (200..296).chain(334..430) {
        for k in &ks {
            let i = e.rig().index(k).unwrap();
            let moved = (after.frames[[t, i]] - before.frames[[t, i]]).abs();
            if moved > worst.0 {
                worst = (moved, k);
            }
        }
    }
    assert!(worst.0 <= 0.0051, "{} moved {} cm beside the edit", worst.1, worst.0);
}

#[test]
fn a_held_control_does_not_jump_where_the_ramp_meets_the_frames_beside() {
    // Held fully on the ramp while the frames beside it kept the networks' output, the inner
    // mouth width under a smile on S07-001 stepped 0.11 cm more between two frames than on the
    // input, where the two met; faded in with the ramp, 0.06. Now the frames beside are held
    // on the curves too, and the ramp holds fully: 0.035.
    let Some((e, a, before)) = s07_head() else { return };
    let offset = |control: &str| Edit { control: control.into(), range: FrameRange { start: 300, end: 330 }, op: EditOp::Offset(0.3), ramp: 4 };
    let after = e.controls(&e.edit(&a, &req(vec![offset("lip_corner_left"), offset("lip_corner_right")], Mode::Preserve)).unwrap()).unwrap();
    let k = e.rig().index("lips_inner_horizontal").unwrap();
    let step = |c: &ControlCurves, t: usize| c.frames[[t + 1, k]] - c.frames[[t, k]];
    let jump = (290..340).map(|t| (step(&after, t) - step(&before, t)).abs()).fold(0.0f32, f32::max);
    assert!(jump < 0.05, "lips_inner_horizontal jumped {jump} cm between two frames");
}

#[test]
fn a_synthesis_reaches_its_curves_closures_included() {
    // The networks alone left a lid at 0.24 cm for a 0.03 cm curve and a lip gap at 0.29 for
    // 0.10: closed curves came out open. Measured on the synthesis, curves at the bundle's
    // closed values come out closed.
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let mut curves = e.controls(&head(&take, 400)).unwrap();
    let cl = e.bundle().closure.clone();
    let closed = [("eyelid_left", cl.eyelid_closed_cm, cl.eyelid_threshold_cm), ("eyelid_right", cl.eyelid_closed_cm, cl.eyelid_threshold_cm), ("lips_inner_vertical", cl.mouth_closed_cm, cl.mouth_threshold_cm)];
    for (control, v, _) in closed {
        let k = e.rig().index(control).unwrap();
        curves.frames.slice_mut(s![150..170, k]).fill(v);
    }
    let measured = e.controls(&e.synthesize(&curves).unwrap()).unwrap();
    for (control, v, threshold) in closed {
        let k = e.rig().index(control).unwrap();
        let worst = (150..170).map(|t| measured.frames[[t, k]]).fold(0.0f32, f32::max);
        // Not always the value itself: here the take's raised brows (another region, left as
        // their curves make them) hold the lids at up to about 0.1 cm; with neutral brows they
        // reach 0.06.
        assert!(worst < threshold, "{control} at {v} cm came out open: {worst} cm");
    }
    // Elsewhere too, the take's own curves come back (the lids within what the rig's
    // straight-ahead gaze allows: a synthesis has no gaze).
    for control in ["lips_inner_vertical", "lip_corner_left", "brow_inner_left"] {
        let k = e.rig().index(control).unwrap();
        let worst = (0..400).filter(|t| !(150..170).contains(t)).map(|t| (measured.frames[[t, k]] - curves.frames[[t, k]]).abs()).fold(0.0f32, f32::max);
        assert!(worst < 0.05, "{control} missed by {worst} cm");
    }
}

#[test]
fn a_synthesis_meets_the_controls_other_regions_move_too() {
    // The brows move the upper lip's and the lids' landmarks: each region corrected once on
    // a face whose other regions were at zero missed its curves there by 0.03-0.04 cm on
    // average once the regions were composed.
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let curves = e.controls(&head(&take, 400)).unwrap();
    let measured = e.controls(&e.synthesize(&curves).unwrap()).unwrap();
    for control in ["upper_lip_protrusion", "eyelid_left", "eyelid_right", "brow_inner_left"] {
        let k = e.rig().index(control).unwrap();
        let mean = (0..400).map(|t| (measured.frames[[t, k]] - curves.frames[[t, k]]).abs()).sum::<f32>() / 400.0;
        assert!(mean < 0.01, "{control} missed its curve by {mean} cm on average");
    }
}

#[test]
fn a_synthesized_wink_keeps_the_other_eye_at_its_curve() {
    // Only the right lid given, closed: the left one is held at its neutral value (the
    // networks alone closed it to 0.22 cm).
    let Some(e) = default_engine() else { return };
    let (right, left) = (e.rig().index("eyelid_right").unwrap(), e.rig().index("eyelid_left").unwrap());
    let closed = e.bundle().closure.eyelid_closed_cm;
    let curves = ControlCurves { fps: 30.0, names: vec!["eyelid_right".into()], frames: Array2::from_elem((90, 1), closed), timecodes: None };
    let measured = e.controls(&e.synthesize(&curves).unwrap()).unwrap();
    let worst = (0..90).map(|t| (measured.frames[[t, left]] - e.rig().neutral(left)).abs()).fold(0.0f32, f32::max);
    assert!(worst < 0.05, "the left lid moved {worst} cm off neutral");
    assert!((0..90).all(|t| measured.frames[[t, right]] < e.bundle().closure.eyelid_threshold_cm), "the right lid is closed");
}

#[test]
fn a_region_without_curves_is_synthesized_from_neutral_curves() {
    let Some(e) = default_engine() else { return };
    let neutral = |names: Vec<String>| ControlCurves { fps: 30.0, frames: Array2::from_shape_fn((120, names.len()), |(_, i)| e.rig().neutral(e.rig().index(&names[i]).unwrap())), names, timecodes: None };
    let lips_only = ControlCurves { frames: Array2::from_shape_fn((120, 1), |(t, _)| 0.3 + 0.2 * (t as f32 / 10.0).sin()), ..neutral(vec!["lips_inner_vertical".into()]) };
    let a = e.synthesize(&lips_only).unwrap();
    let b = e.synthesize(&neutral(vec!["lips_inner_vertical".into()])).unwrap();
    let lids = e.bundle().region("eyelids").unwrap().outputs.clone();
    for name in lids {
        let c = e.bundle().channels.iter().position(|n| *n == name).unwrap();
        assert_eq!(a.frames.column(c), b.frames.column(c), "{name}");
    }
    assert!(b.frames.iter().any(|v| *v != 0.0), "the networks' neutral face, not zeros");
}

#[test]
fn edits_on_both_sides_of_a_long_timecode_gap_both_reach_their_targets() {
    // 130 frames (4.3 s) lost: the frames on either side are farther apart in time than two of
    // the eyelids' receptive fields (53 frames), but the model frames across the gap
    // interpolate from both.
    let Some(e) = default_engine() else { return };
    let gappy = with_dropped_frames(&wave_animation(700, 30.0), 300, 430);
    let k = e.rig().index("eyelid_left").unwrap();
    for (before, after) in [(290, 300), (299, 300), (280, 305)] {
        let edits = vec![set("eyelid_left", before, 300, 0.3, 0), set("eyelid_left", 300, after + 10, 0.9, 0)];
        let out = e.controls(&e.edit(&gappy, &req(edits, Mode::Preserve)).unwrap()).unwrap();
        for (range, target) in [(before..300, 0.3), (300..after + 10, 0.9)] {
            let worst = range.clone().map(|t| (out.frames[[t, k]] - target).abs()).fold(0.0f32, f32::max);
            assert!(worst < 0.02, "edit {range:?} to {target} missed by {worst} cm");
        }
    }
}

/// Columns of `a`'s gaze channels (`eyeLook*`).
pub(crate) fn gaze_columns(a: &Animation) -> Vec<usize> {
    (0..a.names.len()).filter(|c| a.names[*c].to_ascii_lowercase().starts_with("eyelook")).collect()
}

/// Two frames where the take looks up the most (both eyes' `eyeLookUp` summed), away from its
/// ends: the rig's lids follow the gaze, so even `eyeBlink` = 1 leaves them apart there.
fn raised_gaze_apex(a: &Animation) -> FrameRange {
    let up: Vec<usize> = (0..a.names.len()).filter(|c| a.names[*c].to_ascii_lowercase().starts_with("eyelookup")).collect();
    let raised = |t: usize| up.iter().map(|&c| a.frames[[t, c]]).sum::<f32>();
    let t = (40..a.len() - 60).max_by(|x, y| raised(*x).total_cmp(&raised(*y))).unwrap();
    FrameRange { start: t, end: t + 2 }
}

/// Fraction of `range` frames where `control` measured on `anim` is below `threshold`.
fn closed_fraction(e: &Engine, anim: &Animation, control: &str, range: (usize, usize), threshold: f32) -> f32 {
    let c = e.controls(anim).unwrap();
    let k = e.rig().index(control).unwrap();
    let below = (range.0..range.1).filter(|&t| c.frames[[t, k]] < threshold).count();
    below as f32 / (range.1 - range.0) as f32
}

#[test]
fn an_unreachable_target_on_one_lid_does_not_hold_the_other() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let a = head(&take, 300);
    // The left lid cannot open 3 cm on this rig; the right one can reach 0.4 cm.
    let edits = vec![set("eyelid_left", 100, 110, 3.0, 0), set("eyelid_right", 100, 110, 0.4, 0)];
    let out = e.edit(&a, &req(edits, Mode::Preserve)).unwrap();
    let c = e.controls(&out).unwrap();
    let r = e.rig().index("eyelid_right").unwrap();
    let worst = (100..110).map(|t| (c.frames[[t, r]] - 0.4).abs()).fold(0.0f32, f32::max);
    assert!(worst < 0.02, "the right lid misses its target by {worst} cm");
}

#[test]
fn an_edit_of_the_last_frame_reaches_the_networks() {
    // 600 frames at 60 fps: the last one falls between two model frames (299.5 at 30 fps).
    let Some(e) = default_engine() else { return };
    let a = wave_animation(600, 60.0);
    let out = e.edit(&a, &req(vec![set("lips_inner_vertical", 599, 600, 0.1, 0)], Mode::Preserve)).unwrap();
    let changed = (0..600).filter(|&t| out.frames.row(t) != a.frames.row(t)).count();
    // A grid that stopped short of the last frame left it to the projection alone: one frame
    // changed, a step. Seen by the networks, the frames before it ease in.
    assert!(changed > 10, "only {changed} frames changed");
}

#[test]
fn real_take_identity_and_locality() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let a = head(&take, 600);
    for mode in [Mode::Preserve, Mode::Regenerate] {
        assert_eq!(bits(&e.edit(&a, &req(vec![], mode)).unwrap().frames), bits(&a.frames));
    }
    // Each region reaches only its own receptive field (at 30 fps, in frames) past the ramp.
    for (control, region) in [("lips_inner_vertical", "lower_face"), ("eyelid_left", "eyelids")] {
        let out = e.edit(&a, &req(vec![set(control, 300, 330, 0.05, 4)], Mode::Preserve)).unwrap();
        let reach = e.bundle().receptive_field_of(e.bundle().region(region).unwrap()) + 4 + 1;
        for t in (0..300 - reach).chain(330 + reach..600) {
            assert_eq!(out.frames.row(t), a.frames.row(t), "{control}: frame {t}");
        }
    }
}

#[test]
fn edit_fidelity_on_a_real_take() {
    let Some(e) = default_engine() else { return };
    for take in ["alexdjulin/apfel.csv", "neurosync-trainer/testset.csv"] {
        let Some(full) = testutil::real_take(take) else { return };
        let a = head(&full, 900);
        let closure = e.bundle().closure.clone();
        // Close the mouth where it is open the most.
        let c = e.controls(&a).unwrap();
        let k = e.rig().index("lips_inner_vertical").unwrap();
        let peak = (40..a.len() - 60).max_by(|x, y| c.frames[[*x, k]].total_cmp(&c.frames[[*y, k]])).unwrap();
        let range = FrameRange { start: peak - 10, end: peak + 10 };
        for mode in [Mode::Preserve, Mode::Regenerate] {
            let edits = Preset::CloseMouth.expand(range, 3, e.rig(), a.fps);
            let out = e.edit(&a, &req(edits, mode)).unwrap();
            let frac = closed_fraction(&e, &out, "lips_inner_vertical", (range.start, range.end), closure.mouth_threshold_cm);
            assert!(frac >= 0.95, "{take} {mode:?}: mouth closed on {:.0}% of frames", frac * 100.0);
        }
        // A blink where the take looks up the most: the lids close there only with the gaze
        // eased (see `an_inserted_blink_eases_a_raised_gaze_and_nothing_else`).
        let apex = raised_gaze_apex(&a);
        let out = e.edit(&a, &req(Preset::InsertBlink.expand(apex, 0, e.rig(), a.fps), Mode::Preserve)).unwrap();
        for lid in ["eyelid_left", "eyelid_right"] {
            let frac = closed_fraction(&e, &out, lid, (apex.start, apex.end), closure.eyelid_threshold_cm);
            assert!(frac >= 1.0, "{take}: {lid} not closed at the apex");
        }
    }
}

/// `a`'s columns that gaze easing scales: `eyeLook*` and the eye rotations.
fn gaze_and_eye_columns(a: &Animation) -> Vec<usize> {
    let eye = |n: &str| n.starts_with("LeftEye") || n.starts_with("RightEye");
    gaze_columns(a).into_iter().chain((0..a.names.len()).filter(|c| eye(&a.names[*c]))).collect()
}

/// The one factor every gaze and eye column of frame `t` was scaled by (1 when unchanged);
/// panics when the columns moved by different factors.
fn gaze_factor(input: &Animation, out: &Animation, t: usize) -> f32 {
    let cols = gaze_and_eye_columns(input);
    let factors: Vec<f32> = cols.iter().filter(|&&c| input.frames[[t, c]].abs() > 0.02).map(|&c| out.frames[[t, c]] / input.frames[[t, c]]).collect();
    let (lo, hi) = factors.iter().fold((f32::MAX, f32::MIN), |(lo, hi), f| (lo.min(*f), hi.max(*f)));
    let unchanged = cols.iter().all(|&c| out.frames[[t, c]] == input.frames[[t, c]]);
    assert!(unchanged || (hi <= 1.0 && hi - lo < 1e-3), "frame {t}: gaze and eyes scaled by {factors:?}");
    if unchanged { 1.0 } else { lo }
}

#[test]
fn an_inserted_blink_eases_a_raised_gaze_and_nothing_else() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let threshold = e.bundle().closure.eyelid_threshold_cm;
    // The take looks up about 0.6 here: eyeBlink = 1 alone leaves both lids 0.18 cm apart.
    let apex = FrameRange { start: 1275, end: 1279 };
    let edits = Preset::InsertBlink.expand(apex, 0, e.rig(), take.fps);
    let (from, to) = (apex.start - edits[0].ramp, apex.end + edits[0].ramp);
    let partly = Lock { channels: vec!["eyeLookUpLeft".into()], range: Some(FrameRange { start: 1277, end: 1300 }) };
    for (mode, locks) in [(Mode::Preserve, vec![]), (Mode::Regenerate, vec![]), (Mode::Preserve, vec![partly])] {
        let out = e.edit(&take, &EditRequest { edits: edits.clone(), locks: locks.clone(), mode }).unwrap();
        let factors: Vec<f32> = (0..take.len()).map(|t| gaze_factor(&take, &out, t)).collect();
        let moved: Vec<usize> = (0..take.len()).filter(|t| factors[*t] != 1.0).collect();
        assert!(moved.iter().all(|t| (from..to).contains(t)), "{mode:?} {locks:?}: gaze moved at frames {moved:?}");
        if locks.is_empty() {
            for lid in ["eyelid_left", "eyelid_right"] {
                let frac = closed_fraction(&e, &out, lid, (apex.start, apex.end), threshold);
                assert!(frac >= 1.0, "{mode:?}: {lid} closed on {:.0}% of the apex", frac * 100.0);
            }
            assert!(factors[apex.start] < 0.9, "{mode:?}: the gaze was not eased at the apex ({})", factors[apex.start]);
        } else {
            // Where one gaze channel is locked, neither eye moves.
            assert!(factors[1277..1300].iter().all(|f| *f == 1.0), "eased under the lock: {:?}", &factors[1275..1282]);
        }
    }
}

#[test]
fn the_gaze_is_never_moved_to_open_a_lid_nor_where_locked() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let gaze = gaze_and_eye_columns(&take);
    let apex = FrameRange { start: 1275, end: 1279 };
    let unchanged = |out: &Animation| gaze.iter().all(|&c| out.frames.column(c) == take.frames.column(c));
    // Wider than the rig can open: the lids' channels saturate, and the gaze stays.
    let open = e.edit(&take, &req(vec![set("eyelid_left", 1275, 1279, 3.0, 2), set("eyelid_right", 1275, 1279, 3.0, 2)], Mode::Preserve)).unwrap();
    assert!(unchanged(&open), "the gaze moved to open the lids");
    // A lock on one gaze channel, or on the eyelids region, keeps the whole gaze.
    for channels in [vec!["eyeLookUpLeft".to_owned()], vec!["eyelids".to_owned()]] {
        let lock = Lock { channels: channels.clone(), range: None };
        let request = EditRequest { edits: Preset::InsertBlink.expand(apex, 0, e.rig(), take.fps), locks: vec![lock], mode: Mode::Preserve };
        assert!(unchanged(&e.edit(&take, &request).unwrap()), "gaze moved under a lock of {channels:?}");
    }
    // Looking down, a lid closed with eyeBlink = 1 passes the lower lid on the rig; easing the
    // gaze would part them again, so no lid ends more open than with the gaze kept.
    let down: Vec<usize> = (0..take.names.len()).filter(|c| take.names[*c].starts_with("EyeLookDown")).collect();
    let t = (0..take.len() - 8).max_by(|a, b| down.iter().map(|&c| take.frames[[*a, c]]).sum::<f32>().total_cmp(&down.iter().map(|&c| take.frames[[*b, c]]).sum())).unwrap();
    let shut = vec![set("eyelid_left", t, t + 4, 0.0, 2), set("eyelid_right", t, t + 4, 0.0, 2)];
    let keep = Lock { channels: vec!["eyeLookDownLeft".into()], range: None };
    let eased = e.controls(&e.edit(&take, &req(shut.clone(), Mode::Preserve)).unwrap()).unwrap();
    let kept = e.controls(&e.edit(&take, &EditRequest { edits: shut, locks: vec![keep], mode: Mode::Preserve }).unwrap()).unwrap();
    for k in ["eyelid_left", "eyelid_right"].map(|c| e.rig().index(c).unwrap()) {
        for u in t..t + 4 {
            assert!(eased.frames[[u, k]] <= kept.frames[[u, k]] + 0.005, "frame {u}: lid {} eased vs {} kept", eased.frames[[u, k]], kept.frames[[u, k]]);
        }
    }
}

#[test]
fn a_sharp_gaze_change_inside_a_closure_opens_no_met_lid() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    // Up at full for 17 frames, then down at full: the ease the raised frames need spreads onto
    // the lowered ones, whose lids were met with the gaze as it was.
    let mut sharp = head(&take, 300);
    for c in gaze_columns(&sharp) {
        let n = sharp.names[c].to_ascii_lowercase();
        for t in 60..95 {
            sharp.frames[[t, c]] = match (n.contains("up"), n.contains("down")) {
                (true, _) if t < 77 => 1.0,
                (_, true) if t >= 77 => 1.0,
                _ => 0.0,
            };
        }
    }
    let shut = vec![set("eyelid_left", 70, 84, 0.06, 0), set("eyelid_right", 70, 84, 0.06, 0)];
    let keep = Lock { channels: vec!["eyeLookDownLeft".into()], range: None };
    let eased = e.controls(&e.edit(&sharp, &req(shut.clone(), Mode::Preserve)).unwrap()).unwrap();
    let kept = e.controls(&e.edit(&sharp, &EditRequest { edits: shut, locks: vec![keep], mode: Mode::Preserve }).unwrap()).unwrap();
    for k in ["eyelid_left", "eyelid_right"].map(|c| e.rig().index(c).unwrap()) {
        for t in 70..84 {
            let (with, without) = (eased.frames[[t, k]], kept.frames[[t, k]]);
            assert!(with <= without.max(0.06) + 0.005, "frame {t}: lid {with} eased vs {without} kept");
        }
    }
}

#[test]
fn an_unreachable_closure_or_a_locked_lid_does_not_zero_the_gaze() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    // 0 cm is below what the rig's lids reach (about 0.04): the gaze eases as far as helps.
    let out = e.edit(&take, &req(vec![set("eyelid_left", 500, 800, 0.0, 0), set("eyelid_right", 500, 800, 0.0, 0)], Mode::Preserve)).unwrap();
    let zeroed = (500..800).filter(|&t| gaze_columns(&take).iter().any(|&c| take.frames[[t, c]] > 0.05 && out.frames[[t, c]] == 0.0)).count();
    assert_eq!(zeroed, 0, "the gaze was zeroed on {zeroed} of 300 frames");
    // A lid whose blink is locked cannot close: the gaze serves only the other lid.
    let apex = FrameRange { start: 1275, end: 1279 };
    let blink = Preset::InsertBlink.expand(apex, 0, e.rig(), take.fps);
    let right_only = e.edit(&take, &req(blink[1..].to_vec(), Mode::Preserve)).unwrap();
    let lock = Lock { channels: vec!["eyeBlinkLeft".into()], range: None };
    let locked = e.edit(&take, &EditRequest { edits: blink, locks: vec![lock], mode: Mode::Preserve }).unwrap();
    for t in apex.start..apex.end {
        let (alone, with_lock) = (gaze_factor(&take, &right_only, t), gaze_factor(&take, &locked, t));
        assert!((alone - with_lock).abs() <= 1.0 / 32.0, "frame {t}: gaze ×{with_lock} with the left blink locked, ×{alone} for the right lid alone");
    }
    assert!(closed_fraction(&e, &locked, "eyelid_right", (apex.start, apex.end), e.bundle().closure.eyelid_threshold_cm) >= 1.0);
}

#[test]
fn a_take_with_part_of_the_gaze_eases_what_it_has() {
    let Some(e) = default_engine() else { return };
    let Some(take) = testutil::real_take("alexdjulin/apfel.csv") else { return };
    let keep: Vec<usize> = (0..take.names.len()).filter(|c| !take.names[*c].starts_with("EyeLook") || take.names[*c].starts_with("EyeLookUp")).collect();
    let names = keep.iter().map(|&c| take.names[c].clone()).collect();
    let part = Animation { names, frames: take.frames.select(ndarray::Axis(1), &keep), ..take.clone() };
    let apex = FrameRange { start: 1275, end: 1279 };
    let out = e.edit(&part, &req(Preset::InsertBlink.expand(apex, 0, e.rig(), part.fps), Mode::Preserve)).unwrap();
    for lid in ["eyelid_left", "eyelid_right"] {
        assert!(closed_fraction(&e, &out, lid, (apex.start, apex.end), e.bundle().closure.eyelid_threshold_cm) >= 1.0, "{lid} left open");
    }
}

#[test]
fn tiny_and_odd_animations_do_not_panic() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Engine>();
    assert_send_sync::<crate::pipeline::EditSession>();
    let e = synthetic_engine();
    for (t, fps) in [(1usize, 30.0), (3, 30.0), (5, 1.0), (40, 1000.0), (9, 24.0)] {
        let a = wave_animation(t, fps);
        let edits = vec![set("lips_inner_vertical", 0, t, 0.05, 100), set("eyelid_right", t - 1, t, 0.0, 0)];
        for mode in [Mode::Preserve, Mode::Regenerate] {
            let out = e.edit(&a, &req(edits.clone(), mode)).unwrap();
            assert_eq!(out.frames.dim(), a.frames.dim());
        }
        assert_eq!(e.clean(&a, 0.5).unwrap().frames.dim(), a.frames.dim());
        let mut s = crate::pipeline::EditSession::open(e.clone(), a.clone()).unwrap();
        s.stage(&req(edits, Mode::Preserve)).unwrap();
        let windows = s.compute(1).unwrap();
        assert!(windows.iter().all(|w| w.end - w.start == 1));
    }
}

#[test]
fn frame_times_that_would_make_millions_of_model_frames_are_refused() {
    let e = synthetic_engine();
    for fps in [1e-9, 1e-300] {
        let a = Animation { fps, ..wave_animation(2, 30.0) };
        assert_invalid(e.edit(&a, &req(vec![], Mode::Preserve)), "fps");
        assert_invalid(e.clean(&a, 1.0), "fps");
        assert!(matches!(crate::pipeline::EditSession::open(e.clone(), a.clone()), Err(PipelineError::Invalid { field, .. }) if field == "fps"));
        assert_invalid(e.controls(&a), "fps");
        let curves = ControlCurves { fps, ..e.controls(&wave_animation(2, 30.0)).unwrap() };
        assert_invalid(e.synthesize(&curves), "fps");
    }
    // An eighth of the model's rate is accepted at any length.
    let slow = wave_animation(400, e.bundle().fps / 8.0);
    assert_eq!(e.clean(&slow, 1.0).unwrap().frames.dim(), slow.frames.dim());
    // A take that is mostly tracking lost: its lost rows count, so the gap is accepted.
    let mut gappy = wave_animation(4, 60.0);
    gappy.timecodes = Some(["00:00:00:00.000", "00:00:00:01.000", "00:15:00:00.000", "00:15:00:01.000"].map(String::from).to_vec());
    // Lost rows stamped as Live Link Face does, one per capture frame, between the frames.
    let stamp = |secs: usize, ff: usize| format!("00:{:02}:{:02}:{ff:02}.000", secs / 60, secs % 60);
    gappy.lost = (2..53_990).map(|f| crate::pipeline::LostRow { before: 2, timecode: stamp(f / 60, f % 60) }).collect();
    assert_eq!(e.clean(&gappy, 1.0).unwrap().frames.dim(), gappy.frames.dim());
    gappy.lost.clear();
    assert_invalid(e.clean(&gappy, 1.0), "timecodes");
    // Lost rows spread apart do not buy the slow-take allowance: 1990 of them over ten minutes
    // (one per 0.3 s, where Live Link Face writes one per capture frame) are refused.
    let mut spread = wave_animation(4, 60.0);
    spread.timecodes = Some(["00:00:00:00.000", "00:00:00:01.000", "00:10:00:00.000", "00:10:00:01.000"].map(String::from).to_vec());
    spread.lost = (0..1990).map(|i| crate::pipeline::LostRow { before: 2, timecode: stamp(1 + i * 3 / 10, i * 3 % 10 * 6) }).collect();
    assert_invalid(e.clean(&spread, 1.0), "timecodes");
    // A timecode jump of an hour in four frames.
    let mut a = wave_animation(4, 60.0);
    a.timecodes = Some(["00:00:00:00.000", "00:00:00:01.000", "00:00:00:02.000", "01:00:00:00.000"].map(String::from).to_vec());
    assert_invalid(e.clean(&a, 1.0), "timecodes");
}

#[test]
fn a_frame_held_beside_an_edit_does_not_pop() {
    // Beside a mouth opened at once (testset, ramp 0), the hold's projection once met a
    // frame's curves with both cheekSquint channels pushed to 1 (frame 946 beside 950..970,
    // 925 beside 900..920), a one-frame flash. Beside an opening every 50 frames, no channel
    // may step from one frame to the next by more than 0.08 more than on the input: 0.046 at
    // most now, at least 0.056 with the networks' spread unheld, 1.0 before.
    let Some(e) = default_engine() else { return };
    let Some(a) = testutil::real_take("neurosync-trainer/testset.csv") else { return };
    for start in (100..a.len() - 100).step_by(50) {
        let range = FrameRange { start, end: start + 20 };
        let edits = Preset::OpenMouth { value: 2.0 }.expand(range, 0, e.rig(), a.fps);
        let out = e.edit(&a, &req(edits, Mode::Preserve)).unwrap();
        let beside = (1..a.len()).filter(|t| *t < start || *t > range.end);
        let step = |f: &Array2<f32>, t: usize, c: usize| f[[t, c]] - f[[t - 1, c]];
        let (jump, t, c) = beside
            .flat_map(|t| (0..a.names.len()).map(move |c| (t, c)))
            .map(|(t, c)| ((step(&out.frames, t, c) - step(&a.frames, t, c)).abs(), t, c))
            .fold((0.0f32, 0, 0), |m, x| if x.0 > m.0 { x } else { m });
        assert!(jump <= 0.08, "{} stepped {jump} more than on the input at frame {t} (edit at {start})", a.names[c]);
    }
}

#[test]
fn strong_mouth_edits_put_no_one_frame_pop_on_their_frames() {
    // A reviewer's finds: a channel the edit does not aim at left both its neighbours for one
    // frame, by up to 0.74 (cheekPuff 0.46 → 1.0 → 0.33 inside a mouth opened to 4.5 cm;
    // mouthPress 0.04 → 0.82 → 0.08 in a closed one; the dimples in a strong smile). On the
    // edited frames and a frame either side, no channel may pop more than 0.35 above the
    // input's pop there (a pop: the smaller of its two steps, when both go the same way): a
    // hold moves no mouth weight more than 0.3 (`MOUTH_HOLD_REACH`). Measured 0.104, 0.156,
    // 0.300 and 0.062 on these four; before the bound and the distances-first projection
    // 0.54 to 0.74.
    let Some(e) = default_engine() else { return };
    let cases = [
        ("alexdjulin/S07-001.csv", Preset::OpenMouth { value: 4.5 }, 660, 0),
        ("alexdjulin/S07-001.csv", Preset::CloseMouth, 420, 0),
        ("alexdjulin/S07-001.csv", Preset::CloseMouth, 420, 8),
        ("neurosync-trainer/testset.csv", Preset::Smile { amount: 1.0 }, 400, 4),
    ];
    for (take, preset, start, ramp) in cases {
        let Some(a) = testutil::real_take(take) else { return };
        let range = FrameRange { start, end: start + 20 };
        let out = e.edit(&a, &req(preset.expand(range, ramp, e.rig(), a.fps), Mode::Preserve)).unwrap();
        let pop = |f: &Array2<f32>, t: usize, c: usize| {
            let (before, after) = (f[[t, c]] - f[[t - 1, c]], f[[t, c]] - f[[t + 1, c]]);
            if before * after > 0.0 { before.abs().min(after.abs()) } else { 0.0 }
        };
        let (excess, t, c) = (start - ramp - 1..range.end + ramp + 1)
            .flat_map(|t| (0..a.names.len()).map(move |c| (t, c)))
            .map(|(t, c)| (pop(&out.frames, t, c) - pop(&a.frames, t, c), t, c))
            .fold((0.0f32, 0, 0), |m, x| if x.0 > m.0 { x } else { m });
        assert!(excess <= 0.35, "{take} {preset:?} ramp {ramp}: {} popped {excess} more than on the input at frame {t}", a.names[c]);
    }
}

#[test]
fn an_upper_lip_edit_keeps_a_nearly_shut_mouth_shut() {
    // A reviewer's find: the upper lip's protrusion offset by -0.4 cm over 400..440 of testset
    // (ramp 3) held the lip gap near its value (0.37 cm against 0.29–0.32 on the input) but
    // for three frames, 408–410, where the hold found no step and the gap opened to 0.77.
    // The held gap may not step from one frame to the next by more than 0.1 cm more than on
    // the input anywhere in the edit.
    let Some(e) = default_engine() else { return };
    let Some(a) = testutil::real_take("neurosync-trainer/testset.csv") else { return };
    let edit = Edit { control: "upper_lip_protrusion".into(), range: FrameRange { start: 400, end: 440 }, op: EditOp::Offset(-0.4), ramp: 3 };
    let out = e.edit(&a, &req(vec![edit], Mode::Preserve)).unwrap();
    let gap = e.rig().index("lips_inner_vertical").unwrap();
    let (before, after) = (e.controls(&a).unwrap().frames, e.controls(&out).unwrap().frames);
    let step = |f: &Array2<f32>, t: usize| f[[t, gap]] - f[[t - 1, gap]];
    let (jump, t) = (397..444).map(|t| ((step(&after, t) - step(&before, t)).abs(), t)).fold((0.0f32, 0), |m, x| if x.0 > m.0 { x } else { m });
    assert!(jump <= 0.1, "the lip gap stepped {jump} cm more than on the input at frame {t}");
}
