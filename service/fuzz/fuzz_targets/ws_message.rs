//! Fuzzes the WebSocket message decoders: a client text message (`ClientMessage` through the
//! service's `parse_json`, then its edit ops checked as the session checks them) and the binary
//! frame layout (`BinaryFrames::decode`, which must re-encode to the same bytes).
#![no_main]

use std::sync::OnceLock;

use facedit_proto::{BinaryFrames, ClientMessage};
use facedit_service::http::convert;
use facedit_service::http::extract::parse_json;
use facedit_service::pipeline::controls::ControlRig;
use facedit_service::pipeline::edit::Mode;
use facedit_service::pipeline::testutil;
use facedit_service::script::{self, EditTarget};
use libfuzzer_sys::fuzz_target;

fn rig() -> &'static ControlRig {
    static RIG: OnceLock<ControlRig> = OnceLock::new();
    RIG.get_or_init(|| ControlRig::from_bundle(&testutil::synthetic_bundle()))
}

fuzz_target!(|data: &[u8]| {
    if let Some(frames) = BinaryFrames::decode(data) {
        assert_eq!(frames.encode(), data, "binary frames re-encode to the same bytes");
    }
    match parse_json::<ClientMessage>(data) {
        Ok(ClientMessage::Edit { ops, locks, .. }) => {
            let target = EditTarget { rig: rig(), frames: 600, fps: 60.0, max_edits: 1000 };
            let _ = script::edit_request(&ops, &locks, Mode::Preserve, &target, "ops");
        }
        Ok(ClientMessage::Open { animation: Some(anim), .. }) => {
            let _ = convert::animation_in(anim, 36_000);
        }
        _ => {}
    }
});
