//! `--shard i/N`: a deterministic split of a take library across N workers (an Indexed Job's pods).
//!
//! Takes are sorted by their path relative to the input root and dealt round-robin, so every pod
//! computes the same split from the same library without talking to the others, and shard sizes
//! differ by at most one take.

use std::fmt;
use std::str::FromStr;

/// One shard of `count`: this worker handles the takes whose sorted position `p` has
/// `p % count == index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Zero-based index of this worker (an Indexed Job's `JOB_COMPLETION_INDEX`).
    pub index: usize,
    /// Number of workers, at least 1.
    pub count: usize,
}

impl Shard {
    /// Keeps this shard's items from `items`, which must already be in the canonical (sorted) order.
    pub fn select<T>(&self, items: Vec<T>) -> Vec<T> {
        items
            .into_iter()
            .enumerate()
            .filter(|(pos, _)| pos % self.count == self.index)
            .map(|(_, item)| item)
            .collect()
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
        let items: Vec<usize> = (0..23).collect();
        let mut seen = Vec::new();
        for index in 0..4 {
            let part = Shard { index, count: 4 }.select(items.clone());
            assert!(part.len() == 5 || part.len() == 6, "unbalanced: {}", part.len());
            seen.extend(part);
        }
        seen.sort_unstable();
        assert_eq!(seen, items, "every take in exactly one shard");
    }

    #[test]
    fn more_shards_than_takes_leaves_some_empty() {
        assert!(Shard { index: 5, count: 8 }.select(vec![1, 2, 3]).is_empty());
        assert_eq!(Shard { index: 0, count: 1 }.select(vec![1, 2]), vec![1, 2]);
    }
}
