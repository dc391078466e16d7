//! Retry policy for `--server` mode: capped exponential backoff with jitter.
//!
//! Connection failures and "try again" answers (503 overloaded / not ready, 429, and the 502 / 504
//! a proxy gives while a replica restarts) are retried; anything else, a 503 `timeout` included
//! (the take outlasted the server's request timeout: see `remote.rs`), fails the take at once.
//! Jitter keeps a farm of clients that all saw the same outage from retrying in lock-step.
//! A batch asked to stop (a signal, a refused key, an outage) retries no more: the waits are
//! slept in slices so that a stop is seen within [`SLICE`], and the last error is returned.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// How often and how patiently to retry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RetryPolicy {
    /// Retries after the first attempt (0 = try once).
    pub max_retries: u32,
    /// Backoff before the first retry (before jitter).
    pub base: Duration,
    /// Upper bound of any single backoff, `Retry-After` included.
    pub cap: Duration,
}

/// The longest a retry wait sleeps before looking again whether the batch was asked to stop:
/// a pod's SIGTERM must not wait out a 20 s backoff (Kubernetes' grace is 30 s).
pub const SLICE: Duration = Duration::from_millis(250);

/// The most `--retries` takes: with waits of up to 20 s, more would keep one take for minutes.
pub const MAX_RETRIES: u32 = 20;

impl Default for RetryPolicy {
    fn default() -> Self {
        Self { max_retries: 6, base: Duration::from_millis(200), cap: Duration::from_secs(20) }
    }
}

/// What one attempt concluded.
#[derive(Debug)]
pub enum Attempt<E> {
    /// A transient failure: retry, waiting at least the server's `Retry-After` if it sent one.
    Transient(E, Option<Duration>),
    /// A failure retrying cannot fix.
    Permanent(E),
}

impl RetryPolicy {
    /// Backoff before retry number `retry` (0-based): "equal jitter", uniformly in
    /// `[d/2, d]` with `d = min(cap, base * 2^retry)`; `unit` is a uniform sample in `[0, 1)`.
    pub fn backoff(&self, retry: u32, unit: f64) -> Duration {
        let exp = self.base.saturating_mul(1u32.checked_shl(retry.min(31)).unwrap_or(u32::MAX));
        let ceiling = exp.min(self.cap);
        ceiling / 2 + ceiling.mul_f64(unit.clamp(0.0, 1.0) / 2.0)
    }

    /// Runs `attempt` until it succeeds, fails permanently, the retries are spent, or `stopped`
    /// says the batch was asked to stop (then the last error is returned at once). `sleep` is
    /// called between attempts, in slices of at most [`SLICE`] with `stopped` asked between
    /// them (a parameter so tests need not wait).
    pub fn run<T, E: std::fmt::Display>(
        &self,
        mut attempt: impl FnMut(u32) -> Result<T, Attempt<E>>,
        mut sleep: impl FnMut(Duration),
        stopped: impl Fn() -> bool,
    ) -> Result<T, E> {
        let mut rng = Jitter::seeded();
        for retry in 0.. {
            let (err, after) = match attempt(retry) {
                Ok(value) => return Ok(value),
                Err(Attempt::Permanent(err)) => return Err(err),
                Err(Attempt::Transient(err, _)) if retry >= self.max_retries => return Err(err),
                Err(Attempt::Transient(err, after)) => (err, after),
            };
            if stopped() {
                tracing::warn!(cause = %err, "not retrying: the batch is stopping");
                return Err(err);
            }
            let wait = self.backoff(retry, rng.unit()).max(after.unwrap_or_default()).min(self.cap);
            // At warn: on a farm log, retries are how an outage first shows.
            let attempt = retry + 1;
            tracing::warn!(attempt, of = self.max_retries + 1, wait_ms = wait.as_millis() as u64, cause = %err, "retrying");
            if !sleep_unless_stopped(wait, &mut sleep, &stopped) {
                tracing::warn!(cause = %err, "not retrying: the batch is stopping");
                return Err(err);
            }
        }
        unreachable!("the retry loop only ends by returning")
    }
}

/// Sleeps `wait` in slices of at most [`SLICE`]; false as soon as `stopped` says so.
fn sleep_unless_stopped(wait: Duration, sleep: &mut impl FnMut(Duration), stopped: &impl Fn() -> bool) -> bool {
    let mut left = wait;
    while !left.is_zero() {
        let slice = left.min(SLICE);
        sleep(slice);
        left -= slice;
        if stopped() {
            return false;
        }
    }
    true
}

/// True for the HTTP statuses that mean "try again later".
pub fn is_transient_status(status: u16) -> bool {
    matches!(status, 429 | 502 | 503 | 504)
}

/// Parses `Retry-After` given in seconds (the HTTP-date form is ignored).
pub fn parse_retry_after(value: &str) -> Option<Duration> {
    value.trim().parse::<u64>().ok().map(Duration::from_secs)
}

