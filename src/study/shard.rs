//! A shard of a study: which of its cases one machine (or one task of a job
//! array) solves. The range is a property of the plan's cases, so it lives
//! beside the plan; the runner and the merge use it.

use std::ops::Range;

use serde::{Deserialize, Serialize};

/// Shard `index` of `count`: cases ⌊I·n/N⌋ ≤ case_id < ⌊(I+1)·n/N⌋.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u64,
    pub count: u64,
}

impl Shard {
    /// Parses `I/N` (0 ≤ I < N).
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (i, n) = s.split_once('/').ok_or_else(|| format!("--shard takes I/N (e.g. 0/4), got `{s}`"))?;
        let (index, count): (u64, u64) = match (i.trim().parse(), n.trim().parse()) {
            (Ok(i), Ok(n)) => (i, n),
            _ => return Err(format!("--shard takes I/N with whole numbers (e.g. 0/4), got `{s}`")),
        };
        if count == 0 {
            return Err(format!("--shard {s}: N is the number of shards and must be ≥ 1, e.g. 0/4 … 3/4"));
        }
        if index >= count {
            return Err(format!("--shard {s}: I counts from 0 to N − 1, e.g. 0/{count} … {}/{count}", count - 1));
        }
        Ok(Shard { index, count })
    }

    /// The cases of this shard among `n`.
    pub fn range(self, n: u64) -> Range<u64> {
        let at = |i: u64| (i as u128 * n as u128 / self.count as u128) as u64;
        at(self.index)..at(self.index + 1)
    }

    /// The shard's folder name, `<I>-of-<N>`.
    pub fn name(self) -> String {
        format!("{}-of-{}", self.index, self.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_cases_once() {
        for n in [0u64, 1, 7, 100, 1_000_003] {
            for count in [1u64, 3, 7] {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.range(n);
                    assert_eq!(r.start, next);
                    next = r.end;
                }
                assert_eq!(next, n);
            }
        }
        assert_eq!(Shard::parse("2/4"), Ok(Shard { index: 2, count: 4 }));
        assert!(Shard::parse("4/4").is_err() && Shard::parse("1").is_err() && Shard::parse("a/b").is_err());
    }
}
