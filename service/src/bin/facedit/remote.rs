//! `--server` mode: send each take to a running facedit service over HTTP (plain HTTP; put TLS in
//! front of the service, e.g. an ingress, for traffic that leaves the cluster), with retries.
//!
//! CSV takes travel as `text/csv` so the service keeps their timecodes and rotation columns; the
//! `Accept` header asks for the output format. An `edit` sends the script with the animation
//! filled in (`animation` for JSON takes, `animation_csv` for CSV ones).

use std::time::Duration;

use facedit_proto::{Animation, EditRequest, ErrorBody, ModelInfo, VersionInfo};
use ureq::Agent;

use crate::backend::{Backend, JobError, ModelFacts, Operation, Produced};
use crate::retry::{is_transient_status, parse_retry_after, Attempt, RetryPolicy};
use crate::convert;
use crate::local::read_animation;
use crate::tree::{Job, TakeFormat};

/// Largest response accepted (a long take as CSV is tens of MB).
const MAX_RESPONSE_BYTES: u64 = 1 << 30;

/// A client of one service.
pub struct Remote {
    agent: Agent,
    base: String,
    api_key: Option<String>,
    policy: RetryPolicy,
    /// The server's body limit, once [`Backend::model`] has asked it.
    max_body_bytes: std::sync::OnceLock<usize>,
}

/// A 2xx answer: its body and the model it names ([`facedit_proto::BUNDLE_HEADER`]).
struct Answer {
    body: Vec<u8>,
    bundle_sha256: Option<String>,
}

/// One HTTP request, built once and re-sent on every retry.
#[derive(Debug, PartialEq)]
struct Request {
    path: String,
    content_type: &'static str,
    accept: &'static str,
    body: Vec<u8>,
}

impl Remote {
    /// A client of the service at `base` (`http://host:port`, no trailing path needed).
    pub fn new(base: &str, api_key: Option<String>, policy: RetryPolicy, timeout: Duration) -> Result<Self, String> {
        let base = base.trim_end_matches('/').to_string();
        if !base.starts_with("http://") {
            return Err(format!("--server must be an http:// URL (this build has no TLS client), got {base:?}"));
        }
        Ok(Self { agent: agent(timeout), base, api_key, policy, max_body_bytes: Default::default() })
    }

    /// Sends `req`, retrying transient failures until `stopped` says the batch is stopping.
    fn send(&self, req: &Request, stopped: &dyn Fn() -> bool) -> Result<Answer, JobError> {
        self.policy.run(|_| self.attempt(req), std::thread::sleep, stopped)
    }

    fn attempt(&self, req: &Request) -> Result<Answer, Attempt<JobError>> {
        let builder = self
            .agent
            .post(format!("{}{}", self.base, req.path))
            .header("content-type", req.content_type)
            .header("accept", req.accept);
        match self.authorized(builder).send(&req.body[..]) {
            Ok(response) => self.answer(response),
            Err(err @ ureq::Error::Io(_)) if !req.body.is_empty() => self.after_broken_write(classify_transport(err)),
            Err(err) => Err(classify_transport(err)),
        }
    }

    /// What a request whose upload broke off (`failed`) really met. The service refuses a
    /// revoked key (401) or a key over its rate (429) before reading the body, and closes: the
    /// write then breaks and its answer is never read, which looks like a network failure. A
    /// cheap authenticated `GET /v1/version` asks again: a refusal of the key is final, a 429
    /// is waited out as its `Retry-After` says; anything else leaves `failed` as it was.
    fn after_broken_write(&self, failed: Attempt<JobError>) -> Result<Answer, Attempt<JobError>> {
        let builder = self.agent.get(format!("{}/v1/version", self.base)).header("accept", facedit_proto::JSON);
        let Ok(response) = self.authorized(builder).call() else { return Err(failed) };
        match self.answer(response) {
            Err(refused @ Attempt::Permanent(JobError::Remote { status: 401 | 403, .. })) => Err(refused),
            Err(limited @ Attempt::Transient(JobError::Remote { status: 429, .. }, _)) => Err(limited),
            _ => Err(failed),
        }
    }

    /// `builder` with the API key, when there is one.
    fn authorized<B>(&self, builder: ureq::RequestBuilder<B>) -> ureq::RequestBuilder<B> {
        match &self.api_key {
            Some(key) => builder.header("authorization", format!("Bearer {key}")),
            None => builder,
        }
    }

    /// `GET path` as JSON of type `T`, with the same retries as the takes. Only asked at setup,
    /// before the signal handlers are installed (a signal then ends the process at once), so
    /// nothing stops its retries.
    fn get_json<T: serde::de::DeserializeOwned>(&self, path: &str) -> Result<T, JobError> {
        let body = self.policy.run(
            |_| {
                let builder = self.agent.get(format!("{}{path}", self.base)).header("accept", "application/json");
                self.answer(self.authorized(builder).call().map_err(classify_transport)?)
            },
            std::thread::sleep,
            || false,
        )?
        .body;
        serde_json::from_slice(&body).map_err(|e| JobError::Input(format!("GET {path}: unexpected answer ({e}); is the server older than this facedit?")))
    }
}

