//! `GET /v1/rig` and `GET /v1/rig/geometry`: the reference rig for the editor's 3-D face.
//!
//! Both bodies are built once, when the rig is installed ([`RigBodies::of`]); a request only
//! clones a handle. Without `--rig-dir` both routes answer 404 `not_found` with a message that
//! says so (the route exists, the rig does not).

use axum::body::Bytes;
use axum::extract::State;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};
use facedit_proto as wire;

use super::error::AppError;
use super::extract::Json;
use crate::pipeline::names::canonical_index;
use crate::rig::Rig;
use crate::AppState;

/// Where the geometry is served.
pub const GEOMETRY_PATH: &str = "/v1/rig/geometry";

/// The two answers of a loaded rig, encoded once.
#[derive(Debug, Clone)]
pub struct RigBodies {
    /// `GET /v1/rig`.
    pub info: wire::RigInfo,
    /// `GET /v1/rig/geometry` (layout: [`wire::rig`]).
    pub geometry: Bytes,
}

impl RigBodies {
    /// Converts `rig` to its wire forms.
    pub fn of(rig: &Rig) -> Self {
        let geometry = wire::RigGeometry {
            neutral: rig.neutral.iter().flatten().copied().collect(),
            triangles: rig.triangles.iter().flatten().copied().collect(),
            shapes: rig
                .shapes
                .iter()
                .map(|s| wire::SparseDelta {
                    indices: s.indices.clone(),
                    deltas: s.deltas.iter().flatten().copied().collect(),
                })
                .collect(),
        };
        let bytes = Bytes::from(geometry.encode());
        let (bounds_min, bounds_max) = rig.bounds();
        let info = wire::RigInfo {
            vertices: rig.neutral.len() as u32,
            triangles: rig.triangles.len() as u32,
            shapes: rig.shapes.iter().map(|s| s.name.clone()).collect(),
            units: "m".into(),
            axes: "+x the face's own left, +y up, +z out of the face (towards the viewer)".into(),
            bounds_min,
            bounds_max,
            geometry: GEOMETRY_PATH.into(),
            geometry_bytes: bytes.len() as u64,
        };
        Self {
            info,
            geometry: bytes,
        }
    }

    /// Shape names that are not among `channels` (compared as the pipeline compares names): no
    /// animation drives them, so they never move in the editor.
    pub fn unknown_shapes(&self, channels: &[String]) -> Vec<&str> {
        let known = |name: &&String| canonical_index(channels, name).is_some();
        self.info
            .shapes
            .iter()
            .filter(|n| !known(n))
            .map(String::as_str)
            .collect()
    }

    /// Logs [`RigBodies::unknown_shapes`], if any (once the bundle is loaded).
    pub fn warn_unknown_shapes(&self, channels: &[String]) {
        let unknown = self.unknown_shapes(channels);
        if !unknown.is_empty() {
            tracing::warn!(shapes = ?unknown, "rig shapes that are not bundle channels never move");
        }
    }
}

/// `GET /v1/rig`: vertex and triangle counts, shape names, units, bounds.
pub async fn describe_rig(
    State(state): State<AppState>,
    _: super::extract::JsonOnly,
    _: super::extract::Query<wire::NoParams>,
) -> Result<Json<wire::RigInfo>, AppError> {
    let rig = state.rig.as_ref().ok_or(AppError::NoRig)?;
    Ok(Json(rig.info.clone()))
}

/// `GET /v1/rig/geometry`: the binary mesh and sparse blendshape deltas.
pub async fn rig_geometry(State(state): State<AppState>, _: super::extract::Query<wire::NoParams>) -> Result<Response, AppError> {
    let rig = state.rig.as_ref().ok_or(AppError::NoRig)?;
    let content_type = [(
        header::CONTENT_TYPE,
        HeaderValue::from_static(wire::OCTET_STREAM),
    )];
    Ok((content_type, rig.geometry.clone()).into_response())
}

#[cfg(test)]
mod tests;
