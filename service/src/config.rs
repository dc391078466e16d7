//! The service's configuration: one typed struct, read once at start-up from flags and
//! environment variables (`--help` lists every option with its variable, default and unit).
//! Handlers never read the environment; they get this through `AppState`.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use clap::builder::TypedValueParser as _;
use clap::Parser;

/// Every option of the service. Each flag can also be set through the `FACEDIT_*` variable
/// named in `--help`; the log filter is the usual `RUST_LOG` (default `info`).
/// The default of `--max-edits`, which the batch CLI applies to its scripts too (so that a
/// script the service would refuse is refused in-process as well).
pub const DEFAULT_MAX_EDITS: usize = 1000;

#[derive(Debug, Clone, Parser)]
#[command(
    name = "facedit-service",
    version,
    about = "facedit: facial-animation editing over HTTP and WebSocket",
    after_help = "Logging: RUST_LOG sets the filter (default info), e.g. RUST_LOG=facedit_service=debug,tower_http=debug."
)]
pub struct Config {
    /// Address and port to listen on.
    #[arg(long, env = "FACEDIT_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,

    /// Model bundle directory (bundle.json, one ONNX file per region; see models/BUNDLE.md).
    #[arg(long, env = "FACEDIT_BUNDLE", default_value = "models/default")]
    pub bundle: PathBuf,

    /// Directory of the web editor's files, served at `/` (index.html); API routes take
    /// precedence, and a missing directory only means no editor.
    #[arg(long, env = "FACEDIT_STATIC_DIR", default_value = "service/static")]
    pub static_dir: PathBuf,

    /// Largest request body and largest WebSocket message, in bytes (the default takes a
    /// `--max-frames` take of 52 channels as JSON or Live Link Face CSV, about 20 MiB).
    #[arg(long, env = "FACEDIT_MAX_BODY_BYTES", default_value_t = 32 * 1024 * 1024,
        value_parser = clap::value_parser!(u64).range(1024..).map(|v| v as usize))]
    pub max_body_bytes: usize,

    /// Most frames in one animation or control-curve body (REST request or session).
    #[arg(long, env = "FACEDIT_MAX_FRAMES", default_value_t = 36_000,
        value_parser = clap::value_parser!(u64).range(1..).map(|v| v as usize))]
    pub max_frames: usize,

    /// Most edit operations (and most locks) in one request or session message.
    #[arg(long, env = "FACEDIT_MAX_EDITS", default_value_t = DEFAULT_MAX_EDITS,
        value_parser = clap::value_parser!(u64).range(1..).map(|v| v as usize))]
    pub max_edits: usize,

    /// Most WebSocket sessions open at once; further ones are answered 503 too_many_sessions.
    #[arg(long, env = "FACEDIT_MAX_SESSIONS", default_value_t = 64,
        value_parser = clap::value_parser!(u64).range(1..).map(|v| v as usize))]
    pub max_sessions: usize,

    /// Most frames all open sessions may hold together: a session keeps about 1.8 KiB per frame
    /// of its take once open (weights, controls), about 2.1 KiB once edited end to end (cached
    /// network passes), plus the take's text when opened from CSV (kept so that a CSV export
    /// changes only the edited cells; about 0.8 KiB per frame of Live Link Face CSV), so this
    /// bounds their memory (the default, 1.0–1.2 GiB, up to 1.7 GiB when every session came
    /// from CSV). An `open` past it gets a `too_many_sessions` error.
    #[arg(long, env = "FACEDIT_SESSION_FRAMES_BUDGET", default_value_t = 600_000,
        value_parser = clap::value_parser!(u32).range(1..))]
    pub session_frames_budget: u32,

    /// Most messages per second a session may send (a token bucket with a burst of the same
    /// size); further ones get an `error` message with code rate_limited.
    #[arg(long, env = "FACEDIT_SESSION_MESSAGES_PER_SEC", default_value_t = 100,
        value_parser = clap::value_parser!(u32).range(1..))]
    pub session_messages_per_sec: u32,

    /// Inference calls running at once, REST and sessions together (0 = one per CPU core).
    #[arg(long, env = "FACEDIT_INFERENCE_CONCURRENCY", default_value_t = 0)]
    pub inference_concurrency: usize,

    /// How long a request waits for an inference slot before it is answered 503 overloaded
    /// (`busy` on a session), in milliseconds.
    #[arg(long, env = "FACEDIT_QUEUE_TIMEOUT_MS", default_value_t = 1000)]
    pub queue_timeout_ms: u64,

    /// Longest a REST request may take before it is answered 503 timeout (408 request_timeout
    /// when its body was still arriving: the client's slowness), in seconds.
    #[arg(long, env = "FACEDIT_REQUEST_TIMEOUT_SECS", default_value_t = 30,
        value_parser = clap::value_parser!(u64).range(1..))]
    pub request_timeout_secs: u64,

    /// Default and largest number of frames per `frames` message of a session.
    #[arg(long, env = "FACEDIT_WINDOW_FRAMES", default_value_t = 64,
        value_parser = clap::value_parser!(u64).range(1..).map(|v| v as usize))]
    pub window_frames: usize,

    /// How long a new WebSocket may take to send its `open` message before it is closed (1008)
    /// and its session slot given back, in seconds: idle sockets must not lock editors out.
    #[arg(long, env = "FACEDIT_SESSION_OPEN_TIMEOUT_SECS", default_value_t = 10)]
    pub session_open_timeout_secs: u64,

    /// How often an open session is pinged, in seconds; a client that has sent nothing (no
    /// message, no Pong) for two of these is closed (1001) and its slot given back, and one that
    /// takes no message for two of these plus a second per MB of it (it stopped reading) is
    /// dropped: a vanished or hung peer must not hold a session slot until restart. 0 turns
    /// pings off.
    #[arg(long, env = "FACEDIT_SESSION_PING_SECS", default_value_t = 20)]
    pub session_ping_secs: u64,

    /// How long a client may take to send a request's headers, and how long an idle keep-alive
    /// connection stays open, in seconds: stalled or trickling clients must not hold sockets.
    #[arg(long, env = "FACEDIT_HEADER_READ_TIMEOUT_SECS", default_value_t = 10,
        value_parser = clap::value_parser!(u64).range(1..))]
    pub header_read_timeout_secs: u64,

    /// On shutdown, how long to wait for sessions to close after sending them Close 1001, in
    /// seconds; the whole shutdown ends after the request timeout plus this, dropping any
    /// connection still open (a client that stopped reading its answer must not hold it).
    #[arg(long, env = "FACEDIT_SHUTDOWN_GRACE_SECS", default_value_t = 10)]
    pub shutdown_grace_secs: u64,

    /// Write logs as JSON lines (one object per event) instead of human-readable text
    /// (the variable takes 1/0, true/false, yes/no, on/off).
    #[arg(long, env = "FACEDIT_LOG_JSON", value_parser = clap::builder::BoolishValueParser::new())]
    pub log_json: bool,

    /// API keys file (`<id> <sha256 hex of the key> [requests/s]` per line, re-read on change and
    /// on SIGHUP); when set, every /v1 route needs a key (`Authorization: Bearer`; see
    /// http::auth). Unset: no access control. /healthz, /readyz, /metrics stay open.
    #[arg(long, env = "FACEDIT_API_KEYS_FILE")]
    pub api_keys_file: Option<PathBuf>,

    /// Requests per second each API key may make (burst of the same size; 0 = unlimited).
    #[arg(long, env = "FACEDIT_KEY_REQUESTS_PER_SEC", default_value_t = 50)]
    pub key_requests_per_sec: u32,

    /// Browser origins allowed to call the API, comma-separated (others get 403); empty: no CORS.
    #[arg(long, env = "FACEDIT_CORS_ORIGINS", value_delimiter = ',')]
    pub cors_origins: Vec<String>,

    /// Reference rig directory (Neutral.obj + one OBJ per ARKit blendshape, e.g.
    /// ../shared/data/rig/arkit), read at start and served at GET /v1/rig for the editor's 3-D face;
    /// a missing or bad directory stops the service. Unset: the data directory's rig/arkit when it
    /// has one, else no rig (/v1/rig answers 404).
    #[arg(long, env = "FACEDIT_RIG_DIR")]
    pub rig_dir: Option<PathBuf>,

    /// The shared data directory (see ../shared/data/README.md); only its rig/arkit is read, and
    /// only when --rig-dir is unset.
    #[arg(long, env = "FACEDIT_DATA", default_value = "../shared/data")]
    pub data_dir: PathBuf,
}

