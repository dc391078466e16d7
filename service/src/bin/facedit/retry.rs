//! Retry policy for `--server` mode: capped exponential backoff with jitter.
//!
//! Connection failures and "try again" answers (503 overloaded / not ready, 429, and the 502 / 504
//! a proxy gives while a replica restarts) are retried; anything else fails the take at once.
//! Jitter keeps a farm of clients that all saw the same outage from retrying in lock-step.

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

    /// Runs `attempt` until it succeeds, fails permanently, or the retries are spent; `sleep` is
    /// called between attempts (a parameter so tests need not wait).
    pub fn run<T, E: std::fmt::Display>(
        &self,
        mut attempt: impl FnMut(u32) -> Result<T, Attempt<E>>,
        mut sleep: impl FnMut(Duration),
    ) -> Result<T, E> {
        let mut rng = Jitter::seeded();
        for retry in 0.. {
            match attempt(retry) {
                Ok(value) => return Ok(value),
                Err(Attempt::Permanent(err)) => return Err(err),
                Err(Attempt::Transient(err, _)) if retry >= self.max_retries => return Err(err),
                Err(Attempt::Transient(err, after)) => {
                    let wait = self.backoff(retry, rng.unit()).max(after.unwrap_or_default());
                    // At warn: on a farm log, retries are how an outage first shows.
                    let attempt = retry + 1;
                    tracing::warn!(attempt, of = self.max_retries + 1, wait_ms = wait.as_millis() as u64, cause = %err, "retrying");
                    sleep(wait.min(self.cap));
                }
            }
        }
        unreachable!("the retry loop only ends by returning")
    }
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
        );
        assert_eq!(result, Ok(2));
        assert_eq!(waits.len(), 2);
        assert!(waits[0] >= Duration::from_millis(50) && waits[0] <= Duration::from_millis(100));
        assert!(waits[1] >= Duration::from_millis(100) && waits[1] <= Duration::from_millis(200));
    }

    #[test]
    fn gives_up_after_max_retries_and_on_permanent() {
        let mut calls = 0;
        let result: Result<(), _> = POLICY.run(|_| { calls += 1; Err(Attempt::Transient("down", None)) }, |_| {});
        assert_eq!((result, calls), (Err("down"), 4));
        let mut calls = 0;
        let result: Result<(), _> = POLICY.run(|_| { calls += 1; Err(Attempt::Permanent("bad")) }, |_| {});
        assert_eq!((result, calls), (Err("bad"), 1));
    }

    #[test]
    fn honours_retry_after_up_to_cap() {
        let mut waits = Vec::new();
        let _ = POLICY.run(
            |n| if n == 0 { Err(Attempt::Transient("busy", Some(Duration::from_secs(30)))) } else { Ok(()) },
            |d| waits.push(d),
        );
        assert_eq!(waits, [Duration::from_secs(1)]);
        assert_eq!(parse_retry_after(" 7 "), Some(Duration::from_secs(7)));
        assert_eq!(parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT"), None);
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
