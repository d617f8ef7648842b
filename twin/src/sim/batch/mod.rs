//! The batched engine (issue 14): many seeds of one modal-axis case at
//! once, on CPU threads or a wgpu compute kernel in `f64`, with a
//! counter-based generator both back ends share (docs/design.md, "Batched
//! engine").
//!
//! It covers the `[plant]` modal axis with hysteresis, the periodic and the
//! white input disturbance, the analog sensor, ideal thresholds, no control
//! or PD, the 2-state threshold filter (both updates), the RTS smoother and
//! the per-phase metrics of Table I. Anything else is
//! [`BatchError::Unsupported`] naming the scene key: stage plants,
//! capacitive thresholds, ILC, the gyro and interval calibration, the rate
//! low-pass and `[fault]` (the threshold filter's event gate is applied, as in
//! `twin run`).
//!
//! Where it differs from `twin run` ([`crate::sim::run`]): the white noises
//! come from Philox ([`philox`]) instead of ChaCha, and the plant's input
//! noise is drawn once per slow period from its exact covariance instead of
//! once per tick (the same distribution at the period ends; inside a
//! period the crossing search sees the noise's conditional mean). With the
//! white input noise off and the same analog noise fed in, the two engines
//! agree to rounding (`tests/batch.rs`).

pub mod error;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod kalman;
pub mod lane;
pub mod math;
pub mod philox;
pub mod plan;
pub mod run;

pub use error::BatchError;
pub use lane::{Noise, PhiloxNoise, SlotSums};
pub use plan::{Plan, SeedPlan, coverage};
pub use run::{Backend, Lane, SeedMetrics, metrics, run_batch, run_batch_lanes, run_lanes};
