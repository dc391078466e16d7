//! `Engine`: the pipeline's entry points (controls, edit, clean, synthesize) and `PipelineError`.
//!
//! # Edit
//! Edits act on the control curves at the caller's rate. For each region, the frames whose input
//! controls changed are grouped into *clusters* far enough apart (more than twice the receptive
//! field) that their effects never overlap. Each cluster runs the region network on a window
//! around it (start aligned to the padding multiple, so the pooling grid matches a whole-sequence
//! run) for the edited and the original curves; `delta = f(edited) − f(original)` is kept on the
//! frames within the receptive field, resampled to the caller's frames and composed:
//! - preserve: `input + delta`, so detail the networks cannot reproduce survives (every row of
//!   the cluster the projection's start, rounded, then held on the curves: see below);
//! - regenerate: `f(original) + delta`, i.e. the networks' output for the edited curves (on an
//!   edited frame the projection's start: rounded to `START_STEP`, see `round_starts`).
//!
//! Frames outside every cluster's reach are copied from the input, bit for bit.
//!
//! # Fidelity correction
//! The networks may undershoot an edit (a closed mouth that stays slightly open). Each cluster
//! measures the controls of its composed output on the edited frames and moves its input curves
//! by the remaining error, re-running the network once when some frame misses by more than
//! `CORRECTION_RERUN_CM`. Where the networks still cannot reach the target (a small or briefly
//! trained model saturates), the region's output weights on that frame are moved the least that
//! makes the rig measure the target (Gauss-Newton on the landmark gaps, weights kept in [0, 1],
//! locks respected). Where even that leaves a lid open (the rig's lids follow the gaze), the
//! gaze (the region's conditioning channels, with the eye rotations) is scaled toward straight
//! ahead as well, the least that closes it, eased in and out over the edit's ramp. The region's
//! controls an edit does not edit are held at their values, softly. In preserve mode the frames
//! of a cluster that no edit targets are held on their curves as well: the networks spread an
//! edit across their receptive field (beside a closed mouth the lip gap moved up to 1.29 cm over
//! the real takes), so where that moves a control, the region's channels are projected back
//! onto the curves, which the input's weights meet. These steps touch only the cluster's
//! frames, so the locality above still holds.
//!
//! # Incremental updates
//! A session's edit that falls inside an existing cluster (same window) does not recompute the
//! cluster: each network pass is re-run only on a sub-window around the frames whose input
//! changed and spliced in, misses are redone only on the frames those passes changed, the
//! projection only on the frames edited since, those new to the cluster and those whose start
//! (the networks' delta, rounded: `round_starts`) changed, and everything else is carried
//! over (`Passes`). The result is bit for bit the full recomputation, so a session still
//! equals a one-shot edit. The cost is that of the edit's reach (edit ± 2 receptive fields of
//! output when the re-run fires), not of the cluster; only a change of the re-run's trigger
//! (the worst miss over the cluster crossing the threshold) recomputes the whole second pass.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use ndarray::{s, Array2, ArrayView1, ArrayView2, Axis};

use super::anim::{validate_fps, Animation, ControlCurves};
use super::controls::ControlRig;
use super::edit::{self, EditRequest, Lock, Mode};
use super::project::{Projector, HOLD_REACH_WHOLE, TOLERANCE_CM};
use super::livelink::CAPTURE_COLUMNS;
use super::names::{canonical_index, ChannelMap};
use super::resample::{Timeline, MAX_EXTRA_MODEL_FRAMES, MAX_UPSAMPLING, MODEL_FRAMES_PER_LOST_ROW};
use crate::bundle::Bundle;
use crate::runtime::{Models, RuntimeError};

/// Re-run the network with corrected inputs only when it misses a target by more than this
/// (cm); smaller misses are left to the projection, which costs no inference.
const CORRECTION_RERUN_CM: f32 = 0.2;
/// Largest accepted magnitude of a blendshape weight (nominally in [0, 1]).
pub const MAX_WEIGHT: f32 = 100.0;
/// Passes of a synthesis, each region corrected on the face the pass before made
/// ([`EditState::synthesize`]). Over the real takes (the bench's `synth-fidelity`), three
/// instead of one took `upper_lip_protrusion`'s mean miss of its curve from 0.042 to 0.002 cm
/// and the lids' from 0.027 to 0.002, for 2.6 times the work.
const SYNTHESIS_PASSES: usize = 3;
/// Most cached f(original) windows per edit state.
const BASELINE_CACHE: usize = 64;
/// The region whose holds are bounded ([`EditState::hold_the_others`]): the mouth's.
const MOUTH_REGION: &str = "lower_face";
/// How far a hold may move one of the mouth region's weights from where the frame's
/// projection left it: measured with `-- pops` and `-- coupling` (BENCHMARKS.md), 0.3 keeps
/// most of what the holds hold (smile 0.3 moves the lip gap 0.006 cm on average, 0.004
/// unbounded; 0.15 let it move 0.032) and takes the one-frame pops over 0.3 of a strong
/// smile from 404 frames to 4.
const MOUTH_HOLD_REACH: f64 = 0.3;

/// Why a pipeline call failed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The request is wrong: a client error naming the offending field.
    #[error("invalid {field}: {message}")]
    Invalid { field: String, message: String },
    /// Inference failed: a server error.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
}

impl PipelineError {
    /// A client error on `field`.
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> PipelineError {
        PipelineError::Invalid { field: field.into(), message: message.into() }
    }

    /// This error with its field under `prefix` (`end` within `edits[2]` is `edits[2].end`).
    pub fn within(self, prefix: &str) -> PipelineError {
        match self {
            PipelineError::Invalid { field, message } => {
                let field = match field.chars().next() {
                    None => prefix.to_owned(),
                    Some('[') => format!("{prefix}{field}"),
                    Some(_) => format!("{prefix}.{field}"),
                };
                PipelineError::Invalid { field, message }
            }
            other => other,
        }
    }
}

/// Where a network input comes from.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Source {
    /// A control curve (index in bundle order).
    Control(usize),
    /// A canonical channel's weights (conditioning).
    Channel(usize),
}

/// One region as the engine uses it.
#[derive(Debug, Clone)]
pub(crate) struct RegionPlan {
    pub name: String,
    pub inputs: Vec<Source>,
    /// Canonical channel of each output.
    pub outputs: Vec<usize>,
    /// Controls among the inputs.
    pub controls: Vec<usize>,
    /// Channels among the inputs that no region writes (the gaze, for the eyelids): the
    /// projection may ease them where the region's own channels cannot close a control.
    pub conditioning: Vec<usize>,
    /// Model frames each side an output frame depends on.
    pub receptive_field: usize,
    /// How far a hold of the controls a frame does not edit may move one of the region's
    /// weights ([`EditState::hold_the_others`]).
    pub hold_reach: f64,
}

/// The editing engine: cheap to clone and share (`Arc` inside), `Send + Sync`. Every call is
/// CPU-bound and blocking.
#[derive(Debug, Clone)]
pub struct Engine {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    bundle: Arc<Bundle>,
    models: Arc<Models>,
    rig: ControlRig,
    regions: Vec<RegionPlan>,
}

/// An animation mapped onto the canonical channels, with its original control curves.
#[derive(Debug, Clone)]
pub(crate) struct Prepared {
    pub map: ChannelMap,
    /// `(T, 52)` canonical weights at the caller's rate (absent channels read as 0).
    pub weights: Array2<f32>,
    pub timeline: Timeline,
    /// `(Tm, 52)` canonical weights at the model rate.
    pub model_weights: Array2<f32>,
    /// `(T, K)` control curves of the input at the caller's rate.
    pub original: Array2<f32>,
}

impl Engine {
    /// Checks that `models` match `bundle` and builds the rig.
    pub fn new(bundle: Arc<Bundle>, models: Arc<Models>) -> Result<Engine, PipelineError> {
        let rig = ControlRig::from_bundle(&bundle);
        let mut regions = Vec::new();
        let written: Vec<usize> = bundle.regions.iter().flat_map(|r| &r.outputs).filter_map(|o| canonical_index(&bundle.channels, o)).collect();
        for r in &bundle.regions {
            let mismatch = |m: String| RuntimeError::Load { region: r.name.clone(), message: m };
            let model = models.region(&r.name).ok_or_else(|| mismatch("no network loaded".into()))?;
            if model.n_in() != r.inputs.len() || model.n_out() != r.outputs.len() {
                return Err(mismatch(format!("network is {}→{}, bundle says {}→{}", model.n_in(), model.n_out(), r.inputs.len(), r.outputs.len())).into());
            }
            let inputs = r.inputs.iter().map(|i| match rig.index(i) {
                Some(k) => Ok(Source::Control(k)),
                None => canonical_index(&bundle.channels, i).map(Source::Channel).ok_or_else(|| mismatch(format!("input {i} unknown"))),
            });
            let inputs: Vec<Source> = inputs.collect::<Result<_, _>>()?;
            let outputs = r.outputs.iter().map(|o| canonical_index(&bundle.channels, o).ok_or_else(|| mismatch(format!("output {o} unknown"))));
            let outputs: Vec<usize> = outputs.collect::<Result<_, _>>()?;
            let controls: Vec<usize> = inputs.iter().filter_map(|s| if let Source::Control(k) = s { Some(*k) } else { None }).collect();
            let conditioning = inputs.iter().filter_map(|s| if let Source::Channel(c) = s { Some(*c) } else { None }).filter(|c| !written.contains(c)).collect();
            let receptive_field = bundle.receptive_field_of(r);
            let hold_reach = if r.name == MOUTH_REGION { MOUTH_HOLD_REACH } else { HOLD_REACH_WHOLE };
            regions.push(RegionPlan { name: r.name.clone(), inputs, outputs, controls, conditioning, receptive_field, hold_reach });
        }
        Ok(Engine { inner: Arc::new(Inner { bundle, models, rig, regions }) })
    }

