//! `EditSession`: the incremental state of one WebSocket editing session.
//!
//! `stage` applies edits to the session's curves (cheap, no inference) and remembers which
//! frames changed; `compute` re-runs only the clusters of edited frames that those changes touch
//! (a new cluster on a window of its frames plus the receptive field, aligned to the padding
//! multiple; an existing one only within the changes' reach, see `engine`'s "Incremental
//! updates") and returns only the frames whose weights changed. It shares `EditState` with
//! `Engine::edit`, so a session's animation is what a one-shot edit with all its edits would give.

use ndarray::{s, Array2};

use super::anim::{Animation, ControlCurves};
use super::edit::{EditRequest, Lock};
use super::engine::{Dirty, EditState, Engine, PipelineError};

/// Changed frames `start..end` (caller frames), their weights in the animation's names order.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameWindow {
    pub start: usize,
    pub end: usize,
    /// `(end - start, C)`.
    pub weights: Array2<f32>,
}

/// One editing session on one animation.
#[derive(Debug, Clone)]
pub struct EditSession {
    state: EditState,
    original: ControlCurves,
    edited: ControlCurves,
    /// Changes staged since the last `compute`.
    pending: Option<Dirty>,
    /// The locks of the last request staged.
    locks: Vec<Lock>,
}

impl EditSession {
    /// Validates `anim` and measures its controls; no inference yet.
    pub fn open(engine: Engine, anim: Animation) -> Result<EditSession, PipelineError> {
        let state = EditState::new(engine.clone(), &anim)?;
        let original = ControlCurves { fps: anim.fps, names: engine.rig().ids().to_vec(), frames: state.prep.original.clone(), timecodes: anim.timecodes.clone() };
        Ok(EditSession { edited: original.clone(), original, state, pending: None, locks: Vec::new() })
    }

    /// The engine the session runs on.
    pub fn engine(&self) -> &Engine {
        &self.state.engine
    }

    /// Original control curves, caller's rate.
    pub fn controls(&self) -> &ControlCurves {
        &self.original
    }

    /// The session's locks (those of the last request staged).
    pub fn locks(&self) -> &[Lock] {
        &self.locks
    }

    /// Current edited control curves, caller's rate.
    pub fn edited_controls(&self) -> &ControlCurves {
        &self.edited
    }

    /// Validates `req` and applies its edits to the session's edited control curves (cheap, no
    /// inference); marks the touched frames dirty. Edits are cumulative: each one acts on the
    /// current curves. On error nothing changes. A request's locks become the session's (none
    /// clears them: a caller keeping them sends [`Self::locks`] again); so does its mode.
    pub fn stage(&mut self, req: &EditRequest) -> Result<(), PipelineError> {
        let dirty = self.state.stage(req)?;
        self.locks.clone_from(&req.locks);
        self.edited.frames.assign(&self.state.edited);
        self.pending = Some(match self.pending.take() {
            None => dirty,
            Some(mut prev) => {
                prev.all |= dirty.all;
                for (p, d) in prev.frames.iter_mut().zip(&dirty.frames) {
                    p.iter_mut().zip(d).for_each(|(a, b)| *a |= *b);
                }
                prev
            }
        });
        Ok(())
    }

    /// Recomputes only the dirty frames plus the receptive field (aligned to the padding
    /// multiple) and returns only the frames whose weights changed, split into windows of at
    /// most `window_frames` (0 = unbounded), in time order. Folding = several `stage` calls,
    /// then one `compute`.
    pub fn compute(&mut self, window_frames: usize) -> Result<Vec<FrameWindow>, PipelineError> {
        let Some(dirty) = self.pending.take() else { return Ok(Vec::new()) };
        let changed = match self.state.update(Some(&dirty)) {
            Ok(c) => c,
            Err(e) => {
                // Leave the session consistent: the next compute redoes everything.
                self.pending = Some(Dirty { frames: dirty.frames, all: true });
                return Err(e);
            }
        };
        Ok(self.windows(&changed, window_frames))
    }

