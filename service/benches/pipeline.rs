//! Benchmarks of the pipeline and of tract inference (a `harness = false` bench printing stats).
//!
//! Run pinned to one core: `taskset -c 0 cargo bench -p facedit-service --bench pipeline`.
//! Section names after `--` (`inference`, `pipeline`, `session`, `drag`, `ops`) run only those.
//! `inference` times 64 to 1024 frames, or `$FACEDIT_LENGTHS` (comma-separated; `ort_compare.py`
//! reads it too, so short runs of both can be alternated); `ops` profiles at 304 frames, or
//! `$FACEDIT_OPS_FRAMES`. `digest` (only when named) prints a hash of every region's output bits
//! at several lengths, to show that a change to tract or to the runtime's rewrites leaves results
//! bit for bit unchanged: run it on both builds, compare. `drag-digest` (only when named) does
//! the same for whole editing sessions: the animation after a drag of each of four controls, on
//! the load generator's synthetic take and on the real take. `blink-fidelity` (only when named)
//! inserts blinks across every real take and counts those whose lids close, and how far the
//! gaze was eased; `mouth-fidelity` (only when named) closes the mouth across every real take and
//! counts the frames that measure closed; `synth-fidelity` (only when named) synthesizes every
//! real take from its own control curves and counts the closures that survive; `coupling` (only
//! when named) edits one control or preset across every real take and measures how far the
//! region's other controls moved, on the edited frames and beside them, and the other regions'
//! controls on the edited frames and beside them; `pops` (only when named) makes strong edits
//! across every real take and counts the one-frame pops they put on the blendshape channels.
//! Needs the committed bundle (`models/default`, or `$FACEDIT_BUNDLE`); the real take comes
//! from `$FACEDIT_DATA` (default `../shared/data`), a synthetic animation otherwise.

use std::hint::black_box;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use facedit_service::bundle::Bundle;
use facedit_service::pipeline::edit::{Edit, EditOp, EditRequest, FrameRange, Lock, Mode, Preset, SetValue};
use facedit_service::pipeline::{data_dir, livelink, Animation, EditSession, Engine};
use facedit_service::runtime::Models;
use ndarray::{s, Array2};

/// Times `f` for about `budget` after a warm-up; prints median, p10, p90, p99 and mean.
fn bench(label: &str, budget: Duration, f: impl FnMut()) -> f64 {
    bench_paced(label, budget, Pause::Sleep(Duration::ZERO), f)
}

/// What the thread does between two timed calls of [`bench_paced`].
#[derive(Clone, Copy)]
enum Pause {
    /// Sleeps: the CPU goes idle, as a server's does between two edits.
    Sleep(Duration),
    /// Busy-waits as long: the CPU stays busy but the step's data is not touched.
    Spin(Duration),
}

impl Pause {
    fn wait(self) {
        match self {
            Pause::Sleep(d) => std::thread::sleep(d),
            Pause::Spin(d) => {
                let start = Instant::now();
                while start.elapsed() < d {
                    std::hint::spin_loop();
                }
            }
        }
    }
}

/// [`bench`] with a [`Pause`] after each timed call (not counted in `budget`).
fn bench_paced(label: &str, budget: Duration, pause: Pause, mut f: impl FnMut()) -> f64 {
    for _ in 0..10 {
        f();
    }
    let mut samples = Vec::new();
    let mut busy = Duration::ZERO;
    while busy < budget || samples.len() < 20 {
        let t = Instant::now();
        f();
        busy += t.elapsed();
        samples.push(t.elapsed().as_secs_f64() * 1e3);
        pause.wait();
    }
    samples.sort_by(f64::total_cmp);
    let q = |p: f64| samples[((samples.len() - 1) as f64 * p) as usize];
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    println!("{label:<52} median {:>8.3} ms  p10 {:>8.3}  p90 {:>8.3}  p99 {:>8.3}  mean {:>8.3}  (n={})", q(0.5), q(0.1), q(0.9), q(0.99), mean, samples.len());
    q(0.5)
}

fn bundle_dir() -> PathBuf {
    std::env::var("FACEDIT_BUNDLE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default"))
}

/// The first `n` frames of the apfel take (30 fps), or a synthetic animation.
fn scene(engine: &Engine, n: usize) -> Animation {
    let path = data_dir().join("takes/alexdjulin/apfel.csv");
    if let Ok(text) = std::fs::read_to_string(&path) {
        if let Ok(a) = livelink::parse(&text, None) {
            let frames = a.frames.slice(s![..n.min(a.len()), ..]).to_owned();
            let timecodes = a.timecodes.map(|t| t[..frames.nrows()].to_vec());
            return Animation { fps: a.fps, names: a.names, frames, timecodes, lost: vec![], source: None };
        }
    }
    let names = engine.bundle().channels.clone();
    let frames = Array2::from_shape_fn((n, names.len()), |(t, c)| 0.3 + 0.2 * ((t + c) as f32 * 0.1).sin());
    Animation { fps: 30.0, names, frames, timecodes: None, lost: vec![], source: None }
}