    /// The bundle the engine runs.
    pub fn bundle(&self) -> &Bundle {
        &self.inner.bundle
    }

    /// The region networks the engine runs.
    pub fn models(&self) -> &Models {
        &self.inner.models
    }

    /// The control rig built from the bundle geometry.
    pub fn rig(&self) -> &ControlRig {
        &self.inner.rig
    }

    pub(crate) fn regions(&self) -> &[RegionPlan] {
        &self.inner.regions
    }

    /// The control curves of `anim`, at `anim.fps`.
    pub fn controls(&self, anim: &Animation) -> Result<ControlCurves, PipelineError> {
        anim.validate()?;
        let map = self.channel_map(&anim.names)?;
        let weights = canonical_weights(&map, anim.frames.view())?;
        let frames = self.rig().measure(weights.view());
        Ok(ControlCurves { fps: anim.fps, names: self.rig().ids().to_vec(), frames, timecodes: anim.timecodes.clone() })
    }

    /// Applies `req` to `anim` (see the module header). A request without edits returns the
    /// input unchanged.
    pub fn edit(&self, anim: &Animation, req: &EditRequest) -> Result<Animation, PipelineError> {
        let mut state = EditState::new(self.clone(), anim)?;
        state.stage(req)?;
        state.update(None)?;
        Ok(state.output)
    }

    /// Cleans a noisy animation through controls → regressor → autoencoder: every region
    /// channel becomes `input + strength · (f(controls(input)) − input)`, f clamped to [0, 1];
    /// strength 0 returns the input, 1 the networks' output.
    pub fn clean(&self, anim: &Animation, strength: f32) -> Result<Animation, PipelineError> {
        if !(strength.is_finite() && (0.0..=1.0).contains(&strength)) {
            return Err(PipelineError::invalid("strength", format!("{strength} is not in [0, 1]")));
        }
        let prep = self.prepare(anim)?;
        let mut out = anim.clone();
        if strength == 0.0 {
            return Ok(out);
        }
        let model_original = prep.timeline.to_model(prep.original.view());
        for (r, plan) in self.regions().iter().enumerate() {
            let x = self.region_inputs(r, model_original.view(), prep.model_weights.view(), 0, prep.timeline.model_len());
            let y = self.run_region(r, x.view())?;
            let y = prep.timeline.to_caller(y.t(), 0, anim.len());
            for (j, c) in plan.outputs.iter().enumerate() {
                let Some(col) = prep.map.canonical_to_column[*c] else { continue };
                for t in 0..anim.len() {
                    let w = anim.frames[[t, col]];
                    // The networks' weight clamped first, so a strength blends between the
                    // input and the strength-1 answer (an output below 0 used to pull a
                    // half-strength clean all the way to it).
                    out.frames[[t, col]] = (w + strength * (y[[t, j]].clamp(0.0, 1.0) - w)).clamp(0.0, 1.0);
                }
            }
        }
        Ok(out)
    }

    /// An animation (the 52 canonical channels, at `controls.fps`, with the curves' timecodes)
    /// from control curves alone: the networks' output for the curves, with the edits' fidelity
    /// correction (see the module header) wherever a curve leaves its neutral value, so closed
    /// lids and lips come out closed. Controls that are not given are held at their neutral
    /// value; a region none of whose curves leaves it gets the networks' output for neutral
    /// curves; conditioning channels and pass-through channels are 0.
    pub fn synthesize(&self, controls: &ControlCurves) -> Result<Animation, PipelineError> {
        let full = self.full_controls(controls)?;
        let channels = self.bundle().channels.clone();
        let neutral_face = Animation {
            fps: controls.fps,
            frames: Array2::zeros((full.nrows(), channels.len())),
            names: channels,
            timecodes: controls.timecodes.clone(),
            lost: vec![],
            source: None,
        };
        let mut state = EditState::new(self.clone(), &neutral_face)?;
        state.synthesize(full)?;
        Ok(state.output)
    }

    /// `(T, K)` curves in bundle order from the caller's subset, neutral where absent.
    fn full_controls(&self, controls: &ControlCurves) -> Result<Array2<f32>, PipelineError> {
        controls.validate()?;
        let rig = self.rig();
        let t = controls.frames.nrows();
        let mut full = Array2::from_shape_fn((t, rig.ids().len()), |(_, k)| rig.neutral(k));
        let mut seen = vec![false; rig.ids().len()];
        for (i, name) in controls.names.iter().enumerate() {
            let k = rig.index(name).ok_or_else(|| PipelineError::invalid(format!("names[{i}]"), format!("unknown control id {name:?}")))?;
            if std::mem::replace(&mut seen[k], true) {
                return Err(PipelineError::invalid(format!("names[{i}]"), format!("duplicate control {name:?}")));
            }
            full.column_mut(k).assign(&controls.frames.column(i));
        }
        Ok(full)
    }

    /// Per control, the region it drives (its index) when an animation named `names` carries
    /// none of that region's channels (None otherwise): an edit of that control could change
    /// nothing in it, so callers refuse the edit instead of answering it unchanged.
    pub(crate) fn unwritten_regions(&self, names: &[String]) -> Result<Vec<Option<usize>>, PipelineError> {
        let map = self.channel_map(names)?;
        let n = self.rig().ids().len();
        // A control two regions read is written when either of them is.
        let (mut written, mut region) = (vec![false; n], vec![None; n]);
        for (r, plan) in self.regions().iter().enumerate() {
            let carried = plan.outputs.iter().any(|&c| map.canonical_to_column[c].is_some());
            for &k in &plan.controls {
                written[k] |= carried;
                region[k].get_or_insert(r);
            }
        }
        Ok((0..n).map(|k| region[k].filter(|_| !written[k])).collect())
    }

    /// Maps `names` onto the bundle's channels; refused on `names` when none of them is one: a
    /// take named in another convention (`jaw_open`) would be measured as a neutral face and
    /// come back unedited, as if the edit had worked.
    fn channel_map(&self, names: &[String]) -> Result<ChannelMap, PipelineError> {
        let map = ChannelMap::new(&self.bundle().channels, names)?;
        if map.mapped() == 0 {
            let shown: Vec<&str> = names.iter().take(3).map(String::as_str).collect();
            let more = if names.len() > 3 { ", …" } else { "" };
            return Err(PipelineError::invalid("names", format!("none of the names ({}{more}) is an ARKit blendshape such as jawOpen or JawOpen (see GET /v1/model): there is nothing to measure or edit", shown.join(", "))));
        }
        Ok(map)
    }

    /// Validates and maps an animation, measures its controls, resamples it to the model rate.
    pub(crate) fn prepare(&self, anim: &Animation) -> Result<Prepared, PipelineError> {
        anim.validate()?;
        validate_fps(anim.fps)?;
        let map = self.channel_map(&anim.names)?;
        let weights = canonical_weights(&map, anim.frames.view())?;
        let field = if anim.timecodes.is_some() { "timecodes" } else { "fps" };
        let timeline = bounded(Timeline::new(anim.times(), anim.fps, self.bundle().fps), (anim.len(), anim.lost.len()), field)?;
        let model_weights = timeline.to_model(weights.view());
        let original = self.rig().measure(weights.view());
        Ok(Prepared { map, weights, timeline, model_weights, original })
    }

    /// `(n_in, b − a)` network input for model frames `a..b` from model-rate controls and weights.
    pub(crate) fn region_inputs(&self, r: usize, controls: ArrayView2<f32>, weights: ArrayView2<f32>, a: usize, b: usize) -> Array2<f32> {
        let inputs = &self.regions()[r].inputs;
        let mut x = Array2::zeros((inputs.len(), b - a));
        for (i, src) in inputs.iter().enumerate() {
            let col = match src {
                Source::Control(k) => controls.slice(s![a..b, *k]),
                Source::Channel(c) => weights.slice(s![a..b, *c]),
            };
            x.row_mut(i).assign(&col);
        }
        x
    }

    /// Runs region `r`'s network: `(n_in, T)` -> `(n_out, T)`.
    pub(crate) fn run_region(&self, r: usize, x: ArrayView2<f32>) -> Result<Array2<f32>, PipelineError> {
        let name = &self.regions()[r].name;
        let model = self.inner.models.region(name).ok_or_else(|| RuntimeError::Load { region: name.clone(), message: "no network".into() })?;
        Ok(model.run(x)?)
    }
}

