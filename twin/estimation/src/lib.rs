//! # twin-estimation
//!
//! Threshold-event Kalman filtering for a piezoelectric microstage, after
//! Edamana et al., "Estimation With Threshold Sensing for Gyroscope Calibration
//! Using a Piezoelectric Microstage", IEEE TCST 2015 (called "the paper" below).
//!
//! This crate depends on nalgebra alone: it knows nothing of the simulator, the
//! sensors or the viewer, so a lab can run it on recorded data.
//!
//! ## Notation (the paper's, written once)
//! * `x` state, `u` input, `y` measurement; `A B` the discrete transition and input
//!   matrices over an interval, `Q` the discrete process-noise covariance over that
//!   interval, `R` the measurement-noise variance.
//! * `P` is an *a priori* covariance, `Z` an *a posteriori* one (eqs. 7–9).
//! * `C_p` is the analog sensor's output row (eq. 3), `C_t` the threshold
//!   sensor's (eq. 5), `y_t0` a threshold level.
//! * Time is an integer count of fast-clock ticks `T_t = T_s / N` (eq. 4).
//!
//! ## Non-finite inputs
//! Every filter, smoother, discretisation, fit, accumulator and calibration
//! entry point answers a NaN or an infinity in its input with
//! [`EstimationError::NonFinite`] (or `None` where it returns an `Option`),
//! and a rejected filter step leaves the filter as it was
//! (`tests/nonfinite.rs`). The scalar closed forms (`ln_gamma`,
//! `student_t_sf`, `normal_quantile`, `receptance`, `implied_scale_error`,
//! `LinearGyro::output_v`, ...) are functions in the sense of `f64::sin`: a
//! NaN in gives a NaN out, and their callers check.
//!
//! The paper's printed equations have typos; the implemented forms are the
//! corrected ones of `docs/design.md` and are cited as "eq. N (corrected)".

#![warn(missing_docs)]

pub mod augmented;
pub mod calibration;
pub mod control;
pub mod discretise;
pub mod error;
pub mod hypothesis;
pub mod hysteresis;
pub mod identify;
pub mod interval;
pub mod kalman;
pub mod late;
pub mod metrics;
pub mod multi;
pub mod smoother;
pub mod threshold;
pub mod two_state;

pub use discretise::{ContinuousModel, Discrete, TickCache};
pub use error::EstimationError;
pub use kalman::{Gaussian, Innovation};
pub use multi::{MultiRowConfig, MultiRowKalman, MultiRun, RowEvent};
pub use threshold::{Node, NodeKind, ThresholdEvent, ThresholdKalman, ThresholdUpdate};

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, EstimationError>;
