//! Fuzzes the WebSocket message decoders: a client text message (through the session's own
//! `parse_message`, then its edit ops checked as the session checks them) and the binary
//! frame layout (`BinaryFrames::decode`, which must re-encode to the same bytes).
#![no_main]

use std::sync::OnceLock;

use std::sync::Arc;

use facedit_proto::{BinaryFrames, ClientMessage};
use facedit_service::http::convert;
use facedit_service::http::session::parse_message;
use facedit_service::pipeline::edit::Mode;
use facedit_service::pipeline::{testutil, Animation, Engine};
use facedit_service::script::{self, EditTarget};
use libfuzzer_sys::fuzz_target;

/// An engine on the synthetic bundle and a 600-frame take to edit, built once.
fn target() -> &'static (Engine, Animation) {
    static TARGET: OnceLock<(Engine, Animation)> = OnceLock::new();
    TARGET.get_or_init(|| {
        let bundle = testutil::synthetic_bundle();
        let models = testutil::synthetic_models(&bundle);
        let still = facedit_proto::Animation { fps: 60.0, frames: vec![vec![0.0; bundle.channels.len()]; 600], names: bundle.channels.clone(), timecodes: None };
        let anim = convert::animation_in(still, 36_000).expect("a still take");
        (Engine::new(Arc::new(bundle), Arc::new(models)).expect("engine"), anim)
    })
}

fuzz_target!(|data: &[u8]| {
    if let Some(frames) = BinaryFrames::decode(data) {
        assert_eq!(frames.encode(), data, "binary frames re-encode to the same bytes");
    }
    let Ok(text) = std::str::from_utf8(data) else { return };
    match parse_message(text) {
        Ok(ClientMessage::Edit { ops, locks, .. }) => {
            let (engine, anim) = target();
            let target = EditTarget::of(engine, anim, 1000).expect("a take of the model's channels");
            let _ = script::edit_request(&ops, locks.as_deref().unwrap_or_default(), Mode::Preserve, &target, "ops");
        }
        Ok(ClientMessage::Open { animation: Some(anim), .. }) => {
            let _ = convert::animation_in(anim, 36_000);
        }
        _ => {}
    }
});
