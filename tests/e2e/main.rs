//! End-to-end tests on a real port: the service runs through `facedit_service::run` on
//! 127.0.0.1:0 with the committed bundle, and is driven over HTTP/1 and WebSocket with requests
//! built from `facedit_proto` types. One test binary, so tract is linked once.
//!
//! - [`hostile`]: malformed and oversized requests get a 4xx JSON error, the server keeps serving.
//! - [`rest`]: JSON and CSV round trips, operational routes.
//! - [`session`]: a session with several edits, binary frames, bad messages, folding under a
//!   burst, limits, busy, and shutdown with a session open.

mod hostile;
mod rest;
mod session;
