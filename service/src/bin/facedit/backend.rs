//! The seam between the batch runner and whatever processes one take: the in-process pipeline
//! ([`crate::local`]) or a running service ([`crate::remote`]). Both take the input file's bytes
//! and return the output file's bytes, so the runner owns all file handling.

use facedit_proto::EditRequest;

use crate::tree::{Job, TakeFormat};

/// What to do to each take.
#[derive(Debug, Clone)]
pub enum Operation {
    /// Clean tracked animation through controls → regressor → autoencoder; strength in [0, 1].
    Clean { strength: f32 },
    /// Apply an edit script (the `POST /v1/edit` body without its animation).
    Edit(Box<EditRequest>),
    /// Extract the control curves of an animation.
    Controls,
    /// Turn control curves into an animation.
    Synthesize,
}

impl Operation {
    /// The subcommand's name, for logs and the summary.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Clean { .. } => "clean",
            Self::Edit(_) => "edit",
            Self::Controls => "controls",
            Self::Synthesize => "synthesize",
        }
    }

    /// How this operation makes an output with the model `bundle_sha256`, recorded beside it:
    /// the command and its options, for `edit` the script's SHA-256 (as parsed, so reformatting
    /// it changes nothing), and the model's identity (a model update redoes every take).
    pub fn recipe(&self, bundle_sha256: &str) -> String {
        format!("{} bundle-sha256={bundle_sha256}", self.command_recipe())
    }

    fn command_recipe(&self) -> String {
        match self {
            Self::Clean { strength } => format!("clean strength={strength}"),
            Self::Edit(script) => {
                use sha2::{Digest, Sha256};
                let canonical = serde_json::to_vec(script).unwrap_or_default();
                format!("edit script-sha256={:x}", Sha256::digest(&canonical))
            }
            Self::Controls | Self::Synthesize => self.name().to_owned(),
        }
    }

    /// Whether this operation reads takes of `format` (control curves only come as JSON).
    pub fn accepts(&self, format: TakeFormat) -> bool {
        !matches!((self, format), (Self::Synthesize, TakeFormat::Csv))
    }

    /// The output format when none is asked for: control curves are JSON; an animation keeps its
    /// input's format; `synthesize` writes JSON.
    pub fn default_output(&self, input: TakeFormat) -> TakeFormat {
        match self {
            Self::Controls | Self::Synthesize => TakeFormat::Json,
            Self::Clean { .. } | Self::Edit(_) => input,
        }
    }

    /// Whether `format` is a possible output (control curves have no CSV layout).
    pub fn can_write(&self, format: TakeFormat) -> bool {
        !matches!((self, format), (Self::Controls, TakeFormat::Csv))
    }
}

/// The output of one take.
#[derive(Debug)]
pub struct Produced {
    /// The output file's content.
    pub bytes: Vec<u8>,
    /// Frames processed, when the backend knows (for the frames/s figure).
    pub frames: Option<usize>,
    /// The model that made it (hex SHA-256 of its `bundle.json`) when the answer names one:
    /// a service updated mid-batch makes later takes with another model than setup saw.
    pub bundle_sha256: Option<String>,
}

