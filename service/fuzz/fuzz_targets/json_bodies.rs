//! Fuzzes the JSON body decoders: every REST body type through the service's own decoder
//! (`http::extract::parse_json`, serde_json + serde_path_to_error), then the checks at the HTTP
//! edge (`http::convert`, `script`) against a rig, as the handlers run them. Refusals are fine; panics not.
#![no_main]

use std::sync::OnceLock;

use facedit_proto as wire;
use facedit_service::bundle::Bundle;
use facedit_service::http::convert;
use facedit_service::http::extract::parse_json;
use facedit_service::pipeline::controls::ControlRig;
use facedit_service::pipeline::testutil;
use facedit_service::script::{self, EditTarget};
use libfuzzer_sys::fuzz_target;

/// The synthetic bundle and its rig, built once.
fn rig() -> &'static (Bundle, ControlRig) {
    static RIG: OnceLock<(Bundle, ControlRig)> = OnceLock::new();
    RIG.get_or_init(|| {
        let bundle = testutil::synthetic_bundle();
        let rig = ControlRig::from_bundle(&bundle);
        (bundle, rig)
    })
}

fuzz_target!(|data: &[u8]| {
    let (_, rig) = rig();
    if let Ok(anim) = parse_json::<wire::Animation>(data) {
        let _ = convert::animation_in(anim, 36_000);
    }
    if let Ok(curves) = parse_json::<wire::ControlCurves>(data) {
        let _ = convert::curves_in(curves, rig, 36_000);
    }
    let _ = parse_json::<wire::CleanQuery>(data);
    let Ok(req) = parse_json::<wire::EditRequest>(data) else { return };
    let Some(anim) = req.animation.and_then(|a| convert::animation_in(a, 36_000).ok()) else { return };
    let target = EditTarget::of(rig, &anim, 1000);
    let _ = script::edit_request(&req.edits, &req.locks, script::mode(req.mode), &target, "edits");
});