/// A tiny SplitMix64 generator: jitter needs spread, not cryptographic quality.
struct Jitter(u64);

impl Jitter {
    fn seeded() -> Self {
        let nanos = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0);
        let local = &nanos as *const u64 as u64; // differs per thread's stack
        Self(nanos ^ local.rotate_left(32) ^ u64::from(std::process::id()))
    }

    fn unit(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POLICY: RetryPolicy =
        RetryPolicy { max_retries: 3, base: Duration::from_millis(100), cap: Duration::from_secs(1) };

    #[test]
    fn backoff_doubles_within_jitter_and_caps() {
        assert_eq!(POLICY.backoff(0, 0.0), Duration::from_millis(50));
        assert_eq!(POLICY.backoff(0, 1.0), Duration::from_millis(100));
        assert_eq!(POLICY.backoff(2, 0.0), Duration::from_millis(200));
        assert_eq!(POLICY.backoff(2, 1.0), Duration::from_millis(400));
        assert_eq!(POLICY.backoff(10, 1.0), Duration::from_secs(1), "capped");
        assert_eq!(POLICY.backoff(u32::MAX, 0.5), Duration::from_millis(750), "no overflow");
    }

    #[test]
    fn retries_transient_then_succeeds() {
        let mut waits = Vec::new();
        let result = POLICY.run(
            |n| if n < 2 { Err(Attempt::Transient("busy", None)) } else { Ok(n) },
            |d| waits.push(d),
            || false,
        );
        assert_eq!(result, Ok(2));
        assert_eq!(waits.len(), 2);
        assert!(waits[0] >= Duration::from_millis(50) && waits[0] <= Duration::from_millis(100));
        assert!(waits[1] >= Duration::from_millis(100) && waits[1] <= Duration::from_millis(200));
    }

    #[test]
    fn gives_up_after_max_retries_and_on_permanent() {
        let mut calls = 0;
        let result: Result<(), _> = POLICY.run(|_| { calls += 1; Err(Attempt::Transient("down", None)) }, |_| {}, || false);
        assert_eq!((result, calls), (Err("down"), 4));
        let mut calls = 0;
        let result: Result<(), _> = POLICY.run(|_| { calls += 1; Err(Attempt::Permanent("bad")) }, |_| {}, || false);
        assert_eq!((result, calls), (Err("bad"), 1));
    }

    #[test]
    fn honours_retry_after_up_to_cap() {
        let mut waits = Vec::new();
        let _ = POLICY.run(
            |n| if n == 0 { Err(Attempt::Transient("busy", Some(Duration::from_secs(30)))) } else { Ok(()) },
            |d| waits.push(d),
            || false,
        );
        // Capped at 1 s, slept in slices so that a stop is seen.
        assert_eq!(waits, [SLICE; 4]);
        assert_eq!(parse_retry_after(" 7 "), Some(Duration::from_secs(7)));
        assert_eq!(parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT"), None);
    }

    /// A stop asked (SIGTERM, another worker's refused key) ends the retries: none after it,
    /// and a wait under way ends within a slice, with the last error.
    #[test]
    fn a_stop_ends_the_retries_and_their_waits() {
        let patient = RetryPolicy { max_retries: 100_000, base: Duration::from_secs(20), cap: Duration::from_secs(20) };
        let (mut calls, stop) = (0, std::cell::Cell::new(true));
        let result: Result<(), _> = patient.run(|_| { calls += 1; Err(Attempt::Transient("down", None)) }, |_| panic!("no wait"), || stop.get());
        assert_eq!((result, calls), (Err("down"), 1), "asked before the first retry");
        let (mut calls, mut slept) = (0, Duration::ZERO);
        stop.set(false);
        let result: Result<(), _> = patient.run(
            |_| { calls += 1; Err(Attempt::Transient("down", None)) },
            |d| { slept += d; if slept >= Duration::from_secs(1) { stop.set(true) } },
            || stop.get(),
        );
        assert_eq!((result, calls, slept), (Err("down"), 1, Duration::from_secs(1)), "the 10-20 s wait ends with the stop");
    }

    #[test]
    fn transient_statuses() {
        assert!([429, 502, 503, 504].into_iter().all(is_transient_status));
        assert!(![200, 400, 401, 413, 422, 500].into_iter().any(is_transient_status));
    }

    #[test]
    fn jitter_is_uniform_enough() {
        let mut rng = Jitter(42);
        let samples: Vec<f64> = (0..1000).map(|_| rng.unit()).collect();
        assert!(samples.iter().all(|u| (0.0..1.0).contains(u)));
        let mean = samples.iter().sum::<f64>() / 1000.0;
        assert!((mean - 0.5).abs() < 0.05, "mean {mean}");
    }
}
