//! Messages of the WebSocket session at `/v1/session`, and the binary frame layout.
//!
//! Text messages are JSON objects tagged by `type`. The client sends `open` once, then any number
//! of `edit` and `export`; the server answers `opened`, then for each computed edit a stream of
//! `frames` (one per window, only frames whose weights changed) followed by `done`. Edits that
//! arrive faster than they are computed are folded: all queued edits are applied, computed once,
//! and the `done` of the last one lists the folded `seq`s. On shutdown the server sends Close 1001.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::anim::{Animation, ControlCurves};
use crate::edit::{EditOp, Lock, Mode};
use crate::error::ErrorDetail;

/// A message from the client.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMessage {
    /// Starts the session on an animation: exactly one of `animation` or `animation_csv`.
    Open {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        animation: Option<Animation>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        animation_csv: Option<String>,
        #[serde(default)]
        options: SessionOptions,
    },
    /// Applies `ops` on top of the current state. `locks`, when present, replace the session's
    /// (`[]` clears them); an edit without `locks` keeps them. `seq` must be greater than that
    /// of the last edit the session accepted (an edit refused, or answered `busy`, may be sent
    /// again with its own).
    Edit {
        seq: u64,
        ops: Vec<EditOp>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        locks: Option<Vec<Lock>>,
    },
    /// Asks for the whole current animation.
    Export {
        seq: u64,
        #[serde(default)]
        format: ExportFormat,
    },
}

/// Options of `open`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SessionOptions {
    /// `preserve` (default) or `regenerate`, for every edit of the session.
    #[serde(default)]
    pub mode: Mode,
    /// Send weights as binary messages (see [`BinaryFrames`]) instead of `frames` JSON.
    #[serde(default)]
    pub binary: bool,
    /// Most frames per `frames` message, at least 1 (the server's largest when more); the
    /// server's default when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(range(min = 1))]
    pub window_frames: Option<usize>,
}

/// Format of an `export`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ExportFormat {
    #[default]
    Json,
    /// Live Link Face CSV text.
    Csv,
}

/// A message from the server.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ServerMessage {
    /// The session is open: its id, the animation's shape and its control curves.
    Opened {
        session: String,
        fps: f64,
        /// Number of frames of the animation.
        frames: usize,
        /// Channel names, the column order of every `frames` message.
        names: Vec<String>,
        /// Most frames per `frames` message.
        window_frames: usize,
        /// Most ops (and most locks) one `edit` may carry: a client replaying many edits on a
        /// new session splits them into messages of at most this many.
        max_ops: usize,
        /// The model serving the session (hex SHA-256 of its `bundle.json`, as
        /// `GET /v1/version`'s `bundle.sha256`): a client re-opening a session on another
        /// replica learns whether its edits now run on another model. Always sent; empty when
        /// read from a server older than the field.
        #[serde(default)]
        bundle_sha256: String,
        controls: ControlCurves,
    },
    /// Weights of frames `start..end` (end exclusive), which all changed with edit `seq`.
    Frames {
        seq: u64,
        start: usize,
        end: usize,
        weights: Vec<Vec<f32>>,
    },
    /// Edit `seq` is computed and every changed frame was sent; `folded` lists earlier edits whose
    /// effect is included (they get no `done` of their own), `[]` when there were none.
    Done {
        seq: u64,
        #[serde(default)]
        folded: Vec<u64>,
        /// Number of frames sent for it.
        changed_frames: usize,
    },
    /// The whole current animation: `animation` for JSON, `csv` for CSV.
    Exported {
        seq: u64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        animation: Option<Animation>,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        csv: Option<String>,
    },
    /// Message `seq` (null when it could not be read) was refused; the session stays open and
    /// its state is unchanged by that message. Two exceptions: code `internal` on an edit means
    /// the edit was accepted but inference failed (the next edit's compute applies it), and
    /// `payload_too_large` (seq null) on a message more than a quarter over the limit is
    /// followed by Close 1009 (the socket cannot skip such a frame).
    Error {
        seq: Option<u64>,
        error: ErrorDetail,
    },
    /// Every inference slot is busy: edit `seq` was not applied; send it again later.
    Busy { seq: u64, retry_after_ms: u64 },
}

/// A binary message: the weights of one window, sent instead of `frames` when `options.binary`.
///
/// Layout, all little-endian: `seq: u64`, `start: u32`, `end: u32`, `channels: u32`, then
/// `(end - start) * channels` `f32` weights, row-major (frame by frame).
#[derive(Debug, Clone, PartialEq)]
pub struct BinaryFrames {
    pub seq: u64,
    pub start: u32,
    pub end: u32,
    pub channels: u32,
    pub weights: Vec<f32>,
}

impl BinaryFrames {
    /// Size of the header in bytes.
    pub const HEADER: usize = 20;

    /// Encodes to the layout above.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(Self::HEADER + 4 * self.weights.len());
        out.extend_from_slice(&self.seq.to_le_bytes());
        out.extend_from_slice(&self.start.to_le_bytes());
        out.extend_from_slice(&self.end.to_le_bytes());
        out.extend_from_slice(&self.channels.to_le_bytes());
        for w in &self.weights {
            out.extend_from_slice(&w.to_le_bytes());
        }
        out
    }

    /// Decodes the layout above; `None` when the length does not match the header.
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        let (head, body) = bytes.split_at_checked(Self::HEADER)?;
        let u32_at = |i: usize| head.get(i..i + 4)?.try_into().ok().map(u32::from_le_bytes);
        let seq = u64::from_le_bytes(head.get(0..8)?.try_into().ok()?);
        let (start, end, channels) = (u32_at(8)?, u32_at(12)?, u32_at(16)?);
        let rows = end.checked_sub(start)? as usize;
        // Checked: a hostile header must not wrap the expected length round to the body's.
        let expected = rows.checked_mul(channels as usize)?.checked_mul(4)?;
        if body.len() != expected {
            return None;
        }
        let weights = body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Some(Self {
            seq,
            start,
            end,
            channels,
            weights,
        })
    }
}
