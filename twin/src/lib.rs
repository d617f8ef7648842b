//! # twin
//!
//! The application layer of the microstage twin: scene files, the run loop
//! that couples plant, sensors and estimator tick by tick, the metrics of the
//! paper's Table I, and the files a run writes.

pub mod calibrate;
pub mod capacitive;
pub mod derived;
pub mod electrodes;
pub mod experiment;
pub mod jobs;
pub mod lab;
pub mod modes;
pub mod output;
pub mod record;
pub mod scene;
pub mod sim;
pub mod sixaxis;
pub mod stage;
pub mod trace_format;
pub mod validate;