fn inference(models: &Models, bundle: &Bundle) {
    println!("## tract inference per region (concretised plan per padded length)");
    for t in lengths() {
        let mut total = 0.0;
        let mut inputs = Vec::new();
        for r in models.regions() {
            r.warm(&[t]).expect("plan");
            let x = Array2::from_shape_fn((r.n_in(), t), |(c, j)| 0.5 + 0.3 * ((c + j) as f32 * 0.05).sin());
            total += bench(&format!("tract {} T={t}", r.name()), Duration::from_millis(700), || {
                black_box(r.run(x.view()).expect("run"));
            });
            inputs.push(x);
        }
        let n = bundle.regions.len();
        println!("{:<52} median sum {total:.3} ms", format!("tract all {n} regions T={t}"));
        // The regions back to back, timed as one call: what a whole-take request costs, and less
        // exposed to a noisy neighbour than a sum of medians taken at different times.
        bench(&format!("tract all {n} regions T={t}, one pass"), Duration::from_millis(1500), || {
            for (r, x) in models.regions().iter().zip(&inputs) {
                black_box(r.run(x.view()).expect("run"));
            }
        });
    }
    println!("## tract, symbolic plan (no concretisation), T=202 — the first probe's setting");
    for r in models.regions() {
        let x = Array2::from_elem((r.n_in(), 208), 0.5f32);
        bench(&format!("tract symbolic {} T=208", r.name()), Duration::from_millis(700), || {
            black_box(r.run_symbolic(x.view()).expect("run"));
        });
    }
}

fn digest(models: &Models) {
    println!("## digest of every region's output bits (compare two builds)");
    for t in [7usize, 64, 202, 304, 512, 1024, 1800] {
        for r in models.regions() {
            r.warm(&[t]).expect("plan");
            let x = Array2::from_shape_fn((r.n_in(), t), |(c, j)| 0.5 + 0.4 * ((c * 7 + j) as f32 * 0.031).sin());
            let y = r.run(x.view()).expect("run");
            println!("digest {} T={t} {:016x}", r.name(), bits_digest(y.iter()));
        }
    }
}

/// A hash of the bit patterns of `values`: SipHash with fixed keys, the same on every build of
/// one toolchain, so two builds' outputs compare by their digests.
fn bits_digest<'a>(values: impl Iterator<Item = &'a f32>) -> u64 {
    use std::hash::{Hash, Hasher};
    let mut hasher = std::collections::hash_map::DefaultHasher::new();
    values.for_each(|v| v.to_bits().hash(&mut hasher));
    hasher.finish()
}

fn pipeline(engine: &Engine) {
    let anim = scene(engine, 202);
    let rig = engine.rig();
    let range = FrameRange { start: 80, end: 100 };
    let mut edits = Preset::CloseMouth.expand(range, 3, rig, anim.fps);
    edits.extend(Preset::InsertBlink.expand(FrameRange { start: 150, end: 152 }, 0, rig, anim.fps));
    edits.extend(Preset::RaiseBrows { amount: 0.3 }.expand(FrameRange { start: 20, end: 60 }, 5, rig, anim.fps));
    println!("## full pipeline, 202 frames ({} fps real take), three regions edited", anim.fps);
    for mode in [Mode::Preserve, Mode::Regenerate] {
        let req = EditRequest { edits: edits.clone(), locks: vec![], mode };
        bench(&format!("Engine::edit 202 frames {mode:?}"), Duration::from_secs(2), || {
            black_box(engine.edit(&anim, &req).expect("edit"));
        });
    }
    // Both lids closed over a whole minute of the real take: wherever its gaze holds them
    // apart, each frame's projection also searches the gaze's ease; locked, it does not.
    let long = scene(engine, 1800);
    let shut: Vec<Edit> = ["eyelid_left", "eyelid_right"]
        .map(|c| Edit { control: c.into(), range: FrameRange { start: 0, end: long.len() }, op: EditOp::Set(SetValue::Constant(0.06)), ramp: 0 })
        .to_vec();
    let gaze_lock = Lock { channels: vec!["eyeLookUpLeft".into()], range: None };
    for (label, locks) in [("gaze eased", vec![]), ("gaze locked", vec![gaze_lock])] {
        let req = EditRequest { edits: shut.clone(), locks, mode: Mode::Preserve };
        bench(&format!("Engine::edit {} frames, lids at 0.06 end to end, {label}", long.len()), Duration::from_secs(2), || {
            black_box(engine.edit(&long, &req).expect("edit"));
        });
    }
    bench("Engine::clean 202 frames strength 1", Duration::from_secs(2), || {
        black_box(engine.clean(&anim, 1.0).expect("clean"));
    });
    bench("Engine::controls 202 frames", Duration::from_secs(1), || {
        black_box(engine.controls(&anim).expect("controls"));
    });
    let curves = engine.controls(&anim).expect("controls");
    bench("Engine::synthesize 202 frames", Duration::from_secs(1), || {
        black_box(engine.synthesize(&curves).expect("synthesize"));
    });
}

fn session(engine: &Engine) {
    for len in [202usize, 1800] {
        let anim = scene(engine, len);
        let mut session = EditSession::open(engine.clone(), anim).expect("open");
        let mut i = 0u32;
        println!("## session: one 64-frame edit (lips_inner_vertical set, ramp 4), {len}-frame take");
        bench(&format!("EditSession stage+compute 64 frames of {len}"), Duration::from_secs(2), || {
            i += 1;
            let value = if i.is_multiple_of(2) { 0.1 } else { 1.2 };
            let edit = Edit { control: "lips_inner_vertical".into(), range: FrameRange { start: 60, end: 124 }, op: EditOp::Set(SetValue::Constant(value)), ramp: 4 };
            edit_step(&mut session, edit);
        });
    }
    // The same edit on a brow control: its region's own receptive field sizes the window.
    let anim = scene(engine, 1800);
    let mut session = EditSession::open(engine.clone(), anim).expect("open");
    let mut i = 0u32;
    println!("## session: one 64-frame edit (brow_inner_left set, ramp 4), 1800-frame take");
    bench("EditSession brow edit 64 frames of 1800", Duration::from_secs(2), || {
        i += 1;
        let value = if i.is_multiple_of(2) { 2.8 } else { 3.6 };
        let edit = Edit { control: "brow_inner_left".into(), range: FrameRange { start: 600, end: 664 }, op: EditOp::Set(SetValue::Constant(value)), ramp: 4 };
        edit_step(&mut session, edit);
    });
}

