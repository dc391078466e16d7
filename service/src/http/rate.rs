//! A token bucket: the one rate limiter behind per-session message limits and per-key request
//! limits.

use std::time::Instant;

/// Events per second with a burst of the same size. The rate is passed to each `take`, so a
/// limit changed at run time (a reloaded key file) applies to an existing bucket at once.
pub(super) struct TokenBucket {
    tokens: f64,
    last: Instant,
}

impl TokenBucket {
    /// A full bucket for `per_sec` (at least 1) events per second.
    pub(super) fn new(per_sec: u32) -> Self {
        Self { tokens: rate(per_sec), last: Instant::now() }
    }

    /// Takes one token if there is one, refilling at `per_sec` first.
    pub(super) fn take(&mut self, per_sec: u32) -> bool {
        let rate = rate(per_sec);
        let now = Instant::now();
        let refill = now.duration_since(self.last).as_secs_f64() * rate;
        self.tokens = (self.tokens + refill).min(rate);
        self.last = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

fn rate(per_sec: u32) -> f64 {
    f64::from(per_sec.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bucket_allows_a_burst_then_refuses() {
        let mut bucket = TokenBucket::new(3);
        assert!((0..3).all(|_| bucket.take(3)));
        assert!(!bucket.take(3));
    }
}