    /// Current edited animation.
    pub fn animation(&self) -> &Animation {
        &self.state.output
    }

    /// How many frame projections the last [`Self::compute`] ran, the costliest part of a
    /// step: onto the edited controls on the frames edited since, those new to a cluster, and
    /// those whose networks' output moved enough to change the projection's start (see
    /// `engine`, "Incremental updates"), and in preserve mode the holds of the frames beside
    /// the edits alike; a frame re-projected for its gaze counts twice.
    pub fn projections(&self) -> usize {
        self.state.projections
    }

    fn windows(&self, changed: &[usize], max: usize) -> Vec<FrameWindow> {
        let max = if max == 0 { usize::MAX } else { max };
        let mut out = Vec::new();
        let mut i = 0;
        while i < changed.len() {
            let start = changed[i];
            let mut end = start + 1;
            while i + 1 < changed.len() && changed[i + 1] == end && end - start < max {
                i += 1;
                end += 1;
            }
            i += 1;
            let weights = self.state.output.frames.slice(s![start..end, ..]).to_owned();
            out.push(FrameWindow { start, end, weights });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::Arc;

    use super::*;
    use crate::pipeline::edit::{Edit, EditOp, FrameRange, Lock, Mode, Preset, SetValue};
    use crate::pipeline::engine::tests::{synthetic_engine, wave_animation};

    fn set(control: &str, start: usize, end: usize, v: f32) -> Edit {
        Edit { control: control.into(), range: FrameRange { start, end }, op: EditOp::Set(SetValue::Constant(v)), ramp: 2 }
    }

    fn req(edits: Vec<Edit>) -> EditRequest {
        EditRequest { edits, ..Default::default() }
    }

    fn check_session_equals_full(engine: &Engine, anim: &Animation, steps: &[Vec<Edit>], mode: Mode) {
        let mut session = EditSession::open(engine.clone(), anim.clone()).unwrap();
        let mut all = Vec::new();
        for step in steps {
            let before = session.animation().clone();
            session.stage(&EditRequest { edits: step.clone(), locks: vec![], mode }).unwrap();
            let windows = session.compute(16).unwrap();
            all.extend(step.iter().cloned());
            let full = engine.edit(anim, &EditRequest { edits: all.clone(), locks: vec![], mode }).unwrap();
            // Bit for bit: clusters are recomputed on the same windows, and a cluster updated in
            // place splices sub-window runs that reproduce the whole window's output exactly.
            let differ = full.frames.iter().zip(session.animation().frames.iter()).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
            assert_eq!(differ, 0, "session differs from full recompute in {differ} cells");
            // Windows cover exactly the changed frames, none longer than 16.
            let mut covered = vec![false; anim.len()];
            for w in &windows {
                assert!(w.end - w.start <= 16 && w.weights.nrows() == w.end - w.start);
                (w.start..w.end).for_each(|t| covered[t] = true);
            }
            for (t, c) in covered.iter().enumerate() {
                let changed = before.frames.row(t) != session.animation().frames.row(t);
                assert_eq!(*c, changed, "frame {t}");
            }
        }
    }

    #[test]
    fn a_request_without_locks_clears_the_sessions() {
        let engine = synthetic_engine();
        let anim = wave_animation(200, 30.0);
        let jaw = anim.names.iter().position(|n| n == "JawOpen").unwrap();
        let lock = Lock { channels: vec!["jawOpen".into()], range: Some(FrameRange { start: 40, end: 60 }) };
        let mut session = EditSession::open(engine, anim.clone()).unwrap();
        session.stage(&EditRequest { edits: vec![set("lips_inner_vertical", 40, 60, 1.5)], locks: vec![lock.clone()], mode: Mode::Preserve }).unwrap();
        session.compute(0).unwrap();
        assert_eq!(session.locks(), [lock]);
        assert_eq!(session.animation().frames.slice(s![40..60, jaw]), anim.frames.slice(s![40..60, jaw]), "locked");
        session.stage(&req(vec![set("lips_inner_vertical", 40, 60, 0.05)])).unwrap();
        session.compute(0).unwrap();
        assert!(session.locks().is_empty());
        assert_ne!(session.animation().frames.slice(s![40..60, jaw]), anim.frames.slice(s![40..60, jaw]), "free again");
    }

    #[test]
    fn incremental_session_matches_full_recompute_synthetic() {
        let engine = synthetic_engine();
        let anim = wave_animation(300, 30.0);
        let steps = vec![
            vec![set("lips_inner_vertical", 40, 60, 0.05)],
            vec![set("eyelid_left", 200, 204, 0.03)],
            vec![set("lips_inner_vertical", 50, 70, 1.5), set("brow_inner_left", 100, 110, 0.9)],
            vec![set("lips_inner_vertical", 80, 90, 0.2)],
        ];
        check_session_equals_full(&engine, &anim, &steps, Mode::Preserve);
        check_session_equals_full(&engine, &anim, &steps, Mode::Regenerate);
        // At another rate than the model's.
        check_session_equals_full(&engine, &wave_animation(500, 59.94), &steps, Mode::Preserve);
        // A long cluster edited inside, grown at its end and merged with another, at a caller
        // rate below the model's (each caller frame feeds model frames further away).
        let mut long = vec![scaled_end_to_end(300), vec![set("lips_inner_vertical", 100, 116, 1.9)]];
        long.extend((0..6).map(|i| vec![set("lips_inner_vertical", 330 + 5 * i, 346 + 5 * i, 0.1)]));
        long.push(vec![set("lips_inner_vertical", 420, 436, 0.3)]);
        long.push(vec![set("lips_inner_vertical", 360, 420, 1.2)]);
        for mode in [Mode::Preserve, Mode::Regenerate] {
            check_session_equals_full(&engine, &wave_animation(480, 24.0), &long, mode);
        }
    }

    #[test]
    fn a_cluster_shrunk_by_reverted_frames_matches_full_recompute() {
        // Frames set back to their original values leave the cluster, which shrinks: its window's
        // new edge frames are fed by those reverted frames (at 24 fps, one caller frame feeds
        // model frames 1.25 apart), so they must count as edited since.
        let engine = synthetic_engine();
        for fps in [24.0, 30.0, 59.94] {
            let anim = wave_animation(400, fps);
            let session = EditSession::open(engine.clone(), anim.clone()).unwrap();
            let k = engine.rig().index("lips_inner_vertical").unwrap();
            let revert = |a: usize, b: usize| Edit {
                control: "lips_inner_vertical".into(),
                range: FrameRange { start: a, end: b },
                op: EditOp::Set(SetValue::PerFrame((a..b).map(|t| session.controls().frames[[t, k]]).collect())),
                ramp: 0,
            };
            let steps: Vec<Vec<Edit>> = (0..8)
                .map(|i| vec![set("lips_inner_vertical", 100, 180, 1.5)].into_iter().chain((i > 0).then(|| revert(180 - 4 * i, 180))).collect())
                .collect();
            check_session_equals_full(&engine, &anim, &steps, Mode::Preserve);
        }
    }

    #[test]
    fn staging_errors_change_nothing_and_folding_works() {
        let engine = synthetic_engine();
        let anim = wave_animation(120, 30.0);
        let mut session = EditSession::open(engine, anim.clone()).unwrap();
        let bad = req(vec![set("lips_inner_vertical", 10, 20, 0.1), set("lips_inner_vertical", 10, 500, 0.1)]);
        assert!(session.stage(&bad).is_err());
        assert_eq!(session.edited_controls(), session.controls());
        session.stage(&req(vec![set("lips_inner_vertical", 10, 20, 0.1)])).unwrap();
        session.stage(&req(vec![set("lips_inner_vertical", 30, 40, 0.1)])).unwrap();
        let windows = session.compute(0).unwrap();
        assert!(windows.iter().any(|w| w.start <= 15 && w.end > 15));
        assert!(windows.iter().any(|w| w.start <= 35 && w.end > 35));
        assert!(session.compute(0).unwrap().is_empty());
    }

    /// One edit changing a take of `len` frames end to end: a single cluster spans it.
    fn scaled_end_to_end(len: usize) -> Vec<Edit> {
        vec![Edit { control: "lips_inner_vertical".into(), range: FrameRange { start: 0, end: len }, op: EditOp::Scale(1.3), ramp: 0 }]
    }

    /// A synthetic engine whose networks count the frames they run, and a 1800-frame take.
    fn counting_engine() -> (Engine, Arc<AtomicUsize>, Animation) {
        let bundle = crate::pipeline::testutil::synthetic_bundle();
        let frames = Arc::new(AtomicUsize::new(0));
        let models = crate::pipeline::testutil::counting_models(&bundle, frames.clone());
        let engine = Engine::new(Arc::new(bundle), Arc::new(models)).unwrap();
        (engine, frames, wave_animation(1800, 30.0))
    }

    /// Stages `edits`, computes, and returns the network frames that took.
    fn frames_run(session: &mut EditSession, frames: &AtomicUsize, edits: Vec<Edit>) -> usize {
        frames.store(0, Ordering::SeqCst);
        session.stage(&req(edits)).unwrap();
        session.compute(0).unwrap();
        frames.load(Ordering::SeqCst)
    }

    #[test]
    fn an_edit_inside_a_long_cluster_recomputes_only_its_reach() {
        let (engine, frames, anim) = counting_engine();
        let mut session = EditSession::open(engine.clone(), anim.clone()).unwrap();
        // A closure the networks miss by more than the re-run threshold makes every later
        // update of the cluster run both passes.
        let mut all = scaled_end_to_end(1800);
        all.push(set("lips_inner_vertical", 900, 916, 0.1));
        let ran = frames_run(&mut session, &frames, all.clone());
        assert!(ran >= 3 * 1800, "the first update runs the whole take: baseline, edited, corrected");
        for edit in [set("lips_inner_vertical", 950, 966, 1.8), set("lips_inner_vertical", 3, 19, 1.6), set("lips_inner_vertical", 1780, 1800, 0.4)] {
            let ran = frames_run(&mut session, &frames, vec![edit.clone()]);
            // Two passes (edited, corrected) over edit ± 3 receptive fields, aligned to the
            // padding multiple: nowhere near the 1800-frame cluster.
            let reach = 2 * (20 + 6 * crate::pipeline::testutil::SYNTH_RF + 2 * 8);
            assert!(ran > 0 && ran <= reach, "a 16-frame edit ran {ran} frames (reach {reach})");
            all.push(edit);
            let full = engine.edit(&anim, &req(all.clone())).unwrap();
            assert_eq!(full, *session.animation(), "session differs from the one-shot edit");
        }
    }

    #[test]
    fn a_drag_that_grows_its_cluster_recomputes_only_the_growing_end() {
        let (engine, frames, anim) = counting_engine();
        let mut session = EditSession::open(engine.clone(), anim.clone()).unwrap();
        let mut all = Vec::new();
        // The load generator's drag: 16 frames, 3 frames further each step, one growing cluster.
        for i in 0..120 {
            let edit = set("lips_inner_vertical", 3 * i, 3 * i + 16, 0.2 + 0.01 * (i % 50) as f32);
            let ran = frames_run(&mut session, &frames, vec![edit.clone()]);
            all.push(edit);
            // Baseline, edited and corrected passes near the cluster's growing end only (the
            // cluster reaches 376 frames).
            let reach = 3 * (20 + 6 * crate::pipeline::testutil::SYNTH_RF + 2 * 8);
            assert!(ran <= reach, "step {i} ran {ran} frames (reach {reach})");
        }
        let full = engine.edit(&anim, &req(all)).unwrap();
        assert_eq!(full, *session.animation(), "session differs from the one-shot edit");
    }

    /// The committed bundle's engine and the first `n` frames of a real take, when both exist.
    fn real_engine_and_take(n: usize) -> Option<(Engine, Animation)> {
        let engine = crate::pipeline::engine::tests::default_engine()?;
        let anim = crate::pipeline::testutil::real_take("alexdjulin/apfel.csv")?;
        Some((engine, crate::pipeline::engine::tests::head(&anim, n)))
    }

    #[test]
    fn real_bundle_long_cluster_session_matches_full_recompute() {
        let Some((engine, anim)) = real_engine_and_take(1500) else { return };
        let steps = vec![
            scaled_end_to_end(anim.len()),
            vec![set("lips_inner_vertical", 700, 716, 0.05)],
            vec![set("lips_inner_vertical", 1400, 1416, 1.0), set("lips_inner_vertical", 60, 70, 0.8)],
            vec![set("lips_inner_vertical", 705, 712, 0.6)],
        ];
        check_session_equals_full(&engine, &anim, &steps, Mode::Preserve);
        check_session_equals_full(&engine, &anim, &steps, Mode::Regenerate);
        // A drag growing a cluster at its end, and an edit merging it with another.
        let mut steps: Vec<Vec<Edit>> = (0..12).map(|i| vec![set("lips_inner_vertical", 200 + 9 * i, 216 + 9 * i, 0.1 + 0.1 * i as f32)]).collect();
        steps.push(vec![set("lips_inner_vertical", 1300, 1316, 0.2)]);
        steps.push(vec![set("lips_inner_vertical", 330, 1300, 0.5)]);
        check_session_equals_full(&engine, &anim, &steps, Mode::Preserve);
        check_session_equals_full(&engine, &anim, &steps, Mode::Regenerate);
    }

    #[test]
    fn a_drag_step_projects_only_the_frames_whose_start_moved() {
        // Every frame edited (a scale end to end), then a 16-frame drag step in the middle: the
        // networks' output moves across two receptive fields each side (both passes), 400
        // frames at 30 fps, but far from the edit by less than a projection's start resolves.
        let Some((engine, anim)) = real_engine_and_take(900) else { return };
        let mut session = EditSession::open(engine.clone(), anim.clone()).unwrap();
        let mut all = scaled_end_to_end(anim.len());
        session.stage(&req(all.clone())).unwrap();
        session.compute(0).unwrap();
        // Every frame is a target of the lower face alone, and no gaze is eased.
        assert_eq!(session.projections(), anim.len(), "the first update projects every frame once");
        for (i, start) in [440, 443, 446].into_iter().enumerate() {
            let edit = set("lips_inner_vertical", start, start + 16, 0.3 + 0.2 * i as f32);
            session.stage(&req(vec![edit.clone()])).unwrap();
            session.compute(0).unwrap();
            let projected = session.projections();
            assert!((20..=200).contains(&projected), "step {i} projected {projected} frames");
            all.push(edit);
            let full = engine.edit(&anim, &req(all.clone())).unwrap();
            assert_eq!(full, *session.animation(), "session differs from the one-shot edit");
        }
    }

    #[test]
    fn random_sessions_match_the_one_shot_edit_after_every_step() {
        // Edits of every kind on every region, overlapping and apart, locks and modes switched:
        // whatever a session carries (passes, misses, projections, gaze factors), its
        // animation after each step is the one-shot edit of everything staged so far.
        let Some((engine, anim)) = real_engine_and_take(600) else { return };
        let rig = engine.rig();
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move |n: usize| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed % n as u64) as usize
        };
        let mut session = EditSession::open(engine.clone(), anim.clone()).unwrap();
        let (mut all, mut locks, mut mode) = (Vec::new(), Vec::new(), Mode::Preserve);
        for step in 0..40 {
            let start = next(anim.len() - 40);
            let range = FrameRange { start, end: start + 1 + next(36) };
            let (k, ramp) = (next(rig.ids().len()), next(7));
            let [lo, hi] = rig.typical_range(k);
            let value = lo + (hi - lo) * next(101) as f32 / 100.0;
            let edits = match next(8) {
                0 => vec![Edit { control: rig.ids()[k].clone(), range, op: EditOp::Offset(value - rig.neutral(k)), ramp }],
                1 => vec![Edit { control: rig.ids()[k].clone(), range, op: EditOp::Scale(0.5 + next(3) as f32 * 0.4), ramp }],
                2 => vec![Edit { control: rig.ids()[k].clone(), range, op: EditOp::Smooth { radius: 1 + next(4) }, ramp }],
                3 => Preset::CloseMouth.expand(range, ramp, rig, anim.fps),
                4 => Preset::InsertBlink.expand(range, 0, rig, anim.fps),
                5 => Preset::Smile { amount: 0.3 }.expand(range, ramp, rig, anim.fps),
                _ => vec![set(&rig.ids()[k], range.start, range.end, value)],
            };
            if next(6) == 0 {
                let channels = [vec!["jawOpen".to_owned()], vec!["eyelids".to_owned()], vec![]][next(3)].clone();
                locks = vec![Lock { channels, range: Some(FrameRange { start: start / 2, end: start / 2 + 30 }) }];
            } else if next(6) == 0 {
                locks.clear();
            }
            if next(8) == 0 {
                mode = if mode == Mode::Preserve { Mode::Regenerate } else { Mode::Preserve };
            }
            session.stage(&EditRequest { edits: edits.clone(), locks: locks.clone(), mode }).unwrap();
            session.compute(64).unwrap();
            all.extend(edits);
            let full = engine.edit(&anim, &EditRequest { edits: all.clone(), locks: locks.clone(), mode }).unwrap();
            let differ = full.frames.iter().zip(session.animation().frames.iter()).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
            assert_eq!(differ, 0, "step {step}: the session differs from the one-shot edit in {differ} cells");
        }
    }