/// Stages one edit and computes it, every window out (64 frames each, as the service streams).
fn edit_step(session: &mut EditSession, edit: Edit) {
    session.stage(&EditRequest { edits: vec![edit], ..Default::default() }).expect("stage");
    black_box(session.compute(64).expect("compute"));
}

/// Prints the mean number of frame projections steps 301 to 350 of a drag of control `k` on
/// the load generator's take run, and the take's length: the same steps whatever the timing
/// (where a drag is changes what its steps project), so two builds compare.
fn projections(engine: &Engine, k: usize) {
    let take = load_take(engine);
    let len = take.len();
    let mut session = EditSession::open(engine.clone(), take).expect("open");
    (1..=300).for_each(|i| edit_step(&mut session, drag_edit(engine, k, i, len)));
    let total: usize = (301..=350)
        .map(|i| {
            edit_step(&mut session, drag_edit(engine, k, i, len));
            session.projections()
        })
        .sum();
    println!("  projections per step: mean {:.1} (steps 301-350, take of {len} frames)", total as f64 / 50.0);
}

/// One step of an editor drag exactly as `facedit-load` sends it (`tests/load/src/session.rs`,
/// see [`drag_edit`]) on the first control, on its synthetic take ([`load_take`]), all windows
/// out.
fn drag(engine: &Engine) {
    let mut session = EditSession::open(engine.clone(), load_take(engine)).expect("open");
    let control = engine.rig().ids()[0].clone();
    let mut i = 0usize;
    println!("## session: one drag step ({control} over 16 frames, ramp 4), 600-frame 60 fps take (the load generator's edit)");
    let mut step = || {
        i += 1;
        edit_step(&mut session, drag_edit(engine, 0, i, 600));
    };
    // The load generator's drag has covered the whole take after 200 edits; time that steady
    // state (one cluster spanning the take), not the first edits nor the plan builds they start.
    settle(engine, 300, &mut step);
    bench("EditSession drag step 16 frames of 600 @60fps", Duration::from_secs(3), &mut step);
    // The load generator sends 30 edits/s, so the server idles about 28 ms between two: the
    // same steps with that pause show what an edit costs once the caches have gone cold.
    let pause = Duration::from_millis(28);
    bench_paced("  same, 28 ms idle after each (30 edits/s)", Duration::from_secs(2), Pause::Sleep(pause), &mut step);
    // The same pause spent spinning: what is left of the difference is the time away from the
    // step's data (caches refilled), what goes is the CPU's idling (wake-up, the VM's scheduling).
    bench_paced("  same, 28 ms busy-wait after each", Duration::from_secs(2), Pause::Spin(pause), step);
    projections(engine, 0);
    // The same drag of a lid: where it asks for a near-closure the take's gaze holds open, each
    // frame's projection also searches the gaze's ease (`engine`, "Fidelity correction").
    let k = engine.rig().index("eyelid_left").expect("lid control");
    let mut session = EditSession::open(engine.clone(), load_take(engine)).expect("open");
    let mut i = 0usize;
    let mut step = || {
        i += 1;
        edit_step(&mut session, drag_edit(engine, k, i, 600));
    };
    settle(engine, 300, &mut step);
    bench("EditSession eyelid_left drag step, 600 @60fps", Duration::from_secs(3), &mut step);
    projections(engine, k);
    edit_in_a_fully_edited_take(engine);
}

/// The load generator's synthetic take (`tests/load/src/load.rs`): 600 frames at 60 fps.
fn load_take(engine: &Engine) -> Animation {
    let names = engine.bundle().channels.clone();
    let frames = Array2::from_shape_fn((600, names.len()), |(t, c)| 0.3 + 0.2 * ((t as f32 * 0.07) + c as f32 * 0.9).sin());
    Animation { fps: 60.0, names, frames, timecodes: None, lost: vec![], source: None }
}

/// Step `i` of the load generator's drag of control `k` on a take of `len` frames: `set` over 16
/// frames, 3 frames further each step, to a value swept over the control's typical range.
fn drag_edit(engine: &Engine, k: usize, i: usize, len: usize) -> Edit {
    let [lo, hi] = engine.rig().typical_range(k);
    let start = (i * 3) % (len - 16);
    let value = lo + ((i as f32 * 0.2).sin() * 0.5 + 0.5) * (hi - lo);
    Edit { control: engine.rig().ids()[k].clone(), range: FrameRange { start, end: start + 16 }, op: EditOp::Set(SetValue::Constant(value)), ramp: 4 }
}

/// Hashes of the animation after 120 drag steps of each of four controls (one per region, and a
/// second lower-face one), on the synthetic and on the real take: the fidelity correction and the
/// projection included, so that a change to them can be shown to leave sessions bit for bit
/// unchanged (run on both builds, compare).
fn drag_digest(engine: &Engine) {
    println!("## digest of the animation after 120 drag steps (compare two builds)");
    for (take, anim) in [("synthetic", load_take(engine)), ("real", scene(engine, 600))] {
        for control in ["lips_inner_vertical", "lip_corner_left", "eyelid_left", "brow_inner_left"] {
            let k = engine.rig().index(control).expect("control of the default bundle");
            let mut session = EditSession::open(engine.clone(), anim.clone()).expect("open");
            (1..=120).for_each(|i| edit_step(&mut session, drag_edit(engine, k, i, anim.len())));
            println!("drag-digest {take} {control} {:016x}", bits_digest(session.animation().frames.iter()));
        }
    }
}