/// `timeline`, unless its model grid is more work than a request of `rows` rows warrants (a
/// client error on `field`, which set the frame times).
/// `timeline` when `(frames, lost rows)` may cost it ([`Timeline::within_work_bound`]).
fn bounded(timeline: Timeline, (frames, lost): (usize, usize), field: &str) -> Result<Timeline, PipelineError> {
    if timeline.within_work_bound(frames, lost) {
        return Ok(timeline);
    }
    let (span, model) = (timeline.span_secs(), timeline.model_len());
    Err(PipelineError::invalid(
        field,
        format!(
            "{frames} frames and {lost} tracking-lost rows span {span:.1} s, {model} model frames; at most {MAX_UPSAMPLING} per frame, \
             {MODEL_FRAMES_PER_LOST_ROW} per lost row, + {MAX_EXTRA_MODEL_FRAMES}"
        ),
    ))
}

/// `(T, 52)` canonical weights from the caller's columns; absent channels are 0.
/// A weight beyond ±[`MAX_WEIGHT`] (`frames[t][c]`) is refused: blendshape weights live in
/// [0, 1], and the rig would turn a huge finite one into an infinite distance.
pub(crate) fn canonical_weights(map: &ChannelMap, frames: ArrayView2<f32>) -> Result<Array2<f32>, PipelineError> {
    let mut w = Array2::zeros((frames.nrows(), map.canonical_to_column.len()));
    for (c, col) in map.canonical_to_column.iter().enumerate() {
        let Some(col) = *col else { continue };
        if let Some(t) = frames.column(col).iter().position(|v| v.abs() > MAX_WEIGHT) {
            let message = format!("{} is not a blendshape weight (at most ±{MAX_WEIGHT})", frames[[t, col]]);
            return Err(PipelineError::invalid(format!("frames[{t}][{col}]"), message));
        }
        w.column_mut(c).assign(&frames.column(col));
    }
    Ok(w)
}

/// A lock resolved to caller columns and frames.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ResolvedLock {
    /// Locked columns (None = all).
    cols: Option<Vec<bool>>,
    start: usize,
    end: usize,
}

/// Resolves locks against the caller's columns; names may be the caller's spelling, an ARKit
/// name in either case style, or a region name (all its output channels).
pub(crate) fn resolve_locks(engine: &Engine, locks: &[Lock], anim: &Animation, map: &ChannelMap) -> Result<Vec<ResolvedLock>, PipelineError> {
    let mut out = Vec::with_capacity(locks.len());
    for (i, lock) in locks.iter().enumerate() {
        let (start, end) = match lock.range {
            Some(r) => {
                edit::validate_range(&format!("locks[{i}].range"), r, anim.len())?;
                (r.start, r.end)
            }
            None => (0, anim.len()),
        };
        let cols = if lock.channels.is_empty() {
            None
        } else {
            let mut mask = vec![false; anim.names.len()];
            for (j, name) in lock.channels.iter().enumerate() {
                let hit = lock_columns(engine, name, anim, map)
                    .ok_or_else(|| PipelineError::invalid(format!("locks[{i}].channels[{j}]"), format!("unknown channel or region {name:?}")))?;
                hit.into_iter().for_each(|c| mask[c] = true);
            }
            Some(mask)
        };
        out.push(ResolvedLock { cols, start, end });
    }
    Ok(out)
}

fn lock_columns(engine: &Engine, name: &str, anim: &Animation, map: &ChannelMap) -> Option<Vec<usize>> {
    if let Some(col) = anim.names.iter().position(|n| n.eq_ignore_ascii_case(name.trim())) {
        return Some(vec![col]);
    }
    if let Some(r) = engine.regions().iter().position(|r| r.name == name.trim()) {
        let outputs = engine.regions()[r].outputs.iter().filter_map(|c| map.canonical_to_column[*c]);
        return Some(outputs.chain(gaze_columns(engine, r, anim, map)).collect());
    }
    // A known channel the animation does not carry: nothing to lock.
    canonical_index(&engine.bundle().channels, name).map(|_| Vec::new())
}

/// The caller columns region `r`'s gaze easing scales: its conditioning channels the animation
/// carries and, with them, the Live Link Face eye rotations (the same gaze as angles, which a
/// consumer driving eye bones reads). Empty when the region has no conditioning column.
pub(crate) fn gaze_columns(engine: &Engine, r: usize, anim: &Animation, map: &ChannelMap) -> Vec<usize> {
    let mut cols: Vec<usize> = engine.regions()[r].conditioning.iter().filter_map(|c| map.canonical_to_column[*c]).collect();
    if !cols.is_empty() {
        let eye_rotations = CAPTURE_COLUMNS.iter().filter(|c| c.starts_with("LeftEye") || c.starts_with("RightEye"));
        let eye = |n: &str| eye_rotations.clone().any(|e| n.trim().eq_ignore_ascii_case(e));
        cols.extend((0..anim.names.len()).filter(|c| eye(&anim.names[*c])));
    }
    cols
}

fn is_locked(locks: &[ResolvedLock], t: usize, col: usize) -> bool {
    locks.iter().any(|l| t >= l.start && t < l.end && l.cols.as_ref().is_none_or(|m| m[col]))
}

/// The effect of one cluster of edited frames on one region.
#[derive(Debug, Clone)]
struct Cluster {
    /// Caller frames whose controls changed, `a..b`.
    changed: (usize, usize),
    /// Caller frames the cluster changes, `a..b`.
    influence: (usize, usize),
    /// `(influence length, n_out)`: the networks' delta at the caller's frames (f(edited) −
    /// f(original), or f(corrected) − f(original) when the re-run fired), the rows projected
    /// rounded ([`round_starts`]): where the projection starts from.
    network: Array2<f32>,
    /// `network` projected on the target frames (in preserve mode also held on the others,
    /// [`EditState::hold_frame`]): what is composed.
    delta: Array2<f32>,
    /// `delta` before [`EditState::reproject`] rewrote some rows (with the gaze at another
    /// factor than the frame's own projection found), when it did: the frame's own projection,
    /// which a later update carries.
    own: Option<Array2<f32>>,
    /// Per influence frame, the factor the projection needed on the gaze
    /// ([`EditState::gaze_scale`]; 1 where none).
    scales: Vec<f32>,
    /// Per influence frame, the factor the gaze columns are composed with: `scales` spread
    /// over the edit's ramp ([`EditState::gaze_factors`]).
    factors: Vec<f32>,
    /// What a later edit in the same window needs to recompute only its own reach.
    passes: Passes,
    /// How many projections computing it ran, frames held beside an edit included (the
    /// others were carried).
    projections: usize,
}

/// A cluster's intermediate results. An edit inside a long cluster changes the network passes
/// only within their receptive field of it, and the misses and projection only on those frames:
/// the rest is carried over, bit for bit what recomputing it gives (a network run on a
/// sub-window aligned to the padding multiple reproduces the whole window's output on every frame
/// at least the receptive field from the sub-window's edges; `runtime` tests this). The same
/// holds when the edit grows or shrinks the cluster's window: only the frames near the edges
/// that moved are recomputed.
#[derive(Debug, Clone)]
struct Passes {
    window: Window,
    /// `(n_out, window)`: the network on the original curves.
    baseline: Arc<Array2<f32>>,
    /// `(n_out, window)`: the network on the edited curves.
    first: Array2<f32>,
    /// The (frame, control) cells with an edited target, in frame order.
    targets: Vec<(usize, usize)>,
    /// Per target, edited value − value measured on the first pass's composed output.
    misses: Vec<f32>,
    /// `(n_out, window)`: the network on the corrected curves, when the miss warranted a re-run.
    second: Option<Array2<f32>>,
}

impl Passes {
    /// One of these passes' outputs as the prior of a new pass.
    fn prior<'a>(&'a self, out: &'a Array2<f32>) -> Prior<'a> {
        Prior { out, window: &self.window }
    }
}

/// A previous cluster overlapping the new one's window and the caller frames edited since, `a..b`.
type Reuse = (Cluster, (usize, usize));

/// A pass's previous output and the window it ran on.
#[derive(Debug, Clone, Copy)]
struct Prior<'a> {
    out: &'a Array2<f32>,
    window: &'a Window,
}

/// What an incremental update carries over: caller frames outside `span` keep `prev`.
#[derive(Debug, Clone, Copy)]
struct Carry<T> {
    span: (usize, usize),
    prev: T,
}

impl<T> Carry<T> {
    fn keeps(&self, t: usize) -> bool {
        !(self.span.0..self.span.1).contains(&t)
    }
}

