//! Test fixtures: a small synthetic bundle with function "networks" (no tract, no files), and
//! helpers that find the committed default bundle and the data directory, skipping with a clear
//! message when they are absent. Public (hidden) so that the HTTP tests can use them too.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU8, AtomicUsize, Ordering};
use std::sync::Arc;

use ndarray::{Array2, ArrayView2};
use serde_json::json;

use crate::bundle::Bundle;
use crate::runtime::{Models, RegionFn};

/// The 52 ARKit names, canonical order (`models/src/facedit_models/arkit.py`).
pub const ARKIT: [&str; 52] = [
    "eyeBlinkLeft", "eyeLookDownLeft", "eyeLookInLeft", "eyeLookOutLeft", "eyeLookUpLeft",
    "eyeSquintLeft", "eyeWideLeft", "eyeBlinkRight", "eyeLookDownRight", "eyeLookInRight",
    "eyeLookOutRight", "eyeLookUpRight", "eyeSquintRight", "eyeWideRight", "jawForward", "jawLeft",
    "jawRight", "jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthLeft", "mouthRight",
    "mouthSmileLeft", "mouthSmileRight", "mouthFrownLeft", "mouthFrownRight", "mouthDimpleLeft",
    "mouthDimpleRight", "mouthStretchLeft", "mouthStretchRight", "mouthRollLower", "mouthRollUpper",
    "mouthShrugLower", "mouthShrugUpper", "mouthPressLeft", "mouthPressRight", "mouthLowerDownLeft",
    "mouthLowerDownRight", "mouthUpperUpLeft", "mouthUpperUpRight", "browDownLeft", "browDownRight",
    "browInnerUp", "browOuterUpLeft", "browOuterUpRight", "cheekPuff", "cheekSquintLeft",
    "cheekSquintRight", "noseSneerLeft", "noseSneerRight", "tongueOut",
];

/// Control ids, bundle order, with the region they drive and the channel that drives them on
/// the synthetic rig.
const CONTROLS: [(&str, &str, &str); 12] = [
    ("lips_inner_vertical", "lower_face", "jawOpen"),
    ("lips_inner_horizontal", "lower_face", "mouthStretchLeft"),
    ("lip_corner_left", "lower_face", "mouthSmileLeft"),
    ("lip_corner_right", "lower_face", "mouthSmileRight"),
    ("upper_lip_protrusion", "lower_face", "mouthFunnel"),
    ("lower_lip_protrusion", "lower_face", "mouthPucker"),
    ("eyelid_left", "eyelids", "eyeWideLeft"),
    ("eyelid_right", "eyelids", "eyeWideRight"),
    ("brow_inner_left", "upper_face", "browOuterUpLeft"),
    ("brow_outer_left", "upper_face", "browDownLeft"),
    ("brow_inner_right", "upper_face", "browOuterUpRight"),
    ("brow_outer_right", "upper_face", "browDownRight"),
];

/// Neutral value of every synthetic control (cm).
pub const SYNTH_NEUTRAL: f32 = 0.5;
/// Receptive field of the synthetic networks (a 3-tap filter) is 1; the bundle says 4.
pub const SYNTH_RF: usize = 4;

fn region_outputs(region: &str) -> Vec<&'static str> {
    let prefixes: &[&str] = match region {
        "lower_face" => &["jaw", "mouth", "cheek", "noseSneer"],
        "eyelids" => &["eyeBlink", "eyeSquint", "eyeWide"],
        _ => &["brow"],
    };
    ARKIT.iter().copied().filter(|c| prefixes.iter().any(|p| c.starts_with(p))).collect()
}

/// A bundle with simple geometry: control `k` is the distance between landmarks `2k` and
/// `2k + 1`, `SYNTH_NEUTRAL` apart, and its driver channel moves `2k + 1` by 1 cm per unit.
pub fn synthetic_bundle() -> Bundle {
    Bundle::from_json(&synthetic_bundle_json().to_string()).expect("synthetic bundle is valid")
}