/// A 16-frame edit in a 1-minute take that one earlier edit changed end to end: the edit's
/// cluster spans the take, and only the edit's reach in it is recomputed (see `engine`'s
/// "Incremental updates").
fn edit_in_a_fully_edited_take(engine: &Engine) {
    let anim = scene(engine, 1800);
    let len = anim.len();
    let mut session = EditSession::open(engine.clone(), anim).expect("open");
    let whole = Edit { control: "lips_inner_vertical".into(), range: FrameRange { start: 0, end: len }, op: EditOp::Scale(1.2), ramp: 0 };
    session.stage(&EditRequest { edits: vec![whole], ..Default::default() }).expect("stage");
    session.compute(64).expect("compute");
    let mut i = 0usize;
    println!("## session: a 16-frame edit after a whole-take scale (one cluster of {len} frames)");
    let mut step = || {
        i += 1;
        let start = 100 + (i * 37) % (len - 200);
        let value = if i.is_multiple_of(2) { 0.1 } else { 1.2 };
        let edit = Edit { control: "lips_inner_vertical".into(), range: FrameRange { start, end: start + 16 }, op: EditOp::Set(SetValue::Constant(value)), ramp: 4 };
        edit_step(&mut session, edit);
    };
    // Its sub-windows take some forty lengths: time the steady state, once their plans are built.
    settle(engine, 100, &mut step);
    bench(&format!("EditSession 16 frames of {len}, take edited end to end"), Duration::from_secs(3), step);
}

/// Runs rounds of `steps` of `step`, each followed by waiting for the plan builds it started,
/// until a round builds no new plan (at most 10 rounds): a round's symbolic-plan runs and builds
/// are the transient, not what an edit costs once a session has met its window lengths.
fn settle(engine: &Engine, steps: usize, step: &mut impl FnMut()) {
    let plans = || engine.models().regions().iter().map(|r| r.plans_cached_and_building()).fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    for _ in 0..10 {
        let before = plans().0;
        (0..steps).for_each(|_| step());
        while plans().1 > 0 {
            std::thread::sleep(Duration::from_millis(20));
        }
        if plans().0 == before {
            return;
        }
    }
}

/// Where tract spends a run: time per op kind, summed over 200 runs of each region at `frames`
/// (by default the drag's window, 304 frames; `$FACEDIT_OPS_FRAMES` for another), after a warm-up.
fn ops(models: &Models) {
    const RUNS: usize = 200;
    let frames: usize = std::env::var("FACEDIT_OPS_FRAMES").ok().and_then(|v| v.parse().ok()).unwrap_or(304);
    println!("## tract time per op kind, {RUNS} runs at T={frames} (concretised plan)");
    for r in models.regions() {
        let x = Array2::from_shape_fn((r.n_in(), frames), |(c, j)| 0.4 + 0.3 * ((c + j) as f32 * 0.07).sin());
        let mut total: std::collections::HashMap<String, (usize, Duration)> = Default::default();
        for _ in 0..RUNS {
            for (op, n, d) in r.profile(x.view()).expect("profile") {
                let e = total.entry(op).or_default();
                e.0 = n;
                e.1 += d;
            }
        }
        let all: Duration = total.values().map(|v| v.1).sum();
        let mut rows: Vec<_> = total.into_iter().collect();
        rows.sort_by_key(|row| std::cmp::Reverse(row.1 .1));
        println!("{} T={frames}: {:.3} ms per run in nodes", r.name(), all.as_secs_f64() * 1e3 / RUNS as f64);
        for (op, (n, d)) in rows {
            println!("  {op:<28} {n:>3} nodes {:>8.3} ms per run {:>5.1}%", d.as_secs_f64() * 1e3 / RUNS as f64, 100.0 * d.as_secs_f64() / all.as_secs_f64());
        }
    }
}

fn main() {
    let dir = bundle_dir();
    if !dir.join("bundle.json").exists() {
        eprintln!("no bundle at {}: nothing to benchmark", dir.display());
        return;
    }
    let bundle = Arc::new(Bundle::load(&dir).expect("bundle"));
    let models = Arc::new(Models::load(&dir, &bundle).expect("models"));
    println!("bundle {} ({}), receptive field {}, padding multiple {}", bundle.name, bundle.created, bundle.receptive_field, bundle.padding_multiple);
    if wanted("inference") {
        inference(&models, &bundle);
    }
    if wanted("ops") {
        ops(&models);
    }
    if named("digest") {
        digest(&models);
    }
    let engine = Engine::new(bundle, models).expect("engine");
    if wanted("pipeline") {
        pipeline(&engine);
    }
    if wanted("session") {
        session(&engine);
    }
    if wanted("drag") {
        drag(&engine);
    }
    if named("drag-digest") {
        drag_digest(&engine);
    }
    if named("blink-fidelity") {
        blink_fidelity(&engine);
    }
    if named("mouth-fidelity") {
        mouth_fidelity(&engine);
    }
    if named("synth-fidelity") {
        synth_fidelity(&engine);
    }
    if named("coupling") {
        coupling(&engine);
    }
    if named("pops") {
        pops(&engine);
    }
}

/// The window lengths `inference` times: `$FACEDIT_LENGTHS` (comma-separated), as
/// `ort_compare.py` reads it, or 64, 128, 202, 512 and 1024 frames.
fn lengths() -> Vec<usize> {
    match std::env::var("FACEDIT_LENGTHS") {
        Ok(v) => v.split(',').map(|t| t.trim().parse().expect("FACEDIT_LENGTHS: frame counts")).collect(),
        Err(_) => vec![64, 128, 202, 512, 1024],
    }
}

/// Whether section `name` runs: all do when no section is named on the command line (cargo
/// passes its own `--bench` flag, which is not a section).
fn wanted(name: &str) -> bool {
    sections().is_empty() || named(name)
}

/// Whether section `name` is named on the command line.
fn named(name: &str) -> bool {
    sections().iter().any(|a| a == name)
}

