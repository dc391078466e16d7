//! Rig loading: the real ARKit rig of the data directory, and directories that must be refused.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::*;
use crate::pipeline::testutil::{default_bundle_dir, ARKIT};

/// The data directory's ARKit rig, or None (with a message) when it is absent.
pub(crate) fn real_rig_dir() -> Option<PathBuf> {
    let dir = crate::pipeline::data_dir().join("rig/arkit");
    if dir.join("Neutral.obj").exists() {
        Some(dir)
    } else {
        eprintln!("skipping: no rig at {} (set FACEDIT_DATA)", dir.display());
        None
    }
}

/// A fresh temporary directory holding `files` (name, text).
fn rig_dir(files: &[(&str, &str)]) -> PathBuf {
    static N: AtomicUsize = AtomicUsize::new(0);
    let n = N.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("facedit-rig-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    for (name, text) in files {
        std::fs::write(dir.join(name), text).expect("write");
    }
    dir
}

const NEUTRAL: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n";
const JAW: &str = "v 0 -0.5 0\nv 1 0 0\nv 0 1 0\nv 1 1 0.25\nf 1 2 3\nf 2 4 3\n";

#[test]
fn the_arkit_rig_loads() {
    let Some(dir) = real_rig_dir() else { return };
    let rig = Rig::load(&dir).expect("the ARKit rig loads");
    assert_eq!(
        (rig.neutral.len(), rig.triangles.len(), rig.shapes.len()),
        (1220, 2304, 51)
    );
    let names: Vec<&str> = rig.shapes.iter().map(|s| s.name.as_str()).collect();
    assert!(names.iter().all(|n| ARKIT.contains(n)), "{names:?}");
    assert!(!names.contains(&"tongueOut"));
    assert!(names.windows(2).all(|w| w[0] < w[1]), "sorted");
    let shape = |n: &str| rig.shapes.iter().find(|s| s.name == n).expect(n);
    // +x is the face's left: eyeBlinkLeft moves vertices at x ≈ +3 cm, downwards mostly.
    let blink = shape("eyeBlinkLeft");
    let mean_x = blink
        .indices
        .iter()
        .map(|&i| rig.neutral[i as usize][0])
        .sum::<f32>()
        / blink.indices.len() as f32;
    assert!(
        (0.02..0.05).contains(&mean_x),
        "eyeBlinkLeft at x = {mean_x}"
    );
    let jaw = shape("jawOpen");
    let lowest = jaw.deltas.iter().map(|d| d[1]).fold(0.0, f32::min);
    assert!(lowest < -0.02, "jawOpen moves the chin {lowest} m");
    assert!(jaw.indices.windows(2).all(|w| w[0] < w[1]) && jaw.indices.len() < 1220);
    let (lo, hi) = rig.bounds();
    assert!(
        lo[0] < -0.05 && hi[0] > 0.05 && (hi[0] + lo[0]).abs() < 1e-4,
        "{lo:?} {hi:?}"
    );
}

#[test]
fn the_arkit_rig_names_are_bundle_channels() {
    let (Some(dir), Some(bundle)) = (real_rig_dir(), default_bundle_dir()) else {
        return;
    };
    let rig = Rig::load(&dir).expect("rig");
    let bundle = crate::bundle::Bundle::load(&bundle).expect("bundle");
    let bodies = crate::http::rig::RigBodies::of(&rig);
    assert_eq!(bodies.unknown_shapes(&bundle.channels), Vec::<&str>::new());
    let other = vec!["JawOpen".to_owned()];
    assert_eq!(bodies.unknown_shapes(&other).len(), 50);
}

#[test]
fn a_small_rig_keeps_only_moved_vertices() {
    let dir = rig_dir(&[
        ("Neutral.obj", NEUTRAL),
        ("JawOpen.obj", JAW),
        ("LICENSE", "x"),
        ("eyeBlinkLeft.obj", NEUTRAL),
    ]);
    let rig = Rig::load(&dir).expect("loads");
    assert_eq!(rig.triangles, vec![[0, 1, 2], [1, 3, 2]]);
    let names: Vec<&str> = rig.shapes.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["eyeBlinkLeft", "jawOpen"]);
    assert_eq!(rig.shapes[0].indices, Vec::<u32>::new());
    assert_eq!(rig.shapes[1].indices, vec![0, 3]);
    assert_eq!(
        rig.shapes[1].deltas,
        vec![[0.0, -0.5, 0.0], [0.0, 0.0, 0.25]]
    );
    // A shape without faces takes the neutral's.
    let bare = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\n";
    assert!(Rig::load(&rig_dir(&[("Neutral.obj", NEUTRAL), ("jawOpen.obj", bare)])).is_ok());
}

