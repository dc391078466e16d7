//! Fuzzes the Live Link Face CSV parser (`pipeline::livelink::parse`) and the HTTP layer's CSV
//! body (`http::extract::csv_animation`). Any input may be refused, none may panic; an accepted
//! take must write back to CSV and parse again to the same shape.
#![no_main]

use facedit_service::http::extract::csv_animation;
use facedit_service::pipeline::livelink;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = csv_animation(data, 36_000);
    let Ok(text) = std::str::from_utf8(data) else { return };
    for fallback in [None, Some(60.0)] {
        let Ok(anim) = livelink::parse(text, fallback) else { continue };
        let _ = anim.times();
        if let Ok(written) = livelink::write(&anim) {
            let again = livelink::parse(&written, fallback).expect("a written take parses again");
            assert_eq!(again.names, anim.names, "names survive a round trip");
            assert_eq!(again.len(), anim.len(), "frames survive a round trip");
        }
    }
});