fn sections() -> Vec<String> {
    std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect()
}

/// Inserted blinks on every real take: one `insert_blink` of the bundle's typical length every
/// 150 frames (5 s at 30 fps), all of a take's in one edit, in both modes; then at each take's
/// three most averted gazes ([`Placement::MostAverted`]). A blink counts as closed
/// when both lids measure under the bundle's closure threshold on every frame of its range;
/// those that do not are printed with their lids' openings and the take's gaze. Also counts the
/// blinks whose gaze was eased, by how much at most, and whether any gaze moved farther from a
/// blink than its ramp and the ease's spread.
fn blink_fidelity(engine: &Engine) {
    let takes = real_takes(&data_dir().join("takes"));
    for (mode, placement) in [(Mode::Preserve, Placement::Every150), (Mode::Regenerate, Placement::Every150), (Mode::Preserve, Placement::MostAverted)] {
        println!("## insert_blink, {placement:?}, {mode:?}, on {} real takes", takes.len());
        let (mut closed, mut all, mut eased, mut most) = (0usize, 0usize, 0usize, 0.0f32);
        for (name, anim) in &takes {
            let report = blinks_on(engine, anim, mode, placement);
            for (r, lids) in report.open() {
                println!("  open: {name} frames {}..{} lids {:.3} {:.3} cm; gaze {}", r.start, r.end, lids[0], lids[1], gaze_at(anim, r.start));
            }
            let (n, m) = (report.ranges.len(), report.eased.iter().filter(|e| **e > 0.0).count());
            let take_most = report.eased.iter().copied().fold(0.0, f32::max);
            println!("blink-fidelity {mode:?} {placement:?} {name}: {} of {n} closed", n - report.open().count());
            println!("blink-gaze {mode:?} {placement:?} {name}: eased on {m} of {n} blinks, by at most {take_most:.3}; gaze changed away from the blinks: {}", report.moved_elsewhere);
            (closed, all, eased, most) = (closed + n - report.open().count(), all + n, eased + m, most.max(take_most));
        }
        println!("blink-fidelity {mode:?} {placement:?} all real takes: {closed} of {all} closed ({:.1}%)", 100.0 * closed as f64 / all.max(1) as f64);
        println!("blink-gaze {mode:?} {placement:?} all real takes: eased on {eased} of {all} blinks, by at most {most:.3}");
    }
}

/// `close_mouth` on every real take: 20 frames every 150 (ramp 3), all of a take's in one edit,
/// in both modes; the fraction of those frames where `lips_inner_vertical` measures under the
/// bundle's mouth-closure threshold (the target: at least 95% of them), per take and
/// over all, with the number of ranges under 95%.
fn mouth_fidelity(engine: &Engine) {
    let takes = real_takes(&data_dir().join("takes"));
    let threshold = engine.bundle().closure.mouth_threshold_cm;
    let k = engine.rig().index("lips_inner_vertical").expect("mouth control");
    println!("## close_mouth over 20 frames every 150 on {} real takes", takes.len());
    for mode in [Mode::Preserve, Mode::Regenerate] {
        let (mut below, mut frames, mut short, mut ranges_all) = (0usize, 0usize, 0usize, 0usize);
        for (name, anim) in &takes {
            let ranges: Vec<FrameRange> = (75..anim.len().saturating_sub(75)).step_by(150).map(|t| FrameRange { start: t, end: t + 20 }).collect();
            let edits = ranges.iter().flat_map(|r| Preset::CloseMouth.expand(*r, 3, engine.rig(), anim.fps)).collect();
            let out = engine.edit(anim, &EditRequest { edits, locks: vec![], mode }).expect("edit");
            let measured = engine.controls(&out).expect("controls").frames;
            let closed: Vec<usize> = ranges.iter().map(|r| (r.start..r.end).filter(|&t| measured[[t, k]] < threshold).count()).collect();
            let take_below: usize = closed.iter().sum();
            let take_short = closed.iter().filter(|c| (**c as f64) < 0.95 * 20.0).count();
            println!("mouth-fidelity {mode:?} {name}: {take_below} of {} frames closed, {take_short} of {} ranges under 95%", 20 * ranges.len(), ranges.len());
            (below, frames, short, ranges_all) = (below + take_below, frames + 20 * ranges.len(), short + take_short, ranges_all + ranges.len());
        }
        println!("mouth-fidelity {mode:?} all real takes: {below} of {frames} frames closed ({:.1}%), {short} of {ranges_all} ranges under 95%", 100.0 * below as f64 / frames.max(1) as f64);
    }
}

/// What [`blinks_on`] found on one take.
struct BlinkReport {
    ranges: Vec<FrameRange>,
    /// Per blink, each lid's widest opening over its range (cm).
    lids: Vec<[f32; 2]>,
    threshold: f32,
    /// Per blink, the largest change of a gaze channel over its range and ramps.
    eased: Vec<f32>,
    moved_elsewhere: bool,
}

impl BlinkReport {
    /// The blinks left open, with their lids' openings.
    fn open(&self) -> impl Iterator<Item = (&FrameRange, &[f32; 2])> {
        self.ranges.iter().zip(&self.lids).filter(|(_, l)| l.iter().any(|v| *v >= self.threshold))
    }
}

/// Where [`blinks_on`] puts its blinks: every 150 frames, or at the take's most averted gaze.
#[derive(Clone, Copy, Debug)]
enum Placement {
    Every150,
    /// The three frames, at least 150 apart, where the gaze is farthest from straight ahead
    /// (the sum of both eyes' `eyeLookUp`, `In` and `Out`): the hardest lids to close.
    MostAverted,
}

