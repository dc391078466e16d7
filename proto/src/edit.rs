//! Edit operations and the request bodies of `POST /v1/edit` and `POST /v1/clean`.
//!
//! Frame indices are the caller's frames (the animation's own rate); ranges are `start..end`,
//! end exclusive. `ramp` is an ease-in/out of that many frames on each side of the range.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::anim::Animation;

/// One edit: an operation on one control over a frame range, or a preset built on those.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum EditOp {
    /// Set the control to `value` on every frame, or to `values` (one per frame of the range).
    Set {
        control: String,
        start: usize,
        end: usize,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schemars(range(min = 0, max = 100))]
        value: Option<f32>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        #[schemars(inner(range(min = 0, max = 100)))]
        values: Option<Vec<f32>>,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Add `amount` (in the control's unit) to the control.
    Offset {
        control: String,
        start: usize,
        end: usize,
        #[schemars(range(min = -100, max = 100))]
        amount: f32,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Scale the control's excursion from its neutral value by `factor` (1 leaves it, 0 sets
    /// the neutral value, 2 doubles the excursion).
    Scale {
        control: String,
        start: usize,
        end: usize,
        #[schemars(range(min = -100, max = 100))]
        factor: f32,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Smooth the control with a moving average of `radius` frames each side.
    Smooth {
        control: String,
        start: usize,
        end: usize,
        #[schemars(range(min = 1, max = 100000))]
        radius: usize,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Preset: close the mouth over the range (frames already closer stay as they are).
    CloseMouth {
        start: usize,
        end: usize,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Preset: open the mouth to `value` cm (inner lip distance).
    OpenMouth {
        start: usize,
        end: usize,
        #[schemars(range(min = 0, max = 100))]
        value: f32,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Preset: a blink: both eyelids closed over the range (lids already closer stay as they
    /// are), closing and opening over `ramp` frames on each side; `ramp` 0 means half the
    /// bundle's typical blink, as many frames as that lasts at the animation's rate. Where the
    /// take's gaze (`eyeLook*`) holds the rig's lids apart even at `eyeBlink` = 1, both eyes'
    /// gaze (`eyeLook*` and the eye rotation columns) is scaled toward straight ahead by one
    /// factor, the least that closes the lids, over the blink's ramp; lock any of those
    /// channels (or `eyelids`) to keep the gaze as it is.
    InsertBlink {
        start: usize,
        end: usize,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Preset: smile by `amount` (cm added to the mouth-corner controls).
    Smile {
        start: usize,
        end: usize,
        #[schemars(range(min = -100, max = 100))]
        amount: f32,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
    /// Preset: raise the brows by `amount` (cm).
    RaiseBrows {
        start: usize,
        end: usize,
        #[schemars(range(min = -100, max = 100))]
        amount: f32,
        #[serde(default)]
        #[schemars(range(max = 100000))]
        ramp: usize,
    },
}

impl EditOp {
    /// The frame range `start..end` and the `ramp` every op has.
    pub fn span(&self) -> (usize, usize, usize) {
        match *self {
            Self::Set { start, end, ramp, .. }
            | Self::Offset { start, end, ramp, .. }
            | Self::Scale { start, end, ramp, .. }
            | Self::Smooth { start, end, ramp, .. }
            | Self::CloseMouth { start, end, ramp }
            | Self::OpenMouth { start, end, ramp, .. }
            | Self::InsertBlink { start, end, ramp }
            | Self::Smile { start, end, ramp, .. }
            | Self::RaiseBrows { start, end, ramp, .. } => (start, end, ramp),
        }
    }

    /// The control this op edits; `None` for a preset (it names the controls it acts on).
    pub fn control(&self) -> Option<&str> {
        match self {
            Self::Set { control, .. } | Self::Offset { control, .. } | Self::Scale { control, .. } | Self::Smooth { control, .. } => {
                Some(control)
            }
            Self::CloseMouth { .. } | Self::OpenMouth { .. } | Self::InsertBlink { .. } | Self::Smile { .. } | Self::RaiseBrows { .. } => None,
        }
    }
}

/// The field of a JSON edit op that does not parse as an [`EditOp`], relative to the op
/// (`amount`, `op`), when one can be named. Serde reads a tagged enum through a buffer that
/// loses the path of an error inside it, so this asks the op itself: a missing or unknown
/// field is named by the error, otherwise it is the field whose removal changes the error.
pub fn op_error_field(op: &serde_json::Value) -> Option<String> {
    let fields = op.as_object()?;
    let message = serde_json::from_value::<EditOp>(op.clone()).err()?.to_string();
    if message.starts_with("unknown variant") || !fields.contains_key("op") {
        return Some("op".into());
    }
    for prefix in ["missing field `", "unknown field `"] {
        if let Some(name) = message.strip_prefix(prefix).and_then(|rest| rest.split('`').next()) {
            return Some(name.to_owned());
        }
    }
    let fails_the_same = |fields: serde_json::Map<String, serde_json::Value>| {
        serde_json::from_value::<EditOp>(fields.into()).err().is_some_and(|e| e.to_string() == message)
    };
    let key = fields.keys().filter(|k| *k != "op").find(|key| {
        let mut without = fields.clone();
        without.remove(*key);
        !fails_the_same(without)
    })?;
    // In an array (`values`), the first element that fails: the shortest prefix failing alike.
    let element = fields[key].as_array().and_then(|items| {
        (0..items.len()).find(|&i| {
            let mut prefix = fields.clone();
            prefix.insert(key.clone(), items[..=i].to_vec().into());
            fails_the_same(prefix)
        })
    });
    Some(match element {
        Some(i) => format!("{key}[{i}]"),
        None => key.clone(),
    })
}

/// Freezes channels, frames, or channels on frames: locked weights are returned unchanged.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Lock {
    /// Channel names to freeze (as the animation names them, or in either ARKit spelling), or
    /// region names (`lower_face`, `eyelids`, `upper_face`: every channel the region writes);
    /// empty means every channel.
    #[serde(default)]
    pub channels: Vec<String>,
    /// First locked frame; with `end`. Both absent means every frame.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<usize>,
    /// One past the last locked frame; with `start`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end: Option<usize>,
}

/// How edited regions are produced.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// original + f(edited) − f(original): detail the networks cannot reproduce survives, frames
    /// far from every edit are bit-identical, frames near one keep the edited region's control
    /// values (to 0.005 cm), no edits returns the input exactly.
    #[default]
    Preserve,
    /// The networks' output for the edited controls (the paper's system).
    Regenerate,
}

/// Body of `POST /v1/edit`: exactly one of `animation` or `animation_csv`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct EditRequest {
    /// The animation to edit, as JSON.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub animation: Option<Animation>,
    /// The animation to edit, as Live Link Face CSV text.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub animation_csv: Option<String>,
    /// Edits, applied in order (each acts on the result of the previous ones).
    #[serde(default)]
    pub edits: Vec<EditOp>,
    /// Locks, applied after every edit.
    #[serde(default)]
    pub locks: Vec<Lock>,
    /// `preserve` (default) or `regenerate`.
    #[serde(default)]
    pub mode: Mode,
}

/// The query of a route that takes no parameter: any is refused, naming it, so that a
/// misplaced option (`/v1/edit?mode=regenerate`) is not ignored silently.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

/// Query of the `/v1/session` upgrade: only the API key, for clients that cannot set a header
/// on a WebSocket (browsers).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionParams {
    /// The API key (`Authorization: Bearer` does the same).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub api_key: Option<String>,
}

/// Query of `POST /v1/clean` (`?strength=0.5`); the body is the animation, JSON or CSV.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CleanQuery {
    /// 0 returns the input, 1 (default) the fully cleaned animation; in between blends.
    #[serde(default = "full_strength")]
    #[schemars(range(min = 0, max = 1))]
    pub strength: f32,
}

impl Default for CleanQuery {
    fn default() -> Self {
        Self {
            strength: full_strength(),
        }
    }
}

fn full_strength() -> f32 {
    1.0
}
