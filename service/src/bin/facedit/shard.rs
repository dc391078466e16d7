//! `--shard i/N`: a deterministic split of a take library across N workers (an Indexed Job's pods).
//!
//! A take belongs to the shard its path (relative to the input root) hashes to, so every pod
//! computes the same split without talking to the others, and the split of a take never depends
//! on the rest of the library: a take added between two pods' starts, or before a failed pod is
//! retried, moves no other take to another shard (dealing by sorted position did, and then some
//! takes fell in no shard). Shards balance in expectation: N shards of a library of n takes hold
//! n/N ± a few √(n/N).

use std::fmt;
use std::path::Path;
use std::str::FromStr;

use sha2::{Digest, Sha256};

/// One shard of `count`: this worker handles the takes whose path hashes to `index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Zero-based index of this worker (an Indexed Job's `JOB_COMPLETION_INDEX`).
    pub index: usize,
    /// Number of workers, at least 1.
    pub count: usize,
}

impl Shard {
    /// Whether the take at `rel` (its path under the input root) is this shard's: the first 8
    /// bytes of the SHA-256 of the path, modulo the count (stable across runs, builds, machines).
    pub fn owns(&self, rel: &Path) -> bool {
        let digest = Sha256::digest(rel.as_os_str().as_encoded_bytes());
        let key = u64::from_be_bytes(digest[..8].try_into().unwrap_or_default());
        key % self.count as u64 == self.index as u64
    }
}

impl FromStr for Shard {
    type Err = String;

    /// Parses `i/N` with `0 <= i < N`.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let (index, count) = text
            .split_once('/')
            .ok_or_else(|| format!("expected INDEX/COUNT (e.g. 0/4), got {text:?}"))?;
        let index: usize = index.trim().parse().map_err(|_| format!("bad shard index {index:?}"))?;
        let count: usize = count.trim().parse().map_err(|_| format!("bad shard count {count:?}"))?;
        if count == 0 || index >= count {
            return Err(format!("shard index must be in 0..{count}, got {index}"));
        }
        Ok(Self { index, count })
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_rejects() {
        assert_eq!("2/4".parse::<Shard>(), Ok(Shard { index: 2, count: 4 }));
        assert_eq!(" 0 / 1 ".parse::<Shard>(), Ok(Shard { index: 0, count: 1 }));
        for bad in ["4/4", "1/0", "x/2", "3", "-1/2", ""] {
            assert!(bad.parse::<Shard>().is_err(), "{bad} should be rejected");
        }
    }

    #[test]
    fn shards_partition_exactly_and_balance() {
        let takes: Vec<String> = (0..4000).map(|i| format!("actor{}/take{i}.csv", i % 7)).collect();
        let mut seen = 0;
        for index in 0..4 {
            let part = takes.iter().filter(|t| Shard { index, count: 4 }.owns(Path::new(t))).count();
            assert!((900..=1100).contains(&part), "unbalanced: {part} of 4000 in shard {index}");
            seen += part;
        }
        assert_eq!(seen, takes.len(), "every take in exactly one shard");
        assert!(takes.iter().all(|t| Shard { index: 0, count: 1 }.owns(Path::new(t))));
    }

    #[test]
    fn a_takes_shard_depends_on_its_path_alone() {
        // The same path, the same shard, whatever else the library holds; pinned so that pods
        // of different builds agree (Python: int.from_bytes(sha256(path).digest()[:8], "big") % 3).
        let owner = |rel: &str| (0..3).find(|&index| Shard { index, count: 3 }.owns(Path::new(rel)));
        assert_eq!([owner("a.csv"), owner("s1/deep/b.csv"), owner("take 7.json")], [Some(0), Some(0), Some(1)]);
    }
}