fn blink_starts(anim: &Animation, placement: Placement) -> Vec<usize> {
    let usable = 10..anim.len().saturating_sub(20);
    match placement {
        Placement::Every150 => (75..anim.len().saturating_sub(75)).step_by(150).collect(),
        Placement::MostAverted => {
            let cols: Vec<usize> = gaze_columns(anim).into_iter().filter(|c| !anim.names[*c].to_ascii_lowercase().contains("down")).collect();
            let averted = |t: usize| cols.iter().map(|&c| anim.frames[[t, c]]).sum::<f32>();
            let mut order: Vec<usize> = usable.collect();
            order.sort_by(|a, b| averted(*b).total_cmp(&averted(*a)));
            let mut starts: Vec<usize> = Vec::new();
            for t in order {
                if starts.len() < 3 && starts.iter().all(|s| s.abs_diff(t) >= 150) {
                    starts.push(t);
                }
            }
            starts.sort_unstable();
            starts
        }
    }
}

fn blinks_on(engine: &Engine, anim: &Animation, mode: Mode, placement: Placement) -> BlinkReport {
    let rig = engine.rig();
    let len = (rig.blink_frames() as f64 * anim.fps / engine.bundle().fps).round().max(1.0) as usize;
    let ranges: Vec<FrameRange> = blink_starts(anim, placement).into_iter().map(|t| FrameRange { start: t, end: t + len }).collect();
    let edits = ranges.iter().flat_map(|r| Preset::InsertBlink.expand(*r, 0, rig, anim.fps)).collect();
    let out = engine.edit(anim, &EditRequest { edits, locks: vec![], mode }).expect("edit");
    let measured = engine.controls(&out).expect("controls").frames;
    let ks = ["eyelid_left", "eyelid_right"].map(|c| rig.index(c).expect("lid control"));
    let lids = ranges.iter().map(|r| ks.map(|k| (r.start..r.end).map(|t| measured[[t, k]]).fold(0.0f32, f32::max))).collect();
    // The ramp (half a blink each side) plus the ease's spread (as much again).
    let reach = 2 * rig.half_blink_frames(anim.fps);
    let near = |r: &FrameRange| r.start.saturating_sub(reach)..(r.end + reach).min(anim.len());
    let gaze = gaze_columns(anim);
    let change = |t: usize| gaze.iter().map(|&c| (out.frames[[t, c]] - anim.frames[[t, c]]).abs()).fold(0.0f32, f32::max);
    let eased = ranges.iter().map(|r| near(r).map(change).fold(0.0, f32::max)).collect();
    let moved_elsewhere = (0..anim.len()).any(|t| !ranges.iter().any(|r| near(r).contains(&t)) && change(t) > 0.0);
    BlinkReport { ranges, lids, threshold: engine.bundle().closure.eyelid_threshold_cm, eased, moved_elsewhere }
}

/// Columns of `anim`'s gaze channels (`eyeLook*`).
fn gaze_columns(anim: &Animation) -> Vec<usize> {
    (0..anim.names.len()).filter(|c| anim.names[*c].to_ascii_lowercase().starts_with("eyelook")).collect()
}

/// `anim`'s gaze channels at frame `t`, as `name value` pairs.
fn gaze_at(anim: &Animation, t: usize) -> String {
    gaze_columns(anim).iter().map(|&c| format!("{} {:.2}", anim.names[c], anim.frames[[t, c]])).collect::<Vec<_>>().join(", ")
}

/// `controls | synthesize` on every real take: of the frames whose curves are closed (a lid, the
/// mouth, under the bundle's thresholds), how many the synthesis measures closed, and the mean
/// and largest distance between each curve and its measure on the synthesis, per control group.
fn synth_fidelity(engine: &Engine) {
    let takes = real_takes(&data_dir().join("takes"));
    let c = &engine.bundle().closure;
    let idx = |id: &str| engine.rig().index(id).expect("control");
    let closures = [("lid-frames", vec![idx("eyelid_left"), idx("eyelid_right")], c.eyelid_threshold_cm), ("mouth-frames", vec![idx("lips_inner_vertical")], c.mouth_threshold_cm)];
    let ids = engine.rig().ids().to_vec();
    println!("## controls | synthesize on {} real takes", takes.len());
    let (mut kept, mut closed) = ([0usize; 2], [0usize; 2]);
    let mut error = vec![(0.0f64, 0.0f32, 0usize); ids.len()];
    for (name, anim) in &takes {
        let curves = engine.controls(anim).expect("controls");
        let measured = engine.controls(&engine.synthesize(&curves).expect("synthesize")).expect("controls").frames;
        let mut line = Vec::new();
        for (i, (what, ks, threshold)) in closures.iter().enumerate() {
            let cells: Vec<(usize, usize)> = ks.iter().flat_map(|&k| (0..anim.len()).map(move |t| (t, k))).filter(|&(t, k)| curves.frames[[t, k]] < *threshold).collect();
            let still = cells.iter().filter(|&&(t, k)| measured[[t, k]] < *threshold).count();
            line.push(format!("{what} {still} of {} closed", cells.len()));
            (kept[i], closed[i]) = (kept[i] + still, closed[i] + cells.len());
        }
        for (k, e) in error.iter_mut().enumerate() {
            for t in 0..anim.len() {
                let d = (measured[[t, k]] - curves.frames[[t, k]]).abs();
                *e = (e.0 + f64::from(d), e.1.max(d), e.2 + 1);
            }
        }
        println!("synth-fidelity {name}: {}", line.join(", "));
    }
    for (i, (what, _, threshold)) in closures.iter().enumerate() {
        println!("synth-fidelity all real takes: {what} closed (under {threshold} cm) in the curves: {}, in the synthesis: {} of them ({:.1}%)", closed[i], kept[i], 100.0 * kept[i] as f64 / closed[i].max(1) as f64);
    }
    for (k, (sum, most, n)) in error.iter().enumerate() {
        println!("synth-error {:<22} mean {:.4} cm  max {:.3} cm", ids[k], sum / (*n).max(1) as f64, most);
    }
}