    #[test]
    fn real_bundle_session_matches_full_recompute() {
        let Some((engine, anim)) = real_engine_and_take(400) else { return };
        let steps = vec![
            vec![set("lips_inner_vertical", 100, 130, 0.05)],
            vec![set("eyelid_left", 250, 253, 0.03), set("eyelid_right", 250, 253, 0.03)],
            vec![set("lips_inner_vertical", 120, 160, 1.2)],
        ];
        check_session_equals_full(&engine, &anim, &steps, Mode::Preserve);
    }

    #[test]
    fn a_session_easing_the_gaze_matches_full_recompute() {
        // The take looks up around frame 1275: closing the lids there eases the gaze, over a
        // ramp that couples neighbouring frames, so carried frames must keep their factors.
        let Some((engine, anim)) = real_engine_and_take(1400) else { return };
        let blink = |start: usize| Preset::InsertBlink.expand(FrameRange { start, end: start + 4 }, 0, engine.rig(), anim.fps);
        let mut steps: Vec<Vec<Edit>> = (0..6).map(|i| blink(1262 + 3 * i)).collect();
        steps.push(vec![set("eyelid_left", 1270, 1290, 0.4)]);
        steps.push(vec![set("eyelid_right", 1283, 1286, 0.0), set("lips_inner_vertical", 1200, 1210, 0.1)]);
        check_session_equals_full(&engine, &anim, &steps, Mode::Preserve);
        check_session_equals_full(&engine, &anim, &steps, Mode::Regenerate);
        let out = engine.edit(&anim, &EditRequest { edits: steps.concat(), ..Default::default() }).unwrap();
        let gaze = crate::pipeline::engine::tests::gaze_columns(&anim);
        assert!(gaze.into_iter().any(|c| out.frames.column(c) != anim.frames.column(c)), "no step eased the gaze");
    }
}