impl Remote {
    /// A 2xx response's body and the model it names, or its status classified. Statuses are
    /// classified here (the agent has http_status_as_error off), so the body of an error
    /// answer, the service's JSON error, is still read.
    fn answer(&self, response: ureq::http::Response<ureq::Body>) -> Result<Answer, Attempt<JobError>> {
        answer(response, self.api_key.is_some())
    }
}

/// [`Remote::answer`]; `keyed`: whether an API key was sent (what a 401 / 403 then means).
fn answer(mut response: ureq::http::Response<ureq::Body>, keyed: bool) -> Result<Answer, Attempt<JobError>> {
    let status = response.status().as_u16();
    // A model identity is 64 hex digits; anything else (a proxy's header) is no identity.
    let bundle_sha256 = header(&response, facedit_proto::BUNDLE_HEADER).filter(|h| h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()));
    let retry_after = header(&response, "retry-after").and_then(|v| parse_retry_after(&v));
    let body = response
        .body_mut()
        .with_config()
        .limit(MAX_RESPONSE_BYTES)
        .read_to_vec()
        .map_err(classify_transport)?;
    match status {
        200..=299 => Ok(Answer { body, bundle_sha256 }),
        // The service gave up on this take after its request timeout, and computes on: a retry
        // only adds the same work again, so the take fails (and is no sign of an outage).
        503 if error_code(&body).as_deref() == Some("timeout") => {
            Err(Attempt::Permanent(JobError::TimedOut(remote_error(status, &body, keyed).to_string())))
        }
        s if is_transient_status(s) => Err(Attempt::Transient(remote_error(s, &body, keyed), retry_after)),
        s => Err(Attempt::Permanent(remote_error(s, &body, keyed))),
    }
}

impl Backend for Remote {
    fn model(&self) -> Result<ModelFacts, JobError> {
        // /v1/model first: it answers 503 (retried) until the bundle is loaded.
        let model: ModelInfo = self.get_json("/v1/model")?;
        let version: VersionInfo = self.get_json("/v1/version")?;
        let bundle = version.bundle.ok_or_else(|| JobError::Remote { status: 200, message: "the server has no bundle loaded".into() })?;
        let _ = self.max_body_bytes.set(version.limits.max_body_bytes);
        Ok(ModelFacts {
            bundle_sha256: bundle.sha256,
            controls: model.controls.into_iter().map(|c| c.id).collect(),
            channels: model.channels,
            regions: model.regions.into_iter().map(|r| r.name).collect(),
        })
    }

    fn process(&self, op: &Operation, job: &Job, input: &[u8], stopped: &dyn Fn() -> bool) -> Result<Produced, JobError> {
        let req = request(op, job, input)?;
        // Refused before sending: a 413 met mid-upload reads as a broken connection, retried.
        if let Some(&limit) = self.max_body_bytes.get().filter(|limit| req.body.len() > **limit) {
            return Err(JobError::Input(format!("the request is {} bytes, over the server's limit of {limit} (its --max-body-bytes)", req.body.len())));
        }
        // Retries are logged inside this span, so they name the take.
        let _take = tracing::warn_span!("take", take = %job.rel.display()).entered();
        let Answer { body: bytes, bundle_sha256 } = self.send(&req, stopped)?;
        let frames = checked_answer(op, job, input, &bytes)?;
        Ok(Produced { bytes, frames: Some(frames), bundle_sha256 })
    }
}


/// The frames of a 200 answer, once it is known to be the take asked for: in the job's output
/// format, with the input's frames (and, for an animation, its columns). Anything else (a
/// proxy's error page, a truncated body) fails the take instead of being recorded as done.
fn checked_answer(op: &Operation, job: &Job, input: &[u8], answer: &[u8]) -> Result<usize, JobError> {
    let wrong = |why: String| JobError::Remote { status: 200, message: format!("the answer is not the take asked for: {why}") };
    let answered = |format| read_animation(format, answer).map_err(|e| wrong(e.to_string()));
    let (sent, got) = match op {
        Operation::Synthesize => (convert::read_curves(input)?.len(), answered(job.out_format)?.len()),
        Operation::Controls => {
            (read_animation(job.format, input)?.len(), convert::read_curves(answer).map_err(|e| wrong(e.to_string()))?.len())
        }
        Operation::Clean { .. } | Operation::Edit(_) => {
            let (asked, out) = (read_animation(job.format, input)?, answered(job.out_format)?);
            if out.names != asked.names {
                return Err(wrong(format!("{} columns, the take has {}", out.names.len(), asked.names.len())));
            }
            (asked.len(), out.len())
        }
    };
    if got != sent {
        return Err(wrong(format!("{got} frames, the take has {sent}")));
    }
    Ok(got)
}