/// How far an edit moves the controls it does not edit. On every real take, each edit below
/// over 30 frames every 150 (ramp 4), all of a take's in one preserve-mode edit; over those
/// frames, the mean and largest distance between each edited control and its target, and each
/// other control of the same region and its value measured on the input (the user asked for no
/// change there). A smile should widen the corners, not open the mouth. Also the same beside the
/// ranges (every control, the other regions' on a line of their own), and across each ramp how much more the other controls step from frame to frame than
/// on the input (mean of each ramp's largest, and the largest).
fn coupling(engine: &Engine) {
    let takes = real_takes(&data_dir().join("takes"));
    let rig = engine.rig();
    let ids = rig.ids().to_vec();
    let offset = |id: &str, v: f32| (id.to_owned(), vec![(id.to_owned(), EditOp::Offset(v))]);
    let cases: Vec<(String, Vec<(String, EditOp)>)> = vec![
        ("smile 0.3".to_owned(), ["lip_corner_left", "lip_corner_right"].map(|c| (c.to_owned(), EditOp::Offset(0.3))).to_vec()),
        offset("lip_corner_left", 0.3),
        offset("lips_inner_vertical", 0.5),
        ("close_mouth".to_owned(), vec![("lips_inner_vertical".to_owned(), EditOp::AtMost(rig.closure().mouth_closed_cm))]),
        offset("lips_inner_horizontal", -0.4),
        offset("lower_lip_protrusion", 0.2),
        offset("brow_inner_left", 0.3),
        offset("eyelid_left", -0.3),
    ];
    println!("## coupling: 30 frames every 150, ramp 4, Preserve, on {} real takes", takes.len());
    for (label, ops) in &cases {
        let ks: Vec<usize> = ops.iter().map(|(c, _)| rig.index(c).expect("control")).collect();
        let region = |k: usize| &engine.bundle().controls[k].region;
        let others: Vec<usize> = (0..ids.len()).filter(|k| region(*k) == region(ks[0]) && !ks.contains(k)).collect();
        // The other regions' controls: their channels are not edited, but the edited region's
        // move some of their landmarks on the rig (the brows the lids').
        let elsewhere: Vec<usize> = (0..ids.len()).filter(|k| region(*k) != region(ks[0])).collect();
        let mut drift = vec![(0.0f64, 0.0f32); ids.len()];
        let mut spill = vec![(0.0f64, 0.0f32); ids.len()];
        let mut jump = vec![(0.0f64, 0.0f32); ids.len()];
        let (mut n, mut m, mut edges) = (0usize, 0usize, 0usize);
        for (_, anim) in &takes {
            let ranges: Vec<FrameRange> = (75..anim.len().saturating_sub(75)).step_by(150).map(|t| FrameRange { start: t, end: t + 30 }).collect();
            let edits = ranges.iter().flat_map(|&range| ops.iter().map(move |(c, op)| Edit { control: c.clone(), range, op: op.clone(), ramp: 4 })).collect();
            let req = EditRequest { edits, locks: vec![], mode: Mode::Preserve };
            let before = engine.controls(anim).expect("controls").frames;
            // Inside a range (past its ramps) each target is plain.
            let goal = |t: usize, i: usize| match ops[i].1 {
                EditOp::Offset(v) => before[[t, ks[i]]] + v,
                EditOp::AtMost(v) => before[[t, ks[i]]].min(v),
                _ => unreachable!("the cases offset or cap"),
            };
            let after = engine.controls(&engine.edit(anim, &req).expect("edit")).expect("controls").frames;
            for t in ranges.iter().flat_map(|r| r.start..r.end) {
                let references = (0..ks.len()).map(|i| (ks[i], goal(t, i))).chain(others.iter().chain(&elsewhere).map(|&k| (k, before[[t, k]])));
                for (k, reference) in references {
                    let d = (after[[t, k]] - reference).abs();
                    drift[k] = (drift[k].0 + f64::from(d), drift[k].1.max(d));
                }
                n += 1;
            }
            // Across each ramp and a frame either side: how much more an unedited control steps
            // from one frame to the next than it did on the input (a hold that ends abruptly
            // where the ramp does makes it jump).
            for r in &ranges {
                for span in [r.start - 6..r.start + 1, r.end - 1..(r.end + 6).min(anim.len() - 1)] {
                    for &k in &others {
                        let step = |a: &Array2<f32>, t: usize| a[[t + 1, k]] - a[[t, k]];
                        let most = span.clone().map(|t| (step(&after, t) - step(&before, t)).abs()).fold(0.0f32, f32::max);
                        jump[k] = (jump[k].0 + f64::from(most), jump[k].1.max(most));
                    }
                    edges += 1;
                }
            }
            // The 30 frames before and after each range's ramps: nothing was asked there.
            let beside = |r: &FrameRange| (r.start - 34..r.start - 4).chain(r.end + 4..(r.end + 34).min(anim.len()));
            for t in ranges.iter().flat_map(beside) {
                for &k in ks.iter().chain(&others).chain(&elsewhere) {
                    let d = (after[[t, k]] - before[[t, k]]).abs();
                    spill[k] = (spill[k].0 + f64::from(d), spill[k].1.max(d));
                }
                m += 1;
            }
        }
        // `control mean/max` per control of `which`, the sums in `acc` over `count` samples.
        let cells = |which: &mut dyn Iterator<Item = &usize>, acc: &[(f64, f32)], count: usize| {
            which.map(|&k| format!("{} {:.3}/{:.3}", ids[k], acc[k].0 / count.max(1) as f64, acc[k].1)).collect::<Vec<_>>().join(", ")
        };
        println!("coupling {label:<26} edited: {}", cells(&mut ks.iter(), &drift, n));
        println!("coupling {label:<26} others: {}", cells(&mut others.iter(), &drift, n));
        println!("coupling {label:<26} other regions: {}", cells(&mut elsewhere.iter(), &drift, n));
        println!("coupling {label:<26} beside: {}", cells(&mut ks.iter().chain(&others), &spill, m));
        println!("coupling {label:<26} beside, other regions: {}", cells(&mut elsewhere.iter(), &spill, m));
        println!("coupling {label:<26} ramp steps: {}", cells(&mut others.iter(), &jump, edges));
    }
}