/// The `bundle.json` of [`synthetic_bundle`], to be varied by tests.
pub fn synthetic_bundle_json() -> serde_json::Value {
    let geo: Vec<&str> = ARKIT[..51].to_vec();
    let mut landmarks = Vec::new();
    for (k, (_, _, driver)) in CONTROLS.iter().enumerate() {
        let zero = vec![[0.0f64; 3]; geo.len()];
        let mut moving = zero.clone();
        let j = geo.iter().position(|c| c == driver).expect("driver has geometry");
        moving[j] = [0.0, 1.0, 0.0];
        landmarks.push(json!({"landmark": 2 * k, "vertex": 0, "neutral": [0.0, 0.0, 0.0], "deltas": zero}));
        landmarks.push(json!({"landmark": 2 * k + 1, "vertex": 0, "neutral": [0.0, SYNTH_NEUTRAL, 0.0], "deltas": moving}));
    }
    let controls: Vec<_> = CONTROLS
        .iter()
        .enumerate()
        .map(|(k, (id, region, _))| {
            json!({"id": id, "unit": "cm", "pairs": [[2 * k, 2 * k + 1]], "region": region,
                   "neutral": SYNTH_NEUTRAL, "typical_range": [0.0, 2.0]})
        })
        .collect();
    let regions: Vec<_> = ["lower_face", "eyelids", "upper_face"]
        .iter()
        .map(|r| {
            let mut inputs: Vec<&str> = CONTROLS.iter().filter(|c| c.1 == *r).map(|c| c.0).collect();
            if *r == "eyelids" {
                inputs.push("eyeLookDownLeft"); // a conditioning channel, as in the real bundle
            }
            json!({"name": r, "file": format!("{r}.onnx"), "sha256": "", "inputs": inputs,
                   "outputs": region_outputs(r), "input_name": "input", "output_name": "output"})
        })
        .collect();
    let pass: Vec<&str> = ARKIT.iter().copied().filter(|c| c.starts_with("eyeLook") || *c == "tongueOut").collect();
    json!({
        "format_version": 1, "name": "synthetic", "fps": 30.0, "window": 64, "padding_multiple": 8,
        "receptive_field": SYNTH_RF, "channels": ARKIT.to_vec(), "rotations": ["HeadYaw"], "pass_through": pass,
        "controls": controls,
        "closure": {"mouth_threshold_cm": 0.15, "eyelid_threshold_cm": 0.15, "mouth_closed_cm": 0.05, "eyelid_closed_cm": 0.03},
        "blink": {"duration_frames": 7},
        "geometry": {"units": "cm", "channels": geo, "landmarks": landmarks},
        "regions": regions,
    })
}

/// Networks for `synthetic_bundle`: each driver output is a 3-tap average of
/// `control − neutral` (so the rig measures the control back), other outputs are a small
/// smoothed function of the inputs. Fully convolutional with a receptive field of 1 frame.
pub fn synthetic_models(bundle: &Bundle) -> Models {
    Models::from_functions(bundle, synthetic_fns(bundle))
}

fn synthetic_fns(bundle: &Bundle) -> Vec<RegionFn> {
    bundle
        .regions
        .iter()
        .map(|r| {
            let drivers: Vec<Option<usize>> = r
                .outputs
                .iter()
                .map(|o| CONTROLS.iter().find(|c| c.2 == o).and_then(|c| r.inputs.iter().position(|i| i == c.0)))
                .collect();
            let f: RegionFn = Arc::new(move |x: ArrayView2<f32>| synthetic_net(x, &drivers));
            f
        })
        .collect()
}

/// What the networks of [`faulty_models`] do while their switch holds this value.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Fault {
    /// Behave like [`synthetic_models`].
    None = 0,
    /// Return NaN weights (a network that blows up numerically).
    NonFinite = 1,
    /// Panic (a crash inside inference).
    Panic = 2,
}

