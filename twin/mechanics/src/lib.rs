//! Mechanical models for the digital twin of a piezoelectric microstage
//! (Edamana et al. 2015, threshold-sensing Kalman filter).
//!
//! * [`modal`] — one underdamped second-order axis and its exact
//!   zero-order-hold (ZOH) discretisation in closed form, plus the
//!   discretised process-noise covariance.
//! * [`disturbance`] — actuator hysteresis as a direction-dependent input
//!   offset (paper eq. 2) and a multi-tone periodic input disturbance.
//! * [`plant`] — the [`Plant`] trait (one fast-clock tick at a time) and the
//!   [`ModalPlant`] implementation built on [`ModalAxis`].
//!
//! Conventions: `f64` everywhere, SI units (seconds, hertz, radians, volts),
//! state vectors are `[angle_rad, rate_rad_s]`. Time is an integer tick of
//! the fast clock `T_t = T_s / N`; a time in seconds is always derived as
//! `tick as f64 * tick_s`, never accumulated.

#![warn(missing_docs)]

pub mod disturbance;
pub mod modal;
pub mod plant;
pub mod stage;

#[cfg(test)]
pub(crate) mod test_rng;

pub use disturbance::{Hysteresis, PeriodicDisturbance, Tone};
pub use modal::ModalAxis;
pub use plant::{ModalPlant, ModalPlantConfig, Plant};

/// Errors returned by the constructors and validators of this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MechanicsError {
    /// A scalar parameter is outside its admissible range.
    #[error("invalid parameter `{name}` = {value}: must be {requirement}")]
    InvalidParameter {
        /// Name of the offending parameter (including its unit suffix).
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// Human-readable statement of the admissible range.
        requirement: &'static str,
    },
    /// A frequency band does not satisfy `0 < lo_hz < hi_hz` (both finite).
    #[error("invalid frequency band [{lo_hz}, {hi_hz}] Hz: need 0 < lo < hi, both finite")]
    InvalidBand {
        /// Lower band edge \[Hz\].
        lo_hz: f64,
        /// Upper band edge \[Hz\].
        hi_hz: f64,
    },
    /// A non-zero disturbance amplitude was requested with zero tones.
    #[error("total amplitude {total_amplitude_v} V requested with zero tones")]
    NoTones {
        /// The requested total amplitude \[V\].
        total_amplitude_v: f64,
    },
    /// A matrix that must be invertible is singular.
    #[error("singular {what}")]
    Singular {
        /// Which matrix.
        what: &'static str,
    },
    /// A matrix that must be symmetric positive definite is not.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// The physics engine refused to build the model as described.
    #[error("invalid physics model: {what}")]
    Model {
        /// What was refused.
        what: &'static str,
    },
    /// An iteration or fit did not reach its tolerance.
    #[error("{what} did not converge (residual {residual})")]
    NotConverged {
        /// What was iterated.
        what: &'static str,
        /// The last residual (NaN if not applicable).
        residual: f64,
    },
}

/// Convenience alias for results of this crate.
pub type Result<T> = std::result::Result<T, MechanicsError>;

/// Returns `Ok(())` if `value` is finite, otherwise an
/// [`MechanicsError::InvalidParameter`] naming `name`.
pub(crate) fn require_finite(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(MechanicsError::InvalidParameter {
            name,
            value,
            requirement: "finite",
        })
    }
}

/// Returns `Ok(())` if `value` is finite and `>= 0`.
pub(crate) fn require_non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(MechanicsError::InvalidParameter {
            name,
            value,
            requirement: "finite and >= 0",
        })
    }
}

/// Returns `Ok(())` if `value` is finite and `> 0`.
pub(crate) fn require_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(MechanicsError::InvalidParameter {
            name,
            value,
            requirement: "finite and > 0",
        })
    }
}