/// One-frame pops: strong but legal edits (the kind a user drags to) over 30 frames every 150
/// on every real take, all of a take's in one edit, in both modes. On each edited span (its
/// range, ramps and a frame either side) a channel pops at frame t when it leaves both its
/// neighbours in the same direction: by the smaller of the two steps. Counted is how much more
/// a cell pops on the output than on the input; per case, the edited frames with a cell over
/// 0.1 and over 0.3, the mean of each frame's largest, and the largest, with where it is.
fn pops(engine: &Engine) {
    let takes = real_takes(&data_dir().join("takes"));
    let rig = engine.rig();
    fn plain(control: &'static str, op: EditOp, ramp: usize) -> impl Fn(FrameRange, f64) -> Vec<Edit> {
        move |range, _fps| vec![Edit { control: control.to_owned(), range, op: op.clone(), ramp }]
    }
    let preset = |p: Preset, ramp: usize| move |range: FrameRange, fps: f64| p.expand(range, ramp, rig, fps);
    type Cases<'a> = Vec<(&'static str, Box<dyn Fn(FrameRange, f64) -> Vec<Edit> + 'a>)>;
    let cases: Cases = vec![
        ("open_mouth 4.5, ramp 4", Box::new(preset(Preset::OpenMouth { value: 4.5 }, 4))),
        ("close_mouth, ramp 0", Box::new(preset(Preset::CloseMouth, 0))),
        ("close_mouth, ramp 4", Box::new(preset(Preset::CloseMouth, 4))),
        ("smile 1.0, ramp 4", Box::new(preset(Preset::Smile { amount: 1.0 }, 4))),
        ("upper_lip_protrusion -0.4, ramp 3", Box::new(plain("upper_lip_protrusion", EditOp::Offset(-0.4), 3))),
        ("brow_inner_right +0.5, ramp 3", Box::new(plain("brow_inner_right", EditOp::Offset(0.5), 3))),
        ("raise_brows -0.3, ramp 4", Box::new(preset(Preset::RaiseBrows { amount: -0.3 }, 4))),
        ("eyelid_left 0.05 (wink), ramp 3", Box::new(plain("eyelid_left", EditOp::Set(SetValue::Constant(0.05)), 3))),
    ];
    println!("## pops: 30 frames every 150, on {} real takes; pop = excess over the input's", takes.len());
    for mode in [Mode::Preserve, Mode::Regenerate] {
        for (label, edits_at) in &cases {
            let (mut frames, mut over_01, mut over_03, mut sum) = (0usize, 0usize, 0usize, 0.0f64);
            let mut worst = (0.0f32, String::new());
            for (name, anim) in &takes {
                let ranges: Vec<FrameRange> = (75..anim.len().saturating_sub(75)).step_by(150).map(|t| FrameRange { start: t, end: t + 30 }).collect();
                let edits: Vec<Edit> = ranges.iter().flat_map(|r| edits_at(*r, anim.fps)).collect();
                let reach = edits.iter().map(|e| e.ramp).max().unwrap_or(0) + 1;
                let out = engine.edit(anim, &EditRequest { edits, locks: vec![], mode }).expect("edit").frames;
                let pop = |a: &Array2<f32>, t: usize, c: usize| {
                    let (before, after) = (a[[t, c]] - a[[t - 1, c]], a[[t, c]] - a[[t + 1, c]]);
                    if before * after > 0.0 { before.abs().min(after.abs()) } else { 0.0 }
                };
                for t in ranges.iter().flat_map(|r| r.start - reach..(r.end + reach).min(anim.len() - 1)) {
                    let (c, most) = (0..anim.names.len()).map(|c| (c, pop(&out, t, c) - pop(&anim.frames, t, c))).fold((0, 0.0f32), |m, x| if x.1 > m.1 { x } else { m });
                    frames += 1;
                    over_01 += usize::from(most > 0.1);
                    over_03 += usize::from(most > 0.3);
                    sum += f64::from(most);
                    if most > worst.0 {
                        worst = (most, format!("{name} frame {t} {}", anim.names[c]));
                    }
                }
            }
            let mode = format!("{mode:?}");
            println!("pops {mode:<10} {label:<34} {over_01:>4} frames over 0.1, {over_03:>4} over 0.3 of {frames}; mean {:.4}, max {:.3} ({})", sum / frames.max(1) as f64, worst.0, worst.1);
        }
    }
}

/// Every Live Link Face CSV under `dir`, by path relative to it, sorted.
fn real_takes(dir: &std::path::Path) -> Vec<(String, Animation)> {
    let mut paths = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|e| e == "csv") {
                paths.push(p);
            }
        }
    }
    paths.sort();
    paths.into_iter()
        .filter_map(|p| {
            let anim = livelink::parse(&std::fs::read_to_string(&p).ok()?, None).ok()?;
            Some((p.strip_prefix(dir).unwrap_or(&p).display().to_string(), anim))
        })
        .collect()
}