/// The state of an edit on one animation, shared by `Engine::edit` (one shot) and
/// `EditSession` (incremental), so both compute exactly the same thing.
#[derive(Debug, Clone)]
pub(crate) struct EditState {
    pub engine: Engine,
    pub input: Animation,
    pub prep: Prepared,
    /// `(T, K)` edited control curves at the caller's rate.
    pub edited: Array2<f32>,
    /// `(T, K)`: per frame and control, the largest ease weight of the edits on it so far (1
    /// inside their ranges, their ramps between 0 and 1). A frame holds the controls it does
    /// not edit as much as it edits the others, so the hold fades in and out with the edit.
    reach: Array2<f32>,
    pub mode: Mode,
    pub locks: Vec<ResolvedLock>,
    pub output: Animation,
    /// Per region, its clusters in time order.
    clusters: Vec<Vec<Cluster>>,
    /// Per region, f(original) at the caller's frames (regenerate mode only, computed lazily).
    regen_base: Vec<Option<Array2<f32>>>,
    /// f(original) per (region, window start, window end), model rate.
    baselines: Arc<Mutex<BaselineCache>>,
    /// Per region, the caller columns its gaze easing scales ([`gaze_columns`]).
    gaze: Vec<Vec<usize>>,
    /// How many frame projections the last [`Self::update`] ran, over every region (a frame
    /// re-projected for its gaze counts twice).
    pub projections: usize,
}

/// f(original) per (region, window start, window end), shared by clones of a state.
type BaselineCache = HashMap<(usize, usize, usize), Arc<Array2<f32>>>;

/// What `stage` changed, for the next `update`.
#[derive(Debug, Clone, Default)]
pub(crate) struct Dirty {
    /// Per region, caller frames whose input controls changed.
    pub frames: Vec<Vec<bool>>,
    /// Mode or locks changed: recompute everything.
    pub all: bool,
}

impl EditState {
    pub fn new(engine: Engine, anim: &Animation) -> Result<EditState, PipelineError> {
        let prep = engine.prepare(anim)?;
        let n = engine.regions().len();
        let gaze = (0..n).map(|r| gaze_columns(&engine, r, anim, &prep.map)).collect();
        Ok(EditState {
            reach: Array2::zeros(prep.original.dim()),
            edited: prep.original.clone(),
            engine,
            input: anim.clone(),
            prep,
            mode: Mode::Preserve,
            locks: Vec::new(),
            output: anim.clone(),
            clusters: vec![Vec::new(); n],
            regen_base: vec![None; n],
            baselines: Arc::default(),
            gaze,
            projections: 0,
        })
    }

    /// Validates `req` and applies its edits to the edited curves; on error nothing changes.
    /// Returns what changed.
    pub fn stage(&mut self, req: &EditRequest) -> Result<Dirty, PipelineError> {
        let len = self.input.len();
        let rig = self.engine.rig();
        let (mut curves, mut reach) = (self.edited.clone(), self.reach.clone());
        for (i, e) in req.edits.iter().enumerate() {
            let k = edit::validate_edit(i, e, len, rig)?;
            edit::apply(&mut curves, k, e, rig.neutral(k));
            let (a, b) = edit::touched(e, len);
            (a..b).for_each(|t| reach[[t, k]] = reach[[t, k]].max(edit::ease(t, e.range, e.ramp)));
        }
        let locks = resolve_locks(&self.engine, &req.locks, &self.input, &self.prep.map)?;
        let mut dirty = Dirty { frames: Vec::new(), all: false };
        let moved = |t: usize, k: usize| curves[[t, k]].to_bits() != self.edited[[t, k]].to_bits() || reach[[t, k]] != self.reach[[t, k]];
        for plan in self.engine.regions() {
            let frames = (0..len).map(|t| plan.controls.iter().any(|&k| moved(t, k))).collect();
            dirty.frames.push(frames);
        }
        if locks != self.locks {
            self.locks = locks;
            dirty.all = true;
        }
        if req.mode != self.mode {
            self.mode = req.mode;
            dirty.all = true;
        }
        (self.edited, self.reach) = (curves, reach);
        Ok(dirty)
    }

    /// Recomputes what `dirty` touched (None: everything) and returns the caller frames whose
    /// output changed, in order.
    pub fn update(&mut self, dirty: Option<&Dirty>) -> Result<Vec<usize>, PipelineError> {
        let mut changed = vec![false; self.input.len()];
        self.projections = 0;
        for r in 0..self.engine.regions().len() {
            let frames = dirty.filter(|d| !d.all).map(|d| d.frames[r].as_slice());
            self.update_region(r, frames, &mut changed)?;
        }
        Ok(changed.iter().enumerate().filter(|(_, c)| **c).map(|(t, _)| t).collect())
    }

    /// The state's output becomes a synthesis of `curves` ([`Engine::synthesize`]): an edit
    /// of the neutral face, in regenerate mode, from neutral curves (the bundle's neutral
    /// values, not those measured on the all-zero face, which may differ by a rounding) to
    /// `curves`, so every cell where a curve leaves neutral is an edit target.
    pub fn synthesize(&mut self, curves: Array2<f32>) -> Result<(), PipelineError> {
        let rig = self.engine.rig();
        self.prep.original = Array2::from_shape_fn(curves.dim(), |(_, k)| rig.neutral(k));
        self.reach = Array2::ones(curves.dim());
        self.edited = curves;
        self.mode = Mode::Regenerate;
        // A synthesis has no gaze to ease: it is straight ahead.
        self.gaze.iter_mut().for_each(Vec::clear);
        self.update(None)?;
        self.neutral_where_unedited()?;
        // That corrected each region on a face whose other regions are at zero, but other
        // regions move some of its controls' landmarks (the brows the upper lip's and the
        // lids', the lids and the nose the brows'): again, each on the face the pass before
        // made, whose own corrections move the others less each time.
        for _ in 1..SYNTHESIS_PASSES {
            self.prep.weights = canonical_weights(&self.prep.map, self.output.frames.view())?;
            self.update(None)?;
            self.neutral_where_unedited()?;
        }
        Ok(())
    }

    /// The regions that no curve edits get the networks' output for neutral curves.
    fn neutral_where_unedited(&mut self) -> Result<(), PipelineError> {
        for r in (0..self.engine.regions().len()).filter(|r| self.clusters[*r].is_empty()) {
            let neutral = self.full_original(r)?;
            for (j, &c) in self.engine.regions()[r].outputs.iter().enumerate() {
                self.output.frames.column_mut(c).assign(&neutral.column(j).mapv(|v| v.clamp(0.0, 1.0)));
            }
        }
        Ok(())
    }

    /// Caller frames where region `r`'s input controls differ from the original.
    fn changed_frames(&self, r: usize) -> Vec<bool> {
        let ks = &self.engine.regions()[r].controls;
        (0..self.input.len())
            .map(|t| ks.iter().any(|&k| self.edited[[t, k]].to_bits() != self.prep.original[[t, k]].to_bits()))
            .collect()
    }

    /// Groups region `r`'s changed frames into clusters whose effects cannot overlap.
    /// Two changed frames stay apart when their model spans are more than twice the receptive
    /// field (+ 8) apart, counted on the model grid rather than in caller time: across a gap in
    /// the timecodes a frame's model span reaches through the gap (the model frames there
    /// interpolate from it), and two clusters reaching the same frames would compose only one.
    fn cluster_ranges(&self, r: usize, changed: &[bool]) -> Vec<(usize, usize)> {
        let gap = 2 * self.engine.regions()[r].receptive_field + 8;
        let tl = &self.prep.timeline;
        let mut out: Vec<(usize, usize)> = Vec::new();
        for t in (0..changed.len()).filter(|t| changed[*t]) {
            let starts = tl.caller_to_model_span(t, t + 1).0;
            match out.last_mut() {
                Some(last) if starts < tl.caller_to_model_span(last.1 - 1, last.1).1 + gap => last.1 = t + 1,
                _ => out.push((t, t + 1)),
            }
        }
        out
    }

    fn update_region(&mut self, r: usize, dirty: Option<&[bool]>, changed_out: &mut [bool]) -> Result<(), PipelineError> {
        let ranges = self.cluster_ranges(r, &self.changed_frames(r));
        let was_edited = !self.clusters[r].is_empty();
        let mut old = std::mem::take(&mut self.clusters[r]);
        let mut rows: Vec<(usize, usize)> = Vec::new();
        let mut new = Vec::with_capacity(ranges.len());
        let regen = self.mode == Mode::Regenerate && !ranges.is_empty();
        if regen && self.regen_base[r].is_none() {
            self.regen_base[r] = Some(self.full_original(r)?);
        }
        for range in ranges {
            let untouched = |c: &Cluster| c.changed == range && dirty.is_some_and(|d| !d[range.0..range.1].iter().any(|x| *x));
            if let Some(i) = old.iter().position(untouched) {
                new.push(old.swap_remove(i));
                continue;
            }
            let win = Window::new(&self.engine, r, &self.prep.timeline, range);
            let reuse = dirty.and_then(|d| self.reusable(&mut old, &win, d));
            // A reused cluster may have shrunk: the frames it no longer reaches go back to input.
            rows.extend(reuse.as_ref().map(|(c, _)| c.influence));
            let c = self.compute_cluster(r, range, win, reuse)?;
            self.projections += c.projections;
            rows.push(c.influence);
            new.push(c);
        }
        rows.extend(old.iter().map(|c| c.influence));
        self.clusters[r] = new;
        let is_edited = !self.clusters[r].is_empty();
        // In regenerate mode the base of every frame switches between input and f(original)
        // when the region becomes (un)edited.
        let switched = self.mode == Mode::Regenerate && was_edited != is_edited;
        if dirty.is_none() || switched {
            rows = vec![(0, self.input.len())];
        }
        for (a, b) in disjoint(rows) {
            self.compose_rows(r, a, b, changed_out);
        }
        Ok(())
    }

