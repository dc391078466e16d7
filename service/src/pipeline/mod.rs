//! The pure editing pipeline: arrays in, arrays out, no HTTP.
//!
//! # Layout
//! - [`anim`]: `Animation` and `ControlCurves`, the data that flows through.
//! - [`names`]: column names (PascalCase / camelCase) -> canonical channel indices.
//! - [`livelink`]: Live Link Face CSV ⇄ `Animation`.
//! - [`resample`]: caller frame times ⇄ the model's uniform grid.
//! - [`controls`]: `ControlRig`, weights -> control curves (cm) on the reference geometry.
//! - [`edit`]: edit operations, presets and locks on control curves.
//! - [`engine`]: `Engine` (controls, edit, clean, synthesize) and `PipelineError`.
//! - `project`: the fidelity correction's output-space projection of one frame.
//! - [`session`]: `EditSession`, incremental recomputation for one WebSocket session.
//!
//! Data flow of an edit: names mapped -> controls measured at the caller's rate -> edits applied
//! -> curves resampled to the model rate -> per-region networks on the windows around the edits
//! -> composed (preserve or regenerate) -> resampled back -> the caller's names and order.

pub mod anim;
pub mod controls;
pub mod edit;
pub mod engine;
pub mod livelink;
pub mod names;
mod project;
pub mod resample;
pub mod session;
#[doc(hidden)]
pub mod testutil;

pub use anim::{Animation, ControlCurves, LostRow};
pub use controls::ControlRig;
pub use edit::{Edit, EditOp, EditRequest, FrameRange, Lock, Mode, Preset, SetValue};
pub use engine::{Engine, PipelineError};
pub use session::{EditSession, FrameWindow};

/// The data root for tests and tools: `$FACEDIT_DATA`, default `../shared/data` relative to the
/// repository root (relative values are resolved against the repository root too).
pub fn data_dir() -> std::path::PathBuf {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let value = std::env::var("FACEDIT_DATA").unwrap_or_else(|_| "../shared/data".to_owned());
    let path = std::path::PathBuf::from(value);
    if path.is_absolute() { path } else { repo.join(path) }
}
