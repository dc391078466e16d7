//! Fuzzes the JSON body decoders: every REST body type through the service's own decoder
//! (`http::extract::parse_json`, serde_json + serde_path_to_error), then the checks at the HTTP
//! edge (`http::convert`, `script`) against a rig, as the handlers run them. Refusals are fine; panics not.
#![no_main]

use std::sync::OnceLock;

use facedit_proto as wire;
use std::sync::Arc;

use facedit_service::http::convert;
use facedit_service::http::extract::parse_json;
use facedit_service::pipeline::{testutil, Engine};
use facedit_service::script::{self, EditTarget};
use libfuzzer_sys::fuzz_target;

/// An engine on the synthetic bundle, built once.
fn engine() -> &'static Engine {
    static ENGINE: OnceLock<Engine> = OnceLock::new();
    ENGINE.get_or_init(|| {
        let bundle = testutil::synthetic_bundle();
        let models = testutil::synthetic_models(&bundle);
        Engine::new(Arc::new(bundle), Arc::new(models)).expect("engine")
    })
}

fuzz_target!(|data: &[u8]| {
    let engine = engine();
    if let Ok(anim) = parse_json::<wire::Animation>(data) {
        let _ = convert::animation_in(anim, 36_000);
    }
    if let Ok(curves) = parse_json::<wire::ControlCurves>(data) {
        let _ = convert::curves_in(curves, engine.rig(), 36_000);
    }
    let _ = parse_json::<wire::CleanQuery>(data);
    let Ok(req) = parse_json::<wire::EditRequest>(data) else { return };
    let Some(anim) = req.animation.and_then(|a| convert::animation_in(a, 36_000).ok()) else { return };
    let Ok(target) = EditTarget::of(engine, &anim, 1000) else { return };
    let _ = script::edit_request(&req.edits, &req.locks, script::mode(req.mode), &target, "edits");
});
