//! Wire types of the facedit service: REST bodies and WebSocket messages under `/v1`.
//!
//! No logic lives here beyond (de)serialisation; the service converts these types to its pipeline
//! types at the HTTP edge, and tests build their requests from them.
//!
//! # Layout
//! - [`anim`]: animations (blendshape weights per frame) and control curves.
//! - [`edit`]: edit operations, presets, locks and the edit / clean request bodies.
//! - [`info`]: model description, version, health and readiness bodies.
//! - [`error`]: the one error body every 4xx / 5xx answer carries.
//! - [`rig`]: the reference rig's description and its binary mesh / blendshape layout.
//! - [`ws`]: the WebSocket session messages and the binary frame layout.
//! - [`schema`]: builds the OpenAPI document and the WebSocket JSON Schema from these types;
//!   the committed `openapi.json` and `ws.schema.json` are checked against it by tests.

pub mod anim;
pub mod edit;
pub mod error;
pub mod info;
pub mod rig;
pub mod schema;
pub mod ws;

#[cfg(test)]
mod tests;

pub use anim::{Animation, ControlCurves};
pub use edit::{op_error_field, CleanQuery, EditOp, EditRequest, Lock, Mode, NoParams, SessionParams};
pub use error::{ErrorBody, ErrorCode, ErrorDetail};
pub use info::{
    BlinkInfo, BundleVersion, ClosureInfo, ControlInfo, GeometryInfo, Health, LandmarkInfo,
    ModelInfo, Readiness, RegionInfo, ServiceLimits, VersionInfo,
};
pub use rig::{RigGeometry, RigInfo, SparseDelta};
pub use ws::{BinaryFrames, ClientMessage, ExportFormat, ServerMessage, SessionOptions};

/// The API version every route is mounted under (`/v1/...`).
pub const API_VERSION: &str = "v1";

/// The media type of JSON bodies.
pub const JSON: &str = "application/json";

/// The media type of Live Link Face CSV bodies.
pub const CSV: &str = "text/csv";

/// The response header naming the model behind an answer: the hex SHA-256 of the bundle's
/// `bundle.json` (`GET /v1/version`'s `bundle.sha256`). Every answer of an instance with its
/// bundle loaded carries it, so a client of several replicas knows which model made each one.
pub const BUNDLE_HEADER: &str = "x-facedit-bundle-sha256";

/// The media type of binary bodies (`GET /v1/rig/geometry`).
pub const OCTET_STREAM: &str = "application/octet-stream";