/// Loads `files` and returns the error's message, which must name `needle`.
fn refused(files: &[(&str, &str)], needle: &str) -> RigError {
    let err = Rig::load(&rig_dir(files)).expect_err("must be refused");
    assert!(
        err.to_string().contains(needle),
        "{err} (wanted {needle:?})"
    );
    err
}

#[test]
fn bad_rig_directories_are_refused_clearly() {
    let err = Rig::load(Path::new("/nonexistent/facedit-rig")).expect_err("missing dir");
    assert!(
        matches!(err, RigError::Io { .. }) && err.to_string().contains("/nonexistent/facedit-rig"),
        "{err}"
    );
    refused(&[("jawOpen.obj", JAW)], "no Neutral.obj");
    refused(&[("Neutral.obj", NEUTRAL)], "no blendshape");
    refused(
        &[("Neutral.obj", "v 0 0 0\n"), ("jawOpen.obj", "v 0 0 0\n")],
        "needs vertices and triangles",
    );
    let short = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
    refused(
        &[("Neutral.obj", NEUTRAL), ("jawOpen.obj", short)],
        "has 3 vertices, the neutral has 4",
    );
    let flipped = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 3 2\nf 2 4 3\n";
    refused(
        &[("Neutral.obj", NEUTRAL), ("jawOpen.obj", flipped)],
        "faces differ",
    );
    let err = refused(
        &[
            ("Neutral.obj", NEUTRAL),
            ("jawOpen.obj", "v 0 0 0\nv 1 0 zero\n"),
        ],
        "line 2",
    );
    assert!(err.to_string().contains("jawOpen.obj"), "{err}");
    refused(
        &[("Neutral.obj", NEUTRAL), ("jaw-open.obj", JAW)],
        "not a channel name",
    );
    refused(
        &[
            ("Neutral.obj", NEUTRAL),
            ("JawOpen.obj", JAW),
            ("jawOpen.obj", JAW),
        ],
        "appears twice",
    );
    refused(
        &[("Neutral.obj", NEUTRAL), ("jawOpen.obj", "\u{0}\u{ff}")],
        "jawOpen.obj",
    );
}

#[test]
fn a_truncated_copy_of_the_real_rig_is_refused() {
    let Some(real) = real_rig_dir() else { return };
    let neutral = std::fs::read_to_string(real.join("Neutral.obj")).expect("neutral");
    let jaw = std::fs::read_to_string(real.join("jawOpen.obj")).expect("jawOpen");
    // Cut in the middle of a vertex line, as an interrupted copy would.
    let cut = &jaw[..jaw.len() / 3];
    let cut = &cut[..cut.rfind("\nv ").expect("a vertex line") + 5];
    let err = refused(
        &[("Neutral.obj", &neutral), ("jawOpen.obj", cut)],
        "jawOpen.obj",
    );
    assert!(
        matches!(err, RigError::Obj { .. } | RigError::VertexCount { .. }),
        "{err}"
    );
}

#[test]
fn discover_prefers_the_flag_and_falls_back_to_the_data_directory() {
    let good = rig_dir(&[("Neutral.obj", NEUTRAL), ("jawOpen.obj", JAW)]);
    let bad = rig_dir(&[("Neutral.obj", NEUTRAL)]);
    let nowhere = rig_dir(&[]);
    // An explicit directory must load.
    assert!(Rig::discover(Some(&good), &nowhere).unwrap().is_some());
    assert!(matches!(Rig::discover(Some(&bad), &nowhere), Err(RigError::NoShapes { .. })));
    // Without the flag: the data directory's rig/arkit, if any; a bad one there means no rig.
    assert_eq!(Rig::discover(None, &nowhere).unwrap(), None);
    let data = rig_dir(&[]);
    std::fs::create_dir_all(data.join("rig")).unwrap();
    std::fs::rename(&good, data.join("rig/arkit")).unwrap();
    assert_eq!(Rig::discover(None, &data).unwrap().map(|r| r.shapes.len()), Some(1));
    std::fs::remove_dir_all(data.join("rig/arkit")).unwrap();
    std::fs::rename(&bad, data.join("rig/arkit")).unwrap();
    assert_eq!(Rig::discover(None, &data).unwrap(), None);
    for d in [data, nowhere] {
        let _ = std::fs::remove_dir_all(d);
    }
}
