//! Shards: one validation cut across machines by the loop's own lockstep blocks.
//!
//! `I/N` is 1-based (`1/N` .. `N/N`, as a Slurm array's `1-N`). The job list of (tasks, episodes,
//! seed) is cut into [`hymes_loop::blocks`] (seeds `k*batch..(k+1)*batch` of one task) and block
//! `k` (in job order) goes to shard `k mod N + 1`, so every episode runs in the batch it would run
//! in on one machine, and its result is the one-machine result.

use std::collections::BTreeSet;

use hymes_loop::Job;
use serde::{Deserialize, Serialize};

/// Shard `index` (1-based) of `count`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: u32,
    pub count: u32,
}

impl Shard {
    /// The whole validation on one machine: shard 1 of 1.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// Shard `index` of `count`, 1 <= index <= count.
    pub fn new(index: u32, count: u32) -> Result<Shard, String> {
        if count == 0 || index == 0 || index > count {
            return Err(format!(
                "shard {index}/{count}: shards are 1-based, 1 <= I <= N"
            ));
        }
        Ok(Shard { index, count })
    }
}

impl Default for Shard {
    fn default() -> Shard {
        Shard::WHOLE
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// `I/N`, e.g. `1/4`.
    fn from_str(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?} is not I/N (e.g. 1/4)"))?;
        let index: u32 = i
            .trim()
            .parse()
            .map_err(|_| format!("{i:?} is not a shard number"))?;
        let count: u32 = n
            .trim()
            .parse()
            .map_err(|_| format!("{n:?} is not a shard count"))?;
        Shard::new(index, count)
    }
}

/// The jobs of `shard`: whole blocks, block k to shard k mod N + 1. A pure function of the job
/// list (tasks, episodes, seed), the batch and the shard; jobs in index order.
pub fn shard_jobs(all: &[Job], batch: usize, shard: Shard) -> Vec<Job> {
    let count = u64::from(shard.count.max(1));
    let mine = u64::from(shard.index.max(1) - 1);
    let mut out: Vec<Job> = hymes_loop::blocks(all, batch.max(1))
        .into_iter()
        .enumerate()
        .filter(|(k, _)| *k as u64 % count == mine)
        .flat_map(|(_, b)| b)
        .collect();
    out.sort_by_key(|j| j.index);
    out
}

/// The determinism subset: the index of the first job of every task (of the whole validation).
pub fn determinism_jobs(all: &[Job]) -> Vec<u32> {
    let mut seen = BTreeSet::new();
    all.iter()
        .filter(|j| seen.insert(j.task.id.clone()))
        .map(|j| j.index)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hymes_arena::{Task, registry};
    use hymes_loop::jobs;

    #[test]
    fn shards_partition_the_jobs_by_whole_blocks() {
        let tasks: Vec<_> = registry().iter().take(3).map(Task::spec).collect();
        let all = jobs(&tasks, Some(20), 3);
        for n in 1..=5 {
            let mut seen: Vec<u32> = Vec::new();
            for i in 1..=n {
                let shard = Shard::new(i, n).expect("a shard");
                let part = shard_jobs(&all, 8, shard);
                assert_eq!(part, shard_jobs(&all, 8, shard));
                for j in &part {
                    // The whole block is in this shard.
                    for k in &all {
                        if k.task.id == j.task.id && k.seed / 8 == j.seed / 8 {
                            assert!(part.contains(k));
                        }
                    }
                }
                seen.extend(part.iter().map(|j| j.index));
            }
            seen.sort_unstable();
            assert_eq!(seen, (0..all.len() as u32).collect::<Vec<_>>(), "n = {n}");
        }
    }

    #[test]
    fn shard_syntax_is_one_based() {
        assert_eq!("1/2".parse::<Shard>(), Ok(Shard { index: 1, count: 2 }));
        assert_eq!("2/2".parse::<Shard>(), Ok(Shard { index: 2, count: 2 }));
        assert_eq!(Shard { index: 2, count: 3 }.to_string(), "2/3");
        for bad in ["0/2", "3/2", "1/0", "1", "a/b", "1/2/3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        assert!(
            "3/2"
                .parse::<Shard>()
                .expect_err("past the count")
                .contains("1-based")
        );
    }

    #[test]
    fn the_determinism_subset_is_the_first_episode_of_each_task() {
        let tasks: Vec<_> = registry().iter().take(2).map(Task::spec).collect();
        let all = jobs(&tasks, Some(3), 0);
        assert_eq!(determinism_jobs(&all), vec![0, 3]);
    }
}
