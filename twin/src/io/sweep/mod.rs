//! The files of `twin sweep` (docs/sweep.md): the tidy table (CSV,
//! Parquet), the summary per point (CSV, JSON), the figures, `spec.json`;
//! a shard's folder and the merge of shards; the Slurm scripts.

pub mod figure;
pub mod shard;
pub mod slurm;
pub mod tables;