    /// f(original) over the whole sequence at the caller's frames, `(T, n_out)`.
    fn full_original(&self, r: usize) -> Result<Array2<f32>, PipelineError> {
        let tl = &self.prep.timeline;
        let om = tl.to_model(self.prep.original.view());
        let x = self.engine.region_inputs(r, om.view(), self.prep.model_weights.view(), 0, tl.model_len());
        let y = self.engine.run_region(r, x.view())?;
        Ok(tl.to_caller(y.t(), 0, self.input.len()))
    }

    /// Takes out of `old` the cluster whose window overlaps `win` the most, with the span of
    /// caller frames edited since (`dirty`) that can reach `win`; None when there is none.
    fn reusable(&self, old: &mut Vec<Cluster>, win: &Window, dirty: &[bool]) -> Option<Reuse> {
        let overlap = |c: &Cluster| c.passes.window.wb.min(win.wb).saturating_sub(c.passes.window.wa.max(win.wa));
        let i = (0..old.len()).filter(|i| overlap(&old[*i]) > 0).max_by_key(|i| overlap(&old[*i]))?;
        // Caller frames that feed the window's model frames: those it spans plus the one each side
        // that brackets its edge frames (a caller rate below the model's spaces them wider).
        let (a, b) = self.prep.timeline.model_to_caller_span(win.wa, win.wb);
        let (a, b) = (a.saturating_sub(1), (b + 1).min(dirty.len()));
        let first = (a..b).find(|t| dirty[*t])?;
        let last = (a..b).rev().find(|t| dirty[*t])?;
        Some((old.swap_remove(i), (first, last + 1)))
    }

    /// Runs one cluster on `win`: network passes, delta, fidelity correction, projection. With
    /// `reuse`, recomputes only what the frames edited since can reach (see [`Passes`]).
    fn compute_cluster(&self, r: usize, changed: (usize, usize), win: Window, reuse: Option<Reuse>) -> Result<Cluster, PipelineError> {
        let tl = &self.prep.timeline;
        let prev = reuse.as_ref().map(|(c, _)| c);
        let fo = self.baseline(r, &win, prev.map(|p| p.passes.prior(&p.passes.baseline)))?;
        let targets = self.targets(r, changed);
        let edited_span = reuse.as_ref().map(|(_, span)| *span);
        let first_input = edited_span.map(|(a, b)| tl.caller_to_model_span(a, b));
        let (first, reach) = self.pass(r, &win, self.edited.view(), prev.map(|p| p.passes.prior(&p.passes.first)), first_input)?;
        let delta_first = win.delta_at_caller(tl, &first - &*fo);
        // Caller frames whose miss may have changed: within the first pass's changed reach.
        let recheck = edited_span.map(|e| union(e, tl.model_to_caller_span(reach.0, reach.1)));
        let carry = recheck.zip(prev).map(|(span, p)| Carry { span, prev: carried(&p.passes.targets, &p.passes.misses, &targets) });
        let misses = self.misses(r, &win, &delta_first, &targets, carry.as_ref());
        let rerun = misses.iter().fold(0.0f32, |m, e| m.max(e.abs())) > CORRECTION_RERUN_CM;
        let prev_second = prev.and_then(|p| p.passes.second.as_ref().map(|s| p.passes.prior(s)));
        let second = match rerun {
            true => {
                let curves = self.corrected(&targets, &misses);
                let input = recheck.map(|(a, b)| tl.caller_to_model_span(a, b));
                Some(self.pass(r, &win, curves.view(), prev_second, input)?.0)
            }
            false => None,
        };
        let mut delta = match &second {
            Some(s) => win.delta_at_caller(tl, s - &*fo),
            None => delta_first,
        };
        let mut scales = vec![1.0; delta.nrows()];
        round_starts(&mut delta, win.influence.0, &targets, self.holds_beside());
        let network = delta.clone();
        let carry = edited_span.zip(prev).map(|(span, p)| Carry { span, prev: p });
        let mut projections = self.project(r, &win, &mut delta, &mut scales, &targets, carry);
        let factors = self.gaze_factors(r, &scales, win.influence, &targets);
        let mut own = None;
        if factors.iter().zip(&scales).any(|(f, s)| f.to_bits() != s.to_bits()) {
            own = Some(delta.clone());
            projections += self.reproject(r, &win, (&mut delta, &network), (&scales, &factors), &targets, carry);
        }
        let passes = Passes { window: win.clone(), baseline: fo, first, targets, misses, second };
        Ok(Cluster { changed, influence: win.influence, network, delta, own, scales, factors, passes, projections })
    }

    /// The network on `curves` over `win`, `(n_out, window)`, and the model frames whose output
    /// it computed. Given a prior output and the model frames `a..b` whose input changed since,
    /// recomputes only the frames within the receptive field of those and of the prior window's
    /// edges that moved, on a sub-window one more receptive field wide, and carries the rest.
    fn pass(&self, r: usize, win: &Window, curves: ArrayView2<f32>, prior: Option<Prior>, changed: Option<(usize, usize)>) -> Result<(Array2<f32>, (usize, usize)), PipelineError> {
        let (rf, pm) = (self.engine.regions()[r].receptive_field, self.engine.bundle().padding_multiple);
        let whole = (win.wa, win.wb);
        let Some(prior) = prior else { return Ok((self.run_on(r, curves, whole)?, whole)) };
        // The prior frames that hold here: all but those within reach of an edge not shared.
        let pw = prior.window;
        let va = if pw.wa == win.wa { win.wa } else { pw.wa.max(win.wa) + rf };
        let vb = if pw.wb == win.wb { win.wb } else { pw.wb.min(win.wb).saturating_sub(rf) };
        let mut stale: Vec<(usize, usize)> = changed.map(|(a, b)| (a.saturating_sub(rf), b + rf)).into_iter().collect();
        stale.extend([(win.wa, va), (vb, win.wb)].into_iter().filter(|(a, b)| a < b));
        let Some((oa, ob)) = stale.into_iter().reduce(union).map(|(a, b)| (a.max(win.wa), b.min(win.wb))) else {
            return Ok((prior.out.clone(), (win.wa, win.wa)));
        };
        let (sa, sb) = ((oa.saturating_sub(rf) / pm * pm).max(win.wa), ((ob + rf).div_ceil(pm) * pm).min(win.wb));
        if va >= vb || (sa, sb) == whole {
            return Ok((self.run_on(r, curves, whole)?, whole));
        }
        let mut out = Array2::zeros((prior.out.nrows(), win.len()));
        out.slice_mut(s![.., va - win.wa..vb - win.wa]).assign(&prior.out.slice(s![.., va - pw.wa..vb - pw.wa]));
        let sub = self.run_on(r, curves, (sa, sb))?;
        out.slice_mut(s![.., oa - win.wa..ob - win.wa]).assign(&sub.slice(s![.., oa - sa..ob - sa]));
        Ok((out, (oa, ob)))
    }

    /// Region `r`'s network on `curves` (caller rate) over model frames `a..b`, `(n_out, b − a)`.
    fn run_on(&self, r: usize, curves: ArrayView2<f32>, (a, b): (usize, usize)) -> Result<Array2<f32>, PipelineError> {
        let em = self.prep.timeline.to_model_range(curves, a, b);
        let weights = self.prep.model_weights.slice(s![a..b, ..]);
        self.engine.run_region(r, self.engine.region_inputs(r, em.view(), weights, 0, b - a).view())
    }

    /// Where the networks still miss an edit, moves the region's output weights on that frame
    /// the least (minimum norm, Gauss-Newton on the rig's Jacobian) so that the measured
    /// controls reach their targets; weights stay in [0, 1], locked cells are left alone.
    /// Where that leaves a control above its target, the conditioning channels are eased too
    /// ([`Self::gaze_scale`], per frame into `scales`). In preserve mode every other frame of
    /// the cluster is held on its curves ([`Self::hold_frame`]). Given the caller frames
    /// edited since the previous cluster and that cluster, a frame edited before and whose
    /// start (its row of `delta`, [`round_starts`]) is bit for bit the one the previous
    /// cluster projected from takes that projection's row (its own, before any
    /// [`Self::reproject`]) and its scale instead: every input of its projection is
    /// unchanged. Returns how many frames it projected (held frames included).
    fn project(&self, r: usize, win: &Window, delta: &mut Array2<f32>, scales: &mut [f32], targets: &[(usize, usize)], carry: Option<Carry<&Cluster>>) -> usize {
        let mut scratch = FrameScratch::new(self.prep.weights.ncols());
        let mut projected = 0;
        let beside = self.holds_beside();
        let mut groups = frame_groups(targets).peekable();
        for t in win.influence.0..win.influence.1 {
            let cells = groups.next_if(|(u, _)| *u == t).map(|(_, cells)| cells);
            if cells.is_none() && !beside {
                continue;
            }
            let row = t - win.influence.0;
            let prev = carry.filter(|c| c.keeps(t)).map(|c| c.prev);
            if let Some(prev) = prev.filter(|p| same_start(p, t, delta.row(row), beside)) {
                delta.row_mut(row).assign(&prev.own.as_ref().unwrap_or(&prev.delta).row(t - prev.influence.0));
                scales[row] = prev.scales[t - prev.influence.0];
                continue;
            }
            let (moved, scale) = match cells {
                Some(cells) => self.project_frame(r, t, &targets[cells], delta.row(row), None, &mut scratch),
                None => (self.hold_frame(r, t, delta.row(row), &mut scratch), 1.0),
            };
            projected += 1;
            scales[row] = scale;
            if moved || scale != 1.0 {
                self.write_projected(r, t, delta.row_mut(row), &scratch);
            }
        }
        projected
    }

