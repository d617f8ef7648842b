//! The items of a sweep (point × seed) and their deterministic partition
//! into shards (issue 15).
//!
//! Item `i` is point `i / S`, seed `i % S` (`S` seeds per point). Shard `K`
//! of `N` holds the items `i ≡ K (mod N)`: every shard gets points of every
//! part of the design (their costs differ), the partition depends on
//! nothing but `(P, S, N)`, and the union of the shards is every item
//! exactly once.

/// One item: a seed of a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    /// Index in `0..P·S`.
    pub index: u64,
    /// Point index.
    pub point: usize,
    /// Seed index within the point, `0..S`.
    pub seed: u32,
}

/// Shard `k` of `n` (`0 ≤ k < n`), as `--shard K/N` gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardId {
    /// This shard, `0..n`.
    pub k: u32,
    /// Shards in all.
    pub n: u32,
}

impl ShardId {
    /// The whole sweep as one shard.
    pub const ALL: Self = Self { k: 0, n: 1 };
}

impl std::str::FromStr for ShardId {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "`{s}`: a shard is K/N with 0 <= K < N, e.g. 3/8 (K is Slurm's SLURM_ARRAY_TASK_ID)"
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: u32 = k.trim().parse().map_err(|_| bad())?;
        let n: u32 = n.trim().parse().map_err(|_| bad())?;
        if n == 0 || k >= n {
            return Err(bad());
        }
        Ok(Self { k, n })
    }
}

/// The item of index `i` with `seeds` seeds per point.
pub fn item(i: u64, seeds: u32) -> Item {
    let s = u64::from(seeds.max(1));
    Item {
        index: i,
        point: (i / s) as usize,
        seed: (i % s) as u32,
    }
}

/// The items of `shard` among `total` items, in index order.
pub fn shard_items(total: u64, seeds: u32, shard: ShardId) -> Vec<Item> {
    (u64::from(shard.k)..total)
        .step_by(shard.n as usize)
        .map(|i| item(i, seeds))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shards partition the items: every index once, whatever N.
    #[test]
    fn shards_partition_the_items() {
        for n in [1u32, 2, 3, 4, 7, 40] {
            let mut all: Vec<u64> = (0..n)
                .flat_map(|k| shard_items(37, 5, ShardId { k, n }))
                .map(|i| i.index)
                .collect();
            all.sort_unstable();
            assert_eq!(all, (0..37).collect::<Vec<_>>(), "n = {n}");
        }
        let i = item(13, 5);
        assert_eq!((i.point, i.seed), (2, 3));
    }

    #[test]
    fn shard_ids_parse_and_reject() {
        assert_eq!("3/8".parse::<ShardId>(), Ok(ShardId { k: 3, n: 8 }));
        for bad in ["8/8", "1/0", "x/2", "3"] {
            assert!(bad.parse::<ShardId>().is_err(), "{bad}");
        }
    }
}