/// [`synthetic_models`] behind a switch that makes every network fail on demand: the "model
/// that throws" of the fault tests. Store a [`Fault`] as `u8` in `switch` to change it.
pub fn faulty_models(bundle: &Bundle, switch: Arc<AtomicU8>) -> Models {
    let fns = synthetic_fns(bundle)
        .into_iter()
        .zip(&bundle.regions)
        .map(|(healthy, r)| {
            let (switch, name) = (switch.clone(), r.name.clone());
            let f: RegionFn = Arc::new(move |x: ArrayView2<f32>| match switch.load(Ordering::SeqCst) {
                v if v == Fault::NonFinite as u8 => healthy(x).mapv(|_| f32::NAN),
                v if v == Fault::Panic as u8 => panic!("injected fault in {name}"),
                _ => healthy(x),
            });
            f
        })
        .collect();
    Models::from_functions(bundle, fns)
}

/// [`synthetic_models`] that add the frames every network call runs to `frames` (tests of how
/// much an edit recomputes).
pub fn counting_models(bundle: &Bundle, frames: Arc<AtomicUsize>) -> Models {
    let fns = synthetic_fns(bundle)
        .into_iter()
        .map(|net| {
            let frames = frames.clone();
            let f: RegionFn = Arc::new(move |x: ArrayView2<f32>| {
                frames.fetch_add(x.ncols(), Ordering::SeqCst);
                net(x)
            });
            f
        })
        .collect();
    Models::from_functions(bundle, fns)
}

/// An engine on [`synthetic_bundle`] whose networks fail on demand (see [`faulty_models`]).
pub fn faulty_engine(switch: Arc<AtomicU8>) -> crate::pipeline::engine::Engine {
    let bundle = synthetic_bundle();
    let models = faulty_models(&bundle, switch);
    crate::pipeline::engine::Engine::new(Arc::new(bundle), Arc::new(models)).expect("synthetic engine")
}

fn synthetic_net(x: ArrayView2<f32>, drivers: &[Option<usize>]) -> Array2<f32> {
    let t = x.ncols();
    let tap = |c: usize, j: usize| {
        let at = |j: isize| if j < 0 || j >= t as isize { 0.0 } else { x[[c, j as usize]] - SYNTH_NEUTRAL };
        let j = j as isize;
        (at(j - 1) + 2.0 * at(j) + at(j + 1)) / 4.0
    };
    Array2::from_shape_fn((drivers.len(), t), |(o, j)| match drivers[o] {
        Some(c) => tap(c, j),
        None => 0.05 * (0..x.nrows()).map(|c| tap(c, j)).sum::<f32>(),
    })
}

/// The committed default bundle directory, or None (with a message) when it is absent.
pub fn default_bundle_dir() -> Option<PathBuf> {
    let dir = std::env::var("FACEDIT_BUNDLE")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/default"));
    if dir.join("bundle.json").exists() {
        Some(dir)
    } else {
        eprintln!("skipping: no model bundle at {}", dir.display());
        None
    }
}

/// The default bundle and its test vectors, or None when absent.
pub fn default_bundle() -> Option<(Bundle, serde_json::Value)> {
    let dir = default_bundle_dir()?;
    let bundle = Bundle::load(&dir).expect("default bundle loads");
    let text = std::fs::read_to_string(dir.join("test_vectors.json")).expect("test_vectors.json");
    Some((bundle, serde_json::from_str(&text).expect("test vectors parse")))
}

/// A real take from the data directory, or None (with a message) when the directory is absent.
pub fn real_take(rel: &str) -> Option<crate::pipeline::Animation> {
    let path = crate::pipeline::data_dir().join("takes").join(rel);
    if !path.exists() {
        eprintln!("skipping: no data at {} (set FACEDIT_DATA)", path.display());
        return None;
    }
    let text = std::fs::read_to_string(&path).expect("take readable");
    Some(crate::pipeline::livelink::parse(&text, None).expect("take parses"))
}