/// Why one take failed; the take is reported and the batch goes on.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    /// Reading the input or writing the output.
    #[error("{0}")]
    Io(#[from] std::io::Error),
    /// The input does not parse or is invalid (the field is named where known).
    #[error("invalid input: {0}")]
    Input(String),
    /// The pipeline failed on a valid input.
    #[error("pipeline error: {0}")]
    Pipeline(String),
    /// The service answered with an error status.
    #[error("server answered {status}: {message}")]
    Remote { status: u16, message: String },
    /// The service answered that the take took longer than its request timeout (503
    /// `timeout`): the take is too heavy for it, not a sign of an outage, and not retried.
    #[error("{0} (not retried: the take needs more than the server's request timeout)")]
    TimedOut(String),
    /// The service could not be reached: no connection, a reset, a timeout (after the retries).
    #[error("cannot reach the server: {0}")]
    Unreachable(String),
    /// The exchange with the service failed in a way retrying cannot fix (an answer over the
    /// response limit, a protocol error): not a sign that the service is down.
    #[error("the exchange with the server failed: {0}")]
    Transport(String),
    /// The output path holds a file with no facedit record, which is left alone.
    #[error("{0} exists with no facedit record: not overwritten (--adopt takes an older facedit's outputs as done, --force overwrites)")]
    Unrecorded(String),
    /// With `--adopt`, an output with no record that is older than its take: it may not be
    /// that take's (or the take's time is ahead of this clock), so it is left alone.
    #[error("{0} exists with no facedit record and is older than its take (edited since, or stamped ahead by another machine's clock): not adopted (--force redoes it)")]
    NotAdopted(String),
    /// The output was changed since facedit wrote it (by hand?), and is left alone.
    #[error("{0} was changed since facedit wrote it: not overwritten (--force overwrites)")]
    ChangedSince(String),
}

impl JobError {
    /// The server's reason, when it refused the API key (401 / 403): every take would be
    /// refused alike, so the batch stops.
    pub fn key_refused(&self) -> Option<String> {
        match self {
            Self::Remote { status: status @ (401 | 403), message } => Some(format!("{status}: {message}")),
            _ => None,
        }
    }

    /// Whether the take failed because the server could not be reached, or answered only that
    /// it is unavailable for now (502 / 503 / 504, load shedding included) until the retries
    /// were spent: a sign that the service is down or overloaded, not that the take is bad. A
    /// permanent transport failure, a rate limit (429, this key's pace) or any other answer is
    /// not.
    pub fn is_unreachable(&self) -> bool {
        match self {
            Self::Unreachable(_) => true,
            Self::Remote { status, .. } => matches!(status, 502..=504),
            Self::TimedOut(_) | Self::Transport(_) | Self::Io(_) | Self::Input(_) | Self::Pipeline(_) | Self::Unrecorded(_) | Self::NotAdopted(_) | Self::ChangedSince(_) => false,
        }
    }
}

/// What a batch checks before its first take: which model runs it and what it can edit.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelFacts {
    /// Hex SHA-256 of the bundle's `bundle.json` (`GET /v1/version`'s `bundle.sha256`).
    pub bundle_sha256: String,
    /// The editable control ids.
    pub controls: Vec<String>,
    /// The ARKit channels, canonical order (what a lock may name, besides a region).
    pub channels: Vec<String>,
    /// The face regions' names (`lower_face`, ...).
    pub regions: Vec<String>,
}

/// Processes one take; shared by the worker threads.
pub trait Backend: Sync {
    /// The model this backend runs (a service is asked once, at setup).
    fn model(&self) -> Result<ModelFacts, JobError>;
    /// Runs `op` on `input` (the bytes of `job.input`), producing `job.out_format`. `stopped`
    /// says whether the batch was asked to stop (a signal, a refused key, an outage): a backend
    /// that retries retries no more then.
    fn process(&self, op: &Operation, job: &Job, input: &[u8], stopped: &dyn Fn() -> bool) -> Result<Produced, JobError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Only a server that cannot be reached, or says it is unavailable until the retries are
    /// spent, counts towards `--outage-takes`; an answer that cannot be read does not.
    #[test]
    fn only_unreachable_or_unavailable_is_an_outage() {
        let remote = |status| JobError::Remote { status, message: String::new() };
        assert!(JobError::Unreachable("Connection refused".into()).is_unreachable());
        assert!([502, 503, 504].into_iter().all(|s| remote(s).is_unreachable()));
        assert!(![400, 401, 413, 422, 429, 500].into_iter().any(|s| remote(s).is_unreachable()));
        assert!(!JobError::Transport("the response is larger than the limit".into()).is_unreachable());
        assert!(!JobError::Input("bad".into()).is_unreachable());
    }
}
