//! Studies over simulated runs: the scene runner and its Table I reduction,
//! the coupling sweep, the six-axis study, gyro calibration, stage modes,
//! electrode curves, and the deterministic job runner they share.
//!
//! Inside the layer, lowest first: [`estimator`], [`stats`], [`error`] and
//! [`summary`] (the result types); [`reduce`] and [`calibrate`] (one row
//! from its runs); [`runner`] (the cases of a scene); [`coupling`] (stage
//! variants of a scene); [`experiment`] (a whole scene).

pub mod calibrate;
pub mod compare;
pub mod coupling;
pub mod electrodes;
pub mod error;
pub mod estimator;
pub mod experiment;
pub mod jobs;
pub mod modes;
pub mod reduce;
pub mod runner;
pub mod seeds;
pub mod sixaxis;
pub mod stats;
pub mod summary;
pub mod sweep;
