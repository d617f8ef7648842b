//! Sensor models for the digital twin of a piezoelectric microstage
//! (Edamana et al. 2015, threshold-sensing Kalman filter).
//!
//! * [`analog`] — a conventional analog angle sensor with a (possibly
//!   mis-calibrated) multiplicative gain and additive white Gaussian noise.
//! * [`threshold`] — ideal threshold (level-crossing) detectors on the fast
//!   clock, paper eq. 6, in both crossing directions.
//! * [`electrode`] — annular-sector capacitive electrode arrays whose
//!   capacitance peaks at a chosen angle, insensitive to gap and tilt.
//! * [`peak`] — a peak detector on noisy fast-clock capacitance samples that
//!   turns passes through an array's peak into (late) threshold events and
//!   rejects turnarounds (its timing error vs SNR is the `peak_timing`
//!   example).
//! * [`gyro`] — the virtual three-axis MEMS gyro payload on its own clock.
//! * [`faults`] — dropped, doubled and spurious pulses of a threshold sensor,
//!   at set rates, from a seeded stream.
//!
//! Conventions: `f64` everywhere, SI units (radians); time is an integer
//! tick of the fast clock `T_t = T_s / N`.

#![warn(missing_docs)]

pub mod analog;
pub mod electrode;
pub mod faults;
pub mod gyro;
pub mod peak;
pub(crate) mod special;
pub mod threshold;

#[cfg(test)]
pub(crate) mod test_rng;

pub use analog::AnalogSensor;
pub use electrode::{
    ElectrodeAnalysis, ElectrodeArray, FringeModel, Peak, PeakSensitivity, Perturbation, Pose,
    analyse_arrays,
};
pub use faults::{Fate, PulseFaults};
pub use gyro::{Gyro3, GyroSample, GyroSampler};
pub use peak::{PeakDetector, PeakDetectorConfig, PeakEvent, PeakOutcome, RejectReason};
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
    /// A count parameter is outside its admissible range.
    #[error("invalid count `{name}` = {value}: must be {requirement}")]
    InvalidCount {
        /// Name of the offending parameter.
        name: &'static str,
        /// The rejected value.
        value: usize,
        /// Human-readable statement of the admissible range.
        requirement: &'static str,
    },
    /// A tilt closes the electrode gap somewhere over the electrodes.
    #[error("electrodes touch: smallest local gap {min_gap_m} m is not > 0")]
    ElectrodesTouch {
        /// Smallest local gap over the electrode area \[m\] (`≤ 0`).
        min_gap_m: f64,
    },
    /// Samples were given out of time order.
    #[error("time {time_s} s is not after the previous time {previous_s} s")]
    NonMonotonicTime {
        /// The previous time \[s\].
        previous_s: f64,
        /// The rejected time \[s\].
        time_s: f64,
    },
}

/// Convenience alias for results of this crate.
pub type Result<T> = std::result::Result<T, SensorError>;