    /// Re-projects the target frames whose gaze is composed with another factor than their own
    /// projection assumed (the ease spread onto them from a neighbour, [`Self::gaze_factors`]):
    /// from the networks' delta `network` (into `delta`), with the gaze at that factor, so
    /// their lids meet their targets with the gaze they will have (a met lid is not left
    /// opened by the spread). A frame the previous cluster re-projected alike (edited before,
    /// the same start and factor) takes its row, as in [`Self::project`]. Returns how many
    /// frames it projected.
    fn reproject(&self, r: usize, win: &Window, (delta, network): (&mut Array2<f32>, &Array2<f32>), (scales, factors): (&[f32], &[f32]), targets: &[(usize, usize)], carry: Option<Carry<&Cluster>>) -> usize {
        let mut scratch = FrameScratch::new(self.prep.weights.ncols());
        let mut projected = 0;
        for (t, cells) in frame_groups(targets) {
            let row = t - win.influence.0;
            if factors[row].to_bits() == scales[row].to_bits() {
                continue;
            }
            let alike = |p: &&Cluster| same_start(p, t, network.row(row), self.holds_beside()) && p.factors[t - p.influence.0].to_bits() == factors[row].to_bits();
            if let Some(prev) = carry.filter(|c| c.keeps(t)).map(|c| c.prev).filter(alike) {
                delta.row_mut(row).assign(&prev.delta.row(t - prev.influence.0));
                continue;
            }
            let (moved, _) = self.project_frame(r, t, &targets[cells], network.row(row), Some(factors[row]), &mut scratch);
            projected += 1;
            if moved {
                self.write_projected(r, t, delta.row_mut(row), &scratch);
            } else {
                delta.row_mut(row).assign(&network.row(row));
            }
        }
        projected
    }

    /// Projects frame `t` (its target cells `cells`, its network delta row `net`) into
    /// `s.w`: the region's own channels toward the edited controls, the gaze scaled by `factor`
    /// when given, else searched for ([`Self::gaze_scale`]). Returns whether the own channels
    /// moved, and the gaze factor.
    fn project_frame(&self, r: usize, t: usize, cells: &[(usize, usize)], net: ArrayView1<f32>, factor: Option<f32>, s: &mut FrameScratch) -> (bool, f32) {
        let plan = &self.engine.regions()[r];
        s.ks.clear();
        s.ks.extend(cells.iter().map(|(_, k)| *k));
        self.start_projection(r, t, net, s);
        if let Some(f) = factor {
            plan.conditioning.iter().for_each(|&c| s.w[c] *= f);
        }
        let holds = self.held_goals(r, t, s);
        let moved = s.projector.project(self.engine.rig(), &mut s.w, &s.ks, &s.chans, &s.goal);
        let scale = match factor {
            Some(f) => f,
            None if self.easeable(r, t) => self.gaze_scale(r, &mut s.projector, &mut s.w, &s.ks, &s.chans, &s.goal),
            None => 1.0,
        };
        let held = holds && self.hold_the_others(r, s);
        (moved || held, scale)
    }

    /// Holds frame `t`, which no edit targets, on the curves (preserve mode): where the networks'
    /// spread of an edit nearby (its delta row `net`) moves one of the region's controls off
    /// its value, the region's own channels are projected back onto them, the least that meets
    /// them to half the tolerance. The input's weights meet them, so that is in reach (but
    /// for a weight above 1, which real takes carry up to 1.076 and composition clamps);
    /// what the controls do not measure of the spread (the networks' coarticulation) stays.
    /// Without this, a closed mouth's networks opened the lips up to 1.29 cm wider just after
    /// its ramp, on frames no edit asked to change. True when the channels moved.
    ///
    /// The projection follows the distances alone ([`Projector::project_distances`]): with
    /// the gap vectors' direction too, beside a mouth opened at once it met the curves with
    /// channels they barely measure pushed to their bounds (both `cheekSquint` at 1 for one
    /// frame, a reviewer's find).
    fn hold_frame(&self, r: usize, t: usize, net: ArrayView1<f32>, s: &mut FrameScratch) -> bool {
        s.ks.clone_from(&self.engine.regions()[r].controls);
        self.start_projection(r, t, net, s);
        s.projector.project_distances(self.engine.rig(), &mut s.w, &s.ks, &s.chans, &s.goal)
    }

    /// Frame `t` composed with the networks' delta row `net` into `s.w`, its unlocked own
    /// channels into `s.free` and `s.chans`, and the edited values of the controls `s.ks` into
    /// `s.goal`: where a projection starts.
    fn start_projection(&self, r: usize, t: usize, net: ArrayView1<f32>, s: &mut FrameScratch) {
        let plan = &self.engine.regions()[r];
        s.free.clear();
        s.free.extend(
            plan.outputs
                .iter()
                .enumerate()
                .filter_map(|(j, &c)| self.prep.map.canonical_to_column[c].map(|col| (j, c, col)))
                .filter(|&(_, _, col)| !is_locked(&self.locks, t, col)),
        );
        s.w.assign(&self.prep.weights.row(t));
        for &(j, c, col) in &s.free {
            s.w[c] = self.compose_value(r, t, j, col, net[j]);
        }
        s.goal.clear();
        s.goal.extend(s.ks.iter().map(|&k| f64::from(self.edited[[t, k]])));
        s.chans.clear();
        s.chans.extend(s.free.iter().map(|f| f.1));
    }

    /// Whether the frames of a cluster that no edit targets are held on the curves too
    /// ([`Self::hold_frame`]): in preserve mode, where the frames beyond every cluster keep
    /// the input and so its controls; regenerate mode gives the networks' output there.
    fn holds_beside(&self) -> bool {
        self.mode == Mode::Preserve
    }

    /// The region's controls that frame `t` does not edit, into `s.held_ks`, and the values
    /// [`Self::hold_the_others`] holds them at, into `s.held_goal`: their values. In
    /// regenerate mode, where the frames beside the edits keep the networks' output, only
    /// where the frame's edits are whole: on a ramp part way there from their values on the
    /// networks' output (`s.w` before the projection), as far as the ramp has come (`reach`),
    /// since held fully they would jump where the ramp meets the frames beside it. In
    /// preserve mode those frames are held on the curves too ([`Self::hold_frame`]), so a
    /// ramp holds fully. False when nothing is held.
    fn held_goals(&self, r: usize, t: usize, s: &mut FrameScratch) -> bool {
        let plan = &self.engine.regions()[r];
        s.held_ks.clear();
        s.held_ks.extend(plan.controls.iter().copied().filter(|j| !s.ks.contains(j)));
        let strength = match self.holds_beside() {
            true => 1.0,
            false => s.ks.iter().map(|&k| f64::from(self.reach[[t, k]])).fold(0.0, f64::max),
        };
        if s.held_ks.is_empty() || strength == 0.0 {
            return false;
        }
        s.held_goal.resize(s.held_ks.len(), 0.0);
        if strength < 1.0 {
            self.engine.rig().values_into(s.w.view(), &s.held_ks, &mut s.held_goal);
        }
        for (g, &k) in s.held_goal.iter_mut().zip(&s.held_ks) {
            let value = f64::from(self.edited[[t, k]]);
            *g = if strength >= 1.0 { value } else { *g + strength * (value - *g) };
        }
        true
    }

    /// After the edited controls are met, moves the region's other controls back toward the
    /// goals [`Self::held_goals`] set ([`Projector::hold`]): the networks couple a region's
    /// controls (a wink closed both lids, a smile opened the mouth), but a control the user did
    /// not edit should stay where it was. Softly, so that what the edit itself moves (a closed
    /// mouth brings its corners in) gives way. True when `s.w` changed.
    ///
    /// In the mouth's region no weight moves more than [`MOUTH_HOLD_REACH`] in a hold: its
    /// many channels meet the held distances with combinations far from where the frame was
    /// (`mouthStretch*` at 1, `mouthPress*` at 0.8, `noseSneer*` at 0.7 on one frame of a
    /// closed mouth whose neighbours gave way; `cheekPuff` at 1 inside an opened one, a
    /// reviewer's finds), and which frames find one flips from frame to frame. The lids and
    /// the brows keep their whole reach: they have few channels, and a hold must undo much of
    /// the networks' coupling there (a wink's other lid reopened, one inner brow held against
    /// the shared `browInnerUp`).
    fn hold_the_others(&self, r: usize, s: &mut FrameScratch) -> bool {
        let FrameScratch { projector, ks, goal, chans, w, held_ks, held_goal, .. } = s;
        projector.hold(self.engine.rig(), w, (ks, goal), (held_ks, held_goal), (chans, self.engine.regions()[r].hold_reach))
    }