impl Config {
    /// The defaults, as `facedit-service` with no flag would run (environment still applies).
    pub fn from_defaults() -> Self {
        Self::parse_from(["facedit-service"])
    }

    /// Number of inference slots: the configured value, or one per CPU core.
    pub fn inference_slots(&self) -> usize {
        match self.inference_concurrency {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
    }

    /// How long a request waits for an inference slot.
    pub fn queue_timeout(&self) -> Duration {
        Duration::from_millis(self.queue_timeout_ms)
    }

    /// Longest a REST request may take.
    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs(self.request_timeout_secs)
    }

    /// How long a new session may wait before sending `open`.
    pub fn session_open_timeout(&self) -> Duration {
        Duration::from_secs(self.session_open_timeout_secs)
    }

    /// The session ping interval, None when pings are off.
    pub fn session_ping(&self) -> Option<Duration> {
        (self.session_ping_secs > 0).then(|| Duration::from_secs(self.session_ping_secs))
    }

    /// How long a connection may take to send request headers (or sit idle between requests).
    pub fn header_read_timeout(&self) -> Duration {
        Duration::from_secs(self.header_read_timeout_secs)
    }

    /// How long shutdown waits for sessions.
    pub fn shutdown_grace(&self) -> Duration {
        Duration::from_secs(self.shutdown_grace_secs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn help_documents_every_option() {
        Config::command().debug_assert();
        let help = Config::command().render_long_help().to_string();
        for arg in Config::command().get_arguments() {
            let id = arg.get_id().as_str();
            if id == "help" || id == "version" {
                continue;
            }
            assert!(
                arg.get_long_help().or(arg.get_help()).is_some(),
                "--{id} has no help"
            );
            let env = arg.get_env().expect("every option has a variable");
            assert!(
                help.contains(env.to_str().unwrap_or_default()),
                "{id}: variable not in --help"
            );
        }
    }

    #[test]
    fn flags_parse() {
        let c = Config::parse_from([
            "x",
            "--bind",
            "0.0.0.0:9000",
            "--max-frames",
            "10",
            "--log-json",
        ]);
        assert_eq!(c.bind.port(), 9000);
        assert_eq!(c.max_frames, 10);
        assert!(c.log_json);
        assert!(Config::try_parse_from(["x", "--window-frames", "0"]).is_err());
    }
}
