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
    /// Frames each side that an output frame depends on; an edit recomputes at least this far.
    pub receptive_field: usize,
    /// The ARKit channels, canonical order.
    pub channels: Vec<String>,
    /// Channels the service never changes.
    pub pass_through: Vec<String>,
    /// The editable controls, in bundle order.
    pub controls: Vec<ControlInfo>,
    /// The face regions, each with its own network.
    pub regions: Vec<RegionInfo>,
    /// The preset edit operations (`op` values of an edit besides set/offset/scale/smooth).
    pub presets: Vec<String>,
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
}

/// Identity of the loaded bundle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BundleVersion {
    pub name: String,
    pub format_version: u32,
    pub created: String,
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