    /// Writes the own channels of the frame `s` projected into frame `t`'s delta row.
    fn write_projected(&self, r: usize, t: usize, mut row: ndarray::ArrayViewMut1<f32>, s: &FrameScratch) {
        for &(j, c, col) in &s.free {
            let base = match (&self.mode, &self.regen_base[r]) {
                (Mode::Regenerate, Some(b)) => b[[t, j]],
                _ => self.input.frames[[t, col]],
            };
            row[j] = s.w[c] - base;
        }
    }

    /// Whether region `r`'s gaze may be eased at frame `t`: the animation carries some of it
    /// and none of its columns is locked there (both eyes move together or not at all).
    fn easeable(&self, r: usize, t: usize) -> bool {
        let cols = &self.gaze[r];
        !cols.is_empty() && cols.iter().all(|&col| !is_locked(&self.locks, t, col))
    }

    /// After the region's own channels were projected into `w`: when they leave a control above
    /// its goal (a lid still open at `eyeBlink` = 1, because on the rig the lids follow the
    /// gaze and a raised or sideways gaze holds them apart), the largest factor in [0, 1] for
    /// the conditioning channels (toward 0: the gaze toward straight ahead, both eyes alike, so
    /// they stay conjugate) with which the own channels reach it, found by bisection to 1/64;
    /// `w` ends projected at that factor. 1 when nothing is served. Which controls count:
    /// - served: above its goal, and the gaze straight ahead takes it at least halfway there;
    ///   it aims for what that reaches, so an unreachable goal does not zero the gaze;
    /// - met (at or below its goal): held where the first projection left it, so the gaze
    ///   never opens a lid that is closed;
    /// - any other (above its goal, and the gaze does not help it: its blink locked, or a lid
    ///   passing the lower one in a downward gaze): free, it misses its goal either way.
    fn gaze_scale(&self, r: usize, projector: &mut Projector, w: &mut ndarray::Array1<f32>, ks: &[usize], chans: &[usize], goal: &[f64]) -> f32 {
        if !projector.left_above(goal) {
            return 1.0;
        }
        let first = projector.values().to_vec();
        let start = w.clone();
        let cond = &self.engine.regions()[r].conditioning;
        let rig = self.engine.rig();
        // Projects at `scale` toward `aims`; true when no control ends above its `bound`.
        let at = |scale: f32, w: &mut ndarray::Array1<f32>, (aims, bounds): (&[f64], &[f64]), projector: &mut Projector| {
            w.assign(&start);
            cond.iter().for_each(|&c| w[c] = scale * start[c]);
            projector.project(rig, w, ks, chans, aims);
            !projector.left_above(bounds)
        };
        let mut trial = start.clone();
        let held: Vec<f64> = goal.iter().zip(&first).map(|(g, v)| g.min(*v)).collect();
        at(0.0, &mut trial, (&held, &held), projector);
        let straight = projector.values().to_vec();
        let tolerance = f64::from(TOLERANCE_CM);
        let above = |i: usize| first[i] - goal[i] > tolerance / 2.0;
        let served: Vec<bool> = (0..goal.len()).map(|i| above(i) && straight[i] <= 0.5 * (first[i] + goal[i])).collect();
        let aims: Vec<f64> = (0..goal.len()).map(|i| if served[i] { goal[i].max(straight[i] + tolerance) } else { held[i] }).collect();
        let bounds: Vec<f64> = (0..goal.len()).map(|i| if !served[i] && above(i) { f64::INFINITY } else { aims[i] }).collect();
        if !served.contains(&true) || !at(0.0, &mut trial, (&aims, &bounds), projector) {
            w.assign(&start);
            return 1.0;
        }
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        for _ in 0..6 {
            let mid = 0.5 * (lo + hi);
            if at(mid, &mut trial, (&aims, &bounds), projector) { lo = mid } else { hi = mid }
        }
        at(lo, w, (&aims, &bounds), projector);
        lo
    }

    /// The factor each influence frame's gaze columns are composed with, from the per-frame
    /// `scales`: each target frame takes the strongest ease among the target frames within half
    /// a blink of it, fading linearly with the distance, so the gaze eases in and out over the
    /// edit's ramp instead of jumping where the lids first need it. Frames that are not
    /// targets, or where the gaze is locked, keep it (1).
    fn gaze_factors(&self, r: usize, scales: &[f32], influence: (usize, usize), targets: &[(usize, usize)]) -> Vec<f32> {
        if scales.iter().all(|s| *s == 1.0) {
            return vec![1.0; scales.len()];
        }
        let reach = self.engine.rig().half_blink_frames(self.input.fps);
        let mut eligible = vec![false; scales.len()];
        frame_groups(targets).for_each(|(t, _)| eligible[t - influence.0] = self.easeable(r, t));
        (0..scales.len())
            .map(|row| {
                let near = row.saturating_sub(reach)..(row + reach + 1).min(scales.len());
                let spread = near.filter(|u| eligible[*u]).map(|u| 1.0 - (1.0 - scales[u]) * (1.0 - row.abs_diff(u) as f32 / (reach + 1) as f32));
                if eligible[row] { spread.fold(1.0f32, f32::min) } else { 1.0 }
            })
            .collect()
    }

    /// f(original) on a window, cached: a session edits the same stretch again and again. A
    /// window that grew from a prior one only runs near the edges that moved.
    fn baseline(&self, r: usize, win: &Window, prior: Option<Prior>) -> Result<Arc<Array2<f32>>, PipelineError> {
        let key = (r, win.wa, win.wb);
        if let Some(hit) = self.baselines.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return Ok(hit);
        }
        let fo = Arc::new(self.pass(r, win, self.prep.original.view(), prior, None)?.0);
        if let Ok(mut cache) = self.baselines.lock() {
            if cache.len() >= BASELINE_CACHE {
                cache.clear();
            }
            cache.insert(key, fo.clone());
        }
        Ok(fo)
    }

    /// (frame, control) cells of region `r` in `changed` whose edited value differs.
    fn targets(&self, r: usize, changed: (usize, usize)) -> Vec<(usize, usize)> {
        let ks = &self.engine.regions()[r].controls;
        (changed.0..changed.1)
            .flat_map(|t| ks.iter().map(move |&k| (t, k)))
            .filter(|&(t, k)| self.edited[[t, k]].to_bits() != self.prep.original[[t, k]].to_bits())
            .collect()
    }

    /// Per target, edited value − value measured on the output composed with `delta`. Given a
    /// span of caller frames and the previous misses carried to these targets, frames outside
    /// the span keep theirs (their output is unchanged).
    fn misses(&self, r: usize, win: &Window, delta: &Array2<f32>, targets: &[(usize, usize)], carry: Option<&Carry<Vec<Option<f32>>>>) -> Vec<f32> {
        let plan = &self.engine.regions()[r];
        let kept = |i: usize| carry.and_then(|c| c.prev[i].filter(|_| c.keeps(targets[i].0)));
        let stale = |i: usize| kept(i).is_none();
        let mut rows: Vec<usize> = (0..targets.len()).filter(|i| stale(*i)).map(|i| targets[i].0).collect();
        rows.dedup();
        let mut w = self.prep.weights.select(Axis(0), &rows);
        for (i, &t) in rows.iter().enumerate() {
            for (j, &c) in plan.outputs.iter().enumerate() {
                if let Some(col) = self.prep.map.canonical_to_column[c] {
                    w[[i, c]] = self.compose_value(r, t, j, col, delta[[t - win.influence.0, j]]);
                }
            }
        }
        // Only the controls edited somewhere: a drag of one control measures one, not six.
        let ks: Vec<usize> = plan.controls.iter().copied().filter(|k| targets.iter().any(|(_, q)| q == k)).collect();
        let measured = self.engine.rig().measure_controls(w.view(), &ks);
        (0..targets.len())
            .map(|i| {
                let (t, k) = targets[i];
                kept(i).unwrap_or_else(|| self.edited[[t, k]] - measured[[rows.partition_point(|x| *x < t), k]])
            })
            .collect()
    }

    /// The edited curves with every target moved by its miss (within its control's typical
    /// range plus a margin, or up to the target itself): the input of the correction re-run.
    fn corrected(&self, targets: &[(usize, usize)], misses: &[f32]) -> Array2<f32> {
        let rig = self.engine.rig();
        let mut curves = self.edited.clone();
        for (&(t, k), miss) in targets.iter().zip(misses) {
            let [lo, hi] = rig.typical_range(k);
            let margin = 0.5 * (hi - lo).max(0.1);
            let target = self.edited[[t, k]];
            curves[[t, k]] = (target + miss).clamp((lo - margin).min(target), (hi + margin).max(target));
        }
        curves
    }

    /// The output value of region `r`'s output `j` (caller column `col`) at frame `t`.
    fn compose_value(&self, r: usize, t: usize, j: usize, col: usize, delta: f32) -> f32 {
        let input = self.input.frames[[t, col]];
        if is_locked(&self.locks, t, col) {
            return input;
        }
        match (&self.mode, &self.regen_base[r]) {
            (Mode::Regenerate, Some(base)) => (base[[t, j]] + delta).clamp(0.0, 1.0),
            _ if delta == 0.0 => input,
            _ => (input + delta).clamp(0.0, 1.0),
        }
    }

    /// Recomposes region `r`'s output columns on caller frames `a..b`, marking changed frames.
    #[allow(clippy::needless_range_loop)] // `t` indexes the input, the output and `changed_out`
    fn compose_rows(&mut self, r: usize, a: usize, b: usize, changed_out: &mut [bool]) {
        let outputs = self.engine.regions()[r].outputs.clone();
        let edited = !self.clusters[r].is_empty();
        for t in a..b.min(self.input.len()) {
            let cluster = self.clusters[r].iter().find(|c| t >= c.influence.0 && t < c.influence.1);
            for (j, &c) in outputs.iter().enumerate() {
                let Some(col) = self.prep.map.canonical_to_column[c] else { continue };
                let v = match (edited, cluster) {
                    (false, _) => self.input.frames[[t, col]],
                    (true, Some(cl)) => self.compose_value(r, t, j, col, cl.delta[[t - cl.influence.0, j]]),
                    (true, None) => self.compose_value(r, t, j, col, 0.0),
                };
                changed_out[t] |= write_cell(&mut self.output.frames, t, col, v);
            }
            // The gaze, scaled toward straight ahead where a closure needed it (×1 elsewhere:
            // the input bit for bit); a locked cell keeps its input.
            let factor = cluster.map_or(1.0, |cl| cl.factors[t - cl.influence.0]);
            for &col in &self.gaze[r] {
                let input = self.input.frames[[t, col]];
                let v = if is_locked(&self.locks, t, col) { input } else { input * factor };
                changed_out[t] |= write_cell(&mut self.output.frames, t, col, v);
            }
        }
    }
}

