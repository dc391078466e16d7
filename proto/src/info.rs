//! Bodies of `GET /v1/model`, `GET /v1/version`, `GET /healthz` and `GET /readyz`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// What the loaded bundle can do: its rate, channels, controls and regions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ModelInfo {
    /// Bundle name (`facedit-default`).
    pub name: String,
    /// The model frame rate; requests at other rates are resampled to and from it.
    pub fps: f64,
    /// Training window of the networks, in model frames.
    pub window: usize,
    /// Network inputs are padded to a multiple of this many model frames.
    pub padding_multiple: usize,
    /// Frames each side that an output frame depends on; an edit recomputes at least this far.
    pub receptive_field: usize,
    /// The ARKit channels, canonical order.
    pub channels: Vec<String>,
    /// Channels no network writes. Only the gaze (`eyeLook*`, with the eye rotation columns)
    /// ever changes: scaled toward straight ahead where an edit closes lids it holds apart.
    pub pass_through: Vec<String>,
    /// The editable controls, in bundle order.
    pub controls: Vec<ControlInfo>,
    /// The face regions, each with its own network.
    pub regions: Vec<RegionInfo>,
    /// The preset edit operations (`op` values of an edit besides set/offset/scale/smooth).
    pub presets: Vec<String>,
    /// Closure thresholds and preset targets, in cm.
    pub closure: ClosureInfo,
    /// Typical blink.
    pub blink: BlinkInfo,
    /// Landmark geometry of the reference rig, to measure controls client-side.
    pub geometry: GeometryInfo,
}

/// Closure thresholds (a control below them means closed) and preset targets, in cm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ClosureInfo {
    pub mouth_threshold_cm: f32,
    pub eyelid_threshold_cm: f32,
    pub mouth_closed_cm: f32,
    pub eyelid_closed_cm: f32,
}

/// The typical blink of the training takes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BlinkInfo {
    /// Length at the model rate, in frames.
    pub duration_frames: usize,
}

/// Landmark geometry: `pose = neutral + Σ_j w_j · deltas[j]`, `w_j` the weight of `channels[j]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GeometryInfo {
    pub units: String,
    pub channels: Vec<String>,
    pub landmarks: Vec<LandmarkInfo>,
}

/// One landmark of the reference rig (68-point numbering).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LandmarkInfo {
    pub landmark: u32,
    pub neutral: [f64; 3],
    /// One displacement per geometry channel.
    pub deltas: Vec<[f64; 3]>,
}

/// One editable control curve.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ControlInfo {
    /// The control id used in edits and control curves.
    pub id: String,
    /// Unit of the values (`cm`).
    pub unit: String,
    /// Region whose network reads it.
    pub region: String,
    /// Landmark pairs (68-point numbering); the control is their mean distance.
    pub pairs: Vec<[u32; 2]>,
    /// Value on the rig's neutral pose.
    pub neutral: f32,
    /// 1st and 99th percentile over the real training takes.
    pub typical_range: [f32; 2],
    /// What it measures.
    pub description: String,
}

/// One face region and its network's inputs and outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RegionInfo {
    pub name: String,
    /// Control ids (and conditioning channels) the network reads.
    pub inputs: Vec<String>,
    /// ARKit channels the network writes.
    pub outputs: Vec<String>,
    /// Frames (at the model rate) each side that an output frame depends on: an edit changes
    /// this region's output at most this far from the edited frames.
    pub receptive_field: usize,
}

/// Body of `GET /v1/version`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VersionInfo {
    /// Crate name of the service.
    pub service: String,
    /// Crate version of the service.
    pub version: String,
    /// API version (`v1`).
    pub api: String,
    /// The loaded bundle, or null while it loads.
    pub bundle: Option<BundleVersion>,
    /// What this instance accepts (its configuration): a client can refuse a request the
    /// service would refuse before sending it.
    pub limits: ServiceLimits,
}

/// The request limits an instance enforces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ServiceLimits {
    /// Largest request body and WebSocket message, in bytes (413 / `payload_too_large` past it).
    pub max_body_bytes: usize,
    /// Most frames in one animation or control-curve body.
    pub max_frames: usize,
    /// Most edit operations, and most locks, in one request.
    pub max_edits: usize,
}

/// Identity of the loaded bundle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BundleVersion {
    pub name: String,
    pub format_version: u32,
    pub created: String,
    /// Hex SHA-256 of the bundle's `bundle.json`, which pins every network by its own SHA-256:
    /// two servers answer alike when this is equal (batch re-runs compare it).
    pub sha256: String,
}

/// Body of `GET /healthz`: the process is up.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Health {
    /// Always `ok`.
    pub status: String,
}

/// Body of `GET /readyz`: 200 when ready, 503 while loading or shutting down.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Readiness {
    pub ready: bool,
}