/// A blocking agent with one overall deadline per request and a short connect timeout.
fn agent(timeout: Duration) -> Agent {
    Agent::config_builder()
        .timeout_global(Some(timeout))
        .timeout_connect(Some(Duration::from_secs(10)))
        .http_status_as_error(false)
        .build()
        .new_agent()
}

fn header(response: &ureq::http::Response<ureq::Body>, name: &str) -> Option<String> {
    response.headers().get(name).and_then(|v| v.to_str().ok()).map(str::to_owned)
}

/// Network-level failures. The ones a restarting or briefly unreachable service gives (no
/// connection, a reset, a timeout) are [`JobError::Unreachable`] and retried; every other one
/// (an answer over [`MAX_RESPONSE_BYTES`], a protocol error, a bad URL) is a permanent
/// [`JobError::Transport`]: retrying cannot fix it, and it is no sign of an outage.
fn classify_transport(err: ureq::Error) -> Attempt<JobError> {
    use ureq::Error as E;
    match err {
        // Io covers a connection reset mid-request (a pod stopped by a rollout). Every request
        // is idempotent (the output is only written on success), so sending it again is safe.
        E::ConnectionFailed | E::HostNotFound | E::Io(_) | E::Timeout(_) => Attempt::Transient(JobError::Unreachable(err.to_string()), None),
        permanent => Attempt::Permanent(JobError::Transport(permanent.to_string())),
    }
}

/// The `code` of the service's JSON error body, if the body is one.
fn error_code(body: &[u8]) -> Option<String> {
    let ErrorBody { error } = serde_json::from_slice(body).ok()?;
    serde_json::to_value(error.code).ok()?.as_str().map(str::to_owned)
}

/// The service's JSON error body as a message (`code: message (field)`), or the raw text; a
/// refusal (401 / 403) says where the key comes from: the one given (`keyed`) was refused, or
/// none was given.
fn remote_error(status: u16, body: &[u8], keyed: bool) -> JobError {
    let message = match serde_json::from_slice::<ErrorBody>(body) {
        Ok(ErrorBody { error }) => {
            let code = serde_json::to_value(error.code).ok().and_then(|v| v.as_str().map(str::to_owned));
            let field = error.field.map(|f| format!(" (field {f})")).unwrap_or_default();
            format!("{}: {}{field}", code.unwrap_or_default(), error.message)
        }
        Err(_) => String::from_utf8_lossy(&body[..body.len().min(300)]).into_owned(),
    };
    let message = match status {
        401 | 403 if keyed => format!("{message} (the API key of --api-key / FACEDIT_API_KEY was refused)"),
        401 | 403 => format!("{message} (no API key given (--api-key / FACEDIT_API_KEY))"),
        _ => message,
    };
    JobError::Remote { status, message }
}

/// The request for one take.
fn request(op: &Operation, job: &Job, input: &[u8]) -> Result<Request, JobError> {
    let accept = job.out_format.media_type();
    let plain = |path: String| Request { path, content_type: job.format.media_type(), accept, body: input.to_vec() };
    Ok(match op {
        Operation::Clean { strength } => plain(format!("/v1/clean?strength={strength}")),
        Operation::Controls => plain("/v1/controls".into()),
        Operation::Synthesize => plain("/v1/synthesize".into()),
        Operation::Edit(script) => {
            let body = edit_body(script, job.format, input)?;
            let body = serde_json::to_vec(&body).map_err(|e| JobError::Input(e.to_string()))?;
            Request { path: "/v1/edit".into(), content_type: facedit_proto::JSON, accept, body }
        }
    })
}

/// The edit script with this take's animation filled in.
fn edit_body(script: &EditRequest, format: TakeFormat, input: &[u8]) -> Result<EditRequest, JobError> {
    let mut body = script.clone();
    match format {
        TakeFormat::Csv => {
            let text = std::str::from_utf8(input).map_err(|_| JobError::Input("CSV is not UTF-8".into()))?;
            body.animation_csv = Some(text.to_owned());
        }
        TakeFormat::Json => {
            let anim: Animation = serde_json::from_slice(input).map_err(|e| JobError::Input(e.to_string()))?;
            body.animation = Some(anim);
        }
    }
    Ok(body)
}

/// `facedit health URL`: true when a GET answers 2xx within `timeout`.
pub fn probe(url: &str, timeout: Duration) -> bool {
    match agent(timeout).get(url).call() {
        Ok(response) => response.status().is_success(),
        Err(err) => {
            tracing::debug!(cause = %err, "health probe failed");
            false
        }
    }
}

#[cfg(test)]
#[path = "remote/tests.rs"]
mod tests;
