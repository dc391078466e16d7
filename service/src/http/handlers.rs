//! The REST handlers: decode, call the pipeline off the async threads, encode. Nothing else.

use axum::extract::State;
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use facedit_proto as wire;

use super::convert;
use super::error::AppError;
use super::extract::{animation_source, AnimationBody, AnimationReply, Format, Json, JsonOnly, Query};
use crate::pipeline::{livelink, PipelineError};
use crate::script;
use crate::AppState;

/// `POST /v1/controls`: animation (JSON or CSV) → control curves at the animation's rate.
pub async fn measure_controls(
    State(state): State<AppState>,
    _: JsonOnly,
    _: Query<wire::NoParams>,
    body: AnimationBody,
) -> Result<Json<wire::ControlCurves>, AppError> {
    let engine = state.engine()?;
    let anim = body.anim;
    let curves = state
        .inference
        .run("controls", anim.len(), move || engine.controls(&anim))
        .await?;
    Ok(Json(convert::curves_out(&curves)))
}

/// `POST /v1/edit`: animation + edits + locks + mode → edited animation (JSON, or CSV on
/// `Accept: text/csv` or when the animation came as `animation_csv`).
pub async fn edit_animation(
    State(state): State<AppState>,
    headers: HeaderMap,
    _: Query<wire::NoParams>,
    Json(req): Json<wire::EditRequest>,
) -> Result<AnimationReply, AppError> {
    let engine = state.engine()?;
    let (anim, format) =
        animation_source(req.animation, req.animation_csv, state.config.max_frames)?;
    let reply = Format::accepted(&headers, format)?;
    let target = script::EditTarget::of(&engine, &anim, state.config.max_edits).map_err(|e| in_edit_request(e, format))?;
    let edit = script::edit_request(&req.edits, &req.locks, script::mode(req.mode), &target, "edits")?;
    let frames = anim.len();
    let out = state
        .inference
        .run("edit", frames, move || engine.edit(&anim, &edit).map_err(|e| in_edit_request(e, format)))
        .await?;
    Ok(AnimationReply { anim: out, format: reply })
}

/// The pipeline names an animation's fields as if it were the whole body (`frames[3][0]`); in an
/// edit request it is `animation` or `animation_csv`. Lock errors keep their own path.
fn in_edit_request(err: PipelineError, format: Format) -> PipelineError {
    match &err {
        PipelineError::Invalid { field, .. } if !field.starts_with("locks") => err.within(format.body_field()),
        _ => err,
    }
}

/// `POST /v1/clean?strength=s`: a noisy tracked animation → cleaned through controls →
/// regressor → autoencoder, blended with the input by `strength` (0–1, default 1).
pub async fn clean_animation(
    State(state): State<AppState>,
    Query(q): Query<wire::CleanQuery>,
    body: AnimationBody,
) -> Result<AnimationReply, AppError> {
    if !(0.0..=1.0).contains(&q.strength) {
        return Err(AppError::invalid(
            "strength",
            "strength must be between 0 and 1",
        ));
    }
    let engine = state.engine()?;
    let anim = body.anim;
    let out = state
        .inference
        .run("clean", anim.len(), move || engine.clean(&anim, q.strength))
        .await?;
    Ok(AnimationReply {
        anim: out,
        format: body.reply,
    })
}

/// `POST /v1/synthesize`: control curves → animation (the 52 ARKit channels, canonical order; as
/// CSV, laid out as a Live Link Face capture, rotations at 0).
pub async fn synthesize_animation(
    State(state): State<AppState>,
    headers: HeaderMap,
    _: Query<wire::NoParams>,
    Json(curves): Json<wire::ControlCurves>,
) -> Result<AnimationReply, AppError> {
    let reply = Format::accepted(&headers, Format::Json)?;
    let engine = state.engine()?;
    let curves = convert::curves_in(curves, engine.rig(), state.config.max_frames)?;
    let frames = curves.frames.nrows();
    let out = state
        .inference
        .run("synthesize", frames, move || engine.synthesize(&curves))
        .await?;
    let out = match reply {
        Format::Csv => livelink::synthesized_take(out),
        Format::Json => out,
    };
    Ok(AnimationReply { anim: out, format: reply })
}

/// `GET /v1/model`: regions, controls with units and typical ranges, fps, geometry.
pub async fn describe_model(
    State(state): State<AppState>,
    _: JsonOnly,
    _: Query<wire::NoParams>,
) -> Result<Json<wire::ModelInfo>, AppError> {
    Ok(Json(convert::model_info(state.engine()?.bundle())))
}

/// `GET /v1/version`: service, API and bundle versions.
pub async fn report_version(State(state): State<AppState>, _: JsonOnly, _: Query<wire::NoParams>) -> Json<wire::VersionInfo> {
    let bundle = state
        .engine()
        .ok()
        .map(|e| convert::bundle_version(e.bundle()));
    Json(wire::VersionInfo {
        service: env!("CARGO_PKG_NAME").into(),
        version: env!("CARGO_PKG_VERSION").into(),
        api: wire::API_VERSION.into(),
        bundle,
        limits: wire::ServiceLimits {
            max_body_bytes: state.config.max_body_bytes,
            max_frames: state.config.max_frames,
            max_edits: state.config.max_edits,
        },
    })
}

/// `GET /v1/openapi.json`: the committed OpenAPI document.
pub async fn openapi_document(_: JsonOnly, _: Query<wire::NoParams>) -> Response {
    (
        [(header::CONTENT_TYPE, wire::JSON)],
        wire::schema::OPENAPI_JSON,
    )
        .into_response()
}

/// `GET /healthz`: the process is up (says nothing of the model).
pub async fn liveness() -> Json<wire::Health> {
    Json(wire::Health {
        status: "ok".into(),
    })
}

/// `GET /readyz`: 200 once the bundle is loaded, 503 before and again during shutdown.
pub async fn readiness(State(state): State<AppState>) -> (StatusCode, Json<wire::Readiness>) {
    let ready = state.is_ready();
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(wire::Readiness { ready }))
}
