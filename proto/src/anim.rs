//! Animations and control curves as they travel over the wire.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// An animation: one row of blendshape weights per frame, one column per name.
///
/// Names are ARKit camelCase (`jawOpen`) or Live Link Face PascalCase (`JawOpen`); unknown names
/// (head rotations, custom channels) are carried through unchanged. The answer keeps the caller's
/// names, order, frame rate and length.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Animation {
    /// Frames per second, from 1 to 1000.
    #[schemars(range(min = 1, max = 1000))]
    pub fps: f64,
    /// Channel names, one per column, none blank, no two naming the same channel.
    pub names: Vec<String>,
    /// `frames[t][c]`: the weight of channel `names[c]` at frame `t`; every row has `names.len()`
    /// finite values.
    pub frames: Vec<Vec<f32>>,
    /// Live Link Face timecodes, one per frame, written back unchanged (present when the
    /// animation came from CSV). They must increase and give the frame rate `fps` says (within
    /// 1%; a take shorter than a second at any standard timecode rate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timecodes: Option<Vec<String>>,
}

/// Control curves: one row per frame, one column per control id (see `GET /v1/model`).
///
/// Values are in the control's unit (centimetres for the distance controls).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControlCurves {
    /// Frames per second, from 1 to 1000.
    #[schemars(range(min = 1, max = 1000))]
    pub fps: f64,
    /// Control ids, one per column.
    pub names: Vec<String>,
    /// `frames[t][k]`: the value of control `names[k]` at frame `t`, a distance in [0, 100] cm.
    pub frames: Vec<Vec<f32>>,
    /// The timecodes of the animation they were measured on, one per frame (present when it
    /// had them): `POST /v1/synthesize` keeps its timing, dropped frames included, and writes
    /// them into its answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timecodes: Option<Vec<String>>,
}
