//! Counters that every client of a run adds to, and their report.

use std::collections::BTreeMap;

use crate::stats::Latencies;

/// What the clients of one run (or one soak interval) saw.
#[derive(Debug, Default, Clone)]
pub struct Tally {
    /// Session edits sent.
    pub edits_sent: u64,
    /// `done` messages received.
    pub dones: u64,
    /// Edits folded into a later `done`.
    pub folded: u64,
    /// `frames` messages received.
    pub windows: u64,
    /// `busy` answers (edit refused for lack of an inference slot: shedding).
    pub busy: u64,
    /// `error` messages by code (rate_limited, invalid, ...).
    pub errors: BTreeMap<String, u64>,
    /// Edit send → `done` covering it.
    pub ws_latency: Latencies,
    /// REST `/v1/edit` round trips that answered (any status).
    pub rest_latency: Latencies,
    /// REST answers by status (0: connection error).
    pub rest_status: BTreeMap<u16, u64>,
}

impl Tally {
    /// Counts one session `error` of `code`.
    pub fn count_error(&mut self, code: &str) {
        *self.errors.entry(code.to_owned()).or_default() += 1;
    }

    /// Adds `other` to this.
    pub fn absorb(&mut self, other: Tally) {
        self.edits_sent += other.edits_sent;
        self.dones += other.dones;
        self.folded += other.folded;
        self.windows += other.windows;
        self.busy += other.busy;
        for (k, v) in other.errors {
            *self.errors.entry(k).or_default() += v;
        }
        self.ws_latency.extend(&other.ws_latency);
        self.rest_latency.extend(&other.rest_latency);
        for (k, v) in other.rest_status {
            *self.rest_status.entry(k).or_default() += v;
        }
    }

    /// REST answers with status 200.
    pub fn rest_ok(&self) -> u64 {
        self.rest_status.get(&200).copied().unwrap_or(0)
    }

    /// REST answers with status 503 (shed).
    pub fn rest_shed(&self) -> u64 {
        self.rest_status.get(&503).copied().unwrap_or(0)
    }
}
