//! Studies over simulated runs: the scene runner and its Table I reduction,
//! the coupling sweep, the six-axis study, gyro calibration, stage modes,
//! electrode curves, and the deterministic job runner they share.

pub mod calibrate;
pub mod electrodes;
pub mod experiment;
pub mod jobs;
pub mod modes;
pub mod sixaxis;
