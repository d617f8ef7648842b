//! `twin sweep` (issue 14): a scene run over a design of points in its key
//! space, every point × seed with the per-seed engine, reduced to a tidy
//! table and a summary per point; and its sharding for clusters (issue 15).
//!
//! Inside, lowest first: [`error`]; [`item`] (an item's result); [`spec`] (the spec file and the resolved
//! [`spec::Plan`]); [`design`] (grid, one-at-a-time axes, random and Latin
//! hypercube points); [`shard`] (the items point × seed and their
//! deterministic partition); [`run`] (an item's run, and the engines);
//! [`batched`] (a point's items on the batched engine); [`table`] (the tidy
//! table and the per-point summary). Files are written by
//! [`crate::io::sweep`]. docs/sweep.md describes the formats.

pub mod batched;
pub mod design;
pub mod error;
pub mod item;
pub mod run;
pub mod shard;
pub mod spec;
pub mod table;

pub use error::SweepError;