/// Per-frame buffers of [`EditState::project_frame`], reused: a drag re-projects every edited
/// frame of its cluster.
#[derive(Debug)]
struct FrameScratch {
    projector: Projector,
    ks: Vec<usize>,
    /// The region's unlocked outputs at the frame: (output index, channel, caller column).
    free: Vec<(usize, usize, usize)>,
    goal: Vec<f64>,
    chans: Vec<usize>,
    w: ndarray::Array1<f32>,
    /// [`EditState::hold_the_others`]: the region's other controls and their goals.
    held_ks: Vec<usize>,
    held_goal: Vec<f64>,
}

impl FrameScratch {
    fn new(channels: usize) -> FrameScratch {
        FrameScratch { projector: Projector::default(), ks: Vec::new(), free: Vec::new(), goal: Vec::new(), chans: Vec::new(), w: ndarray::Array1::zeros(channels), held_ks: Vec::new(), held_goal: Vec::new() }
    }
}

/// Whether cluster `p` projected caller frame `t` from `start`, bit for bit: one of its
/// targets, or with `every_row` (preserve mode, [`EditState::holds_beside`]) any frame it
/// reaches. Its other rows are the networks' delta unrounded, no projection's start.
fn same_start(p: &Cluster, t: usize, start: ArrayView1<f32>, every_row: bool) -> bool {
    let reached = (p.influence.0..p.influence.1).contains(&t);
    let projected = reached && (every_row || p.passes.targets.binary_search_by_key(&t, |(u, _)| *u).is_ok());
    projected && p.network.row(t - p.influence.0).iter().zip(start).all(|(a, b)| a.to_bits() == b.to_bits())
}

/// Steps a projection's start is rounded to: 2^-13 of a weight (1.2e-4).
const START_STEP: f32 = 1.0 / 8192.0;

/// Rounds the rows of `delta` (its first row caller frame `first`) at the target frames, or
/// with `every_row` all of them (preserve mode, where each is projected or checked:
/// [`EditState::hold_frame`]), to [`START_STEP`], the start of their projection. A drag step
/// changes the networks' output across their receptive field, but far from the edit by less
/// than the last bits of an f32: rounded, those frames' starts are the same as before, and a
/// session carries their projection instead of redoing it ([`EditState::project`]), which a
/// one-shot edit, rounding alike, computes the same. 6e-5 of a weight at most, below anything
/// the rig shows (a projection meets its controls to 0.005 cm).
fn round_starts(delta: &mut Array2<f32>, first: usize, targets: &[(usize, usize)], every_row: bool) {
    // Scaling by a power of two is exact, so the result is a multiple of the step.
    let round = |v: f32| (v / START_STEP).round() * START_STEP;
    match every_row {
        true => delta.mapv_inplace(round),
        false => frame_groups(targets).for_each(|(t, _)| delta.row_mut(t - first).mapv_inplace(round)),
    }
}

/// Each frame of `targets` (in frame order) with the range of its cells.
fn frame_groups(targets: &[(usize, usize)]) -> impl Iterator<Item = (usize, std::ops::Range<usize>)> + '_ {
    let mut i = 0;
    std::iter::from_fn(move || {
        let t = targets.get(i)?.0;
        let start = i;
        i += targets[i..].iter().take_while(|(u, _)| *u == t).count();
        Some((t, start..i))
    })
}

/// Writes `v` into `frames[t][col]`; true when that changed its bits.
fn write_cell(frames: &mut Array2<f32>, t: usize, col: usize, v: f32) -> bool {
    let cell = &mut frames[[t, col]];
    let changed = cell.to_bits() != v.to_bits();
    *cell = v;
    changed
}

/// The smallest span holding both spans.
fn union(a: (usize, usize), b: (usize, usize)) -> (usize, usize) {
    (a.0.min(b.0), a.1.max(b.1))
}

/// `spans` sorted, overlapping ones merged: a cluster updated in place reaches the frames it
/// reached before, and composing them twice would cost twice for the same result.
fn disjoint(mut spans: Vec<(usize, usize)>) -> Vec<(usize, usize)> {
    spans.sort_unstable();
    let mut out: Vec<(usize, usize)> = Vec::with_capacity(spans.len());
    for s in spans {
        match out.last_mut() {
            Some(last) if s.0 <= last.1 => last.1 = last.1.max(s.1),
            _ => out.push(s),
        }
    }
    out
}

/// For each of `targets`, the value `prev` held for the same cell of `prev_targets`, if any
/// (both lists are in frame order, a frame's cells in the region's control order).
fn carried(prev_targets: &[(usize, usize)], prev: &[f32], targets: &[(usize, usize)]) -> Vec<Option<f32>> {
    let mut j = 0;
    targets
        .iter()
        .map(|&(t, k)| {
            while j < prev_targets.len() && prev_targets[j].0 < t {
                j += 1;
            }
            prev_targets[j..].iter().take_while(|(u, _)| *u == t).position(|(_, q)| *q == k).map(|i| prev[j + i])
        })
        .collect()
}

/// The model-rate window a cluster runs on and the frames it affects.
#[derive(Debug, Clone, PartialEq)]
struct Window {
    /// Model frames fed to the network; `wa` is a multiple of the padding multiple.
    wa: usize,
    wb: usize,
    /// Model frames whose output may differ (within the receptive field of a change).
    oa: usize,
    ob: usize,
    /// Caller frames that interpolate from `oa..ob`.
    influence: (usize, usize),
}

impl Window {
    fn new(engine: &Engine, r: usize, tl: &Timeline, changed: (usize, usize)) -> Window {
        let b = engine.bundle();
        let (rf, pm, tm) = (engine.regions()[r].receptive_field, b.padding_multiple, tl.model_len());
        let (am, bm) = tl.caller_to_model_span(changed.0, changed.1);
        let (oa, ob) = (am.saturating_sub(rf), (bm + rf).min(tm));
        let wa = oa.saturating_sub(rf) / pm * pm;
        let wb = ((ob + rf).div_ceil(pm) * pm).min(tm);
        let influence = tl.model_to_caller_span(oa, ob);
        Window { wa, wb, oa, ob, influence }
    }

    fn len(&self) -> usize {
        self.wb - self.wa
    }

    /// `(n_out, window)` model-rate difference -> `(influence, n_out)` at the caller's frames,
    /// zero outside `oa..ob` so that nothing leaks past the receptive field.
    fn delta_at_caller(&self, tl: &Timeline, mut d: Array2<f32>) -> Array2<f32> {
        for j in 0..d.ncols() {
            let m = self.wa + j;
            if m < self.oa || m >= self.ob {
                d.column_mut(j).fill(0.0);
            }
        }
        tl.to_caller_window(d.t(), self.wa, self.influence.0, self.influence.1)
    }
}

#[cfg(test)]
pub(crate) mod tests;


