//! Test helpers: a self-deleting temporary directory and a tiny Live Link Face CSV generator.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use facedit_service::pipeline::livelink::CAPTURE_COLUMNS;

/// A fresh directory under the system temp dir, removed on drop.
pub struct TempDir(PathBuf);

impl TempDir {
    /// Creates `<tmp>/facedit-cli-<tag>-<pid>-<n>`.
    pub fn new(tag: &str) -> Self {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let path = std::env::temp_dir().join(format!("facedit-cli-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create temp dir");
        Self(path)
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A synthetic Live Link Face take: `frames` rows at 30 fps of smooth, in-range weights (a jaw
/// that opens and closes, periodic blinks), deterministic in `seed`.
pub fn livelink_csv(frames: usize, seed: u32) -> String {
    let mut out = String::from("Timecode,BlendShapeCount");
    for name in CAPTURE_COLUMNS {
        let _ = write!(out, ",{name}");
    }
    out.push('\n');
    for t in 0..frames {
        let (s, f) = (t / 30, t % 30);
        let _ = write!(out, "10:00:{:02}:{:02}.{:03},61", s % 60, f, (t * 7) % 1000);
        for c in 0..CAPTURE_COLUMNS.len() {
            let phase = (t as f32) * 0.07 + (c as f32) * 0.37 + seed as f32;
            let w = 0.3 + 0.25 * phase.sin();
            let _ = write!(out, ",{w:.6}");
        }
        out.push('\n');
    }
    out
}
