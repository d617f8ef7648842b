//! Simulated runs: the random streams, the one-axis run loop (plant, sensors
//! and estimator tick by tick) and the six-axis simulation.

pub mod batch;
pub mod fault;
pub mod phases;
pub mod run;
pub mod six_axis;
pub mod streams;
pub mod window;
