//! Sensor models for the digital twin of a piezoelectric microstage
//! (Edamana et al. 2015, threshold-sensing Kalman filter).
//!
//! * [`analog`] — a conventional analog angle sensor with a (possibly
//!   mis-calibrated) multiplicative gain and additive white Gaussian noise.
//! * [`threshold`] — ideal threshold (level-crossing) detectors on the fast
//!   clock, paper eq. 6, in both crossing directions.
//!
//! Conventions: `f64` everywhere, SI units (radians); time is an integer
//! tick of the fast clock `T_t = T_s / N`.

pub mod analog;
pub mod threshold;

#[cfg(test)]
pub(crate) mod test_rng;

pub use analog::AnalogSensor;
pub use threshold::{Crossing, Direction, ThresholdDetector};

/// Errors returned by the constructors and validators of this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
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
    /// A threshold level is NaN or infinite.
    #[error("threshold level #{index} = {level_rad} rad is not finite")]
    NonFiniteLevel {
        /// Index of the sensor (level) in the list.
        index: usize,
        /// The rejected level \[rad\].
        level_rad: f64,
    },
    /// Two threshold levels are equal.
    #[error("threshold levels #{first} and #{second} are both {level_rad} rad")]
    DuplicateLevel {
        /// Index of the first occurrence.
        first: usize,
        /// Index of the repeated occurrence.
        second: usize,
        /// The repeated level \[rad\].
        level_rad: f64,
    },
}

/// Convenience alias for results of this crate.
pub type Result<T> = std::result::Result<T, SensorError>;
