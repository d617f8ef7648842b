//! The six-axis stage as the estimators see it: which axes the four leg
//! voltages can drive, each axis identified from the twin, and the plan of
//! a six-axis run (drive patterns, feedforward, per-axis models).
//!
//! # Which axes can be driven
//! The stage has four leg voltages, so at most four independent drive
//! patterns. In modal coordinates (M-normalised shapes `φ_n`, `ω_n`) the
//! static response of mode `n` per leg volt is `H_nk = s_n φ_n,n (φ_nᵀ B)_k / ω_n²`
//! (`s_n = 1` for rotations, `1 / (platform_x / 2)` for translations: the
//! tilt-equivalent angle at the platform edge, rad per V). With `H⁺` its
//! pseudo-inverse (singular values below `1e-6 σ_max` dropped), the
//! least-squares pattern for mode `n` is `p_n = H⁺ e_n` (scaled so the largest
//! leg voltage is 1 V per volt of axis input) and its *reach* is
//! `(H H⁺)_nn ∈ [0, 1]`: the fraction of a pure mode-`n` motion the four legs
//! can produce. An axis is drivable if its reach is at least
//! [`MIN_REACH`]. (On the symmetric stage this generalises `rx_pattern`: the
//! rx pattern is `±1` per leg.)
//!
//! # Units
//! Every axis works in "axis units": rad for rotations, metres divided by
//! half the platform's x side for translations (as the coupling sweep).
//!
//! # Undriven axes
//! An axis with no drive of its own has a per-axis filter with zero input:
//! its motion (cross-coupling from the driven axes) is, to that filter,
//! process noise. Its scale `a_j` (for the analog noise and threshold levels)
//! is the steady-state amplitude the linearisation predicts for the nominal
//! drive, floored at `undriven_floor_fraction` times the smallest drive
//! amplitude; its filter's process noise is the same input-noise fraction of
//! an equivalent gain `a_j / U` (`U`: the largest peak drive voltage).
//! The coupled filter models the coupling, so it needs no such stand-in, but
//! it gets the same process noise on every axis (same disturbance model).
//!

pub mod drive;
pub mod identify;
pub mod plan;

use twin_estimation::EstimationError;

use crate::model::stage::StageModel;

/// Smallest reach `(H H⁺)_nn` of a drivable axis (module docs).
pub const MIN_REACH: f64 = 0.99;

/// A failure of the six-axis study.
#[derive(Debug, thiserror::Error)]
pub enum SixAxisError {
    /// The scene asks for something the stage cannot do.
    #[error("six_axis: key `{key}`: {message}")]
    Scene {
        /// Dotted key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// The stage could not be built or stepped.
    #[error("six_axis: stage: {0}")]
    Mechanics(#[from] twin_mechanics::MechanicsError),
    /// The estimator failed numerically.
    #[error("six_axis: estimation (seed {seed}): {source}")]
    Estimation {
        /// Seed index.
        seed: u64,
        /// Cause.
        source: EstimationError,
    },
    /// The pseudo-inverse of the drive patterns failed.
    #[error("six_axis: drive patterns: {0}")]
    DrivePatterns(&'static str),
    /// The free-decay fit of an axis failed.
    #[error("six_axis: identifying axis {axis}: {source}")]
    Identify {
        /// Axis name.
        axis: &'static str,
        /// Cause.
        source: EstimationError,
    },
    /// The free decay of an axis gave no damped oscillation.
    #[error(
        "six_axis: identifying axis {axis}: the free decay gave f_n = {natural_freq_hz} Hz, zeta = {damping_ratio}"
    )]
    BadFit {
        /// Axis name.
        axis: &'static str,
        /// Fitted natural frequency [Hz].
        natural_freq_hz: f64,
        /// Fitted damping ratio.
        damping_ratio: f64,
    },
    /// An axis's feedforward or filter model could not be built.
    #[error("six_axis: {what} of {axis}: {source}")]
    AxisModel {
        /// `"feedforward"` or `"model"`.
        what: &'static str,
        /// Axis name.
        axis: &'static str,
        /// Cause.
        source: EstimationError,
    },
    /// The linearisation's frequency response is singular at a drive
    /// frequency.
    #[error("six_axis: singular frequency response")]
    SingularResponse,
    /// A driven axis's PD gains are not finite.
    #[error("six_axis: PD gains of {axis} are not finite (identified gain {gain_rad_per_v:?})")]
    PdGains {
        /// Axis name.
        axis: &'static str,
        /// The identified gain [axis units/V].
        gain_rad_per_v: Option<f64>,
    },
    /// The periodic disturbance of a driven axis could not be built.
    #[error("six_axis: periodic disturbance: {0}")]
    Disturbance(#[source] twin_mechanics::MechanicsError),
    /// A sensor could not be built or stepped.
    #[error("six_axis: {sensor}: {source}")]
    Sensor {
        /// Which sensor (`"gyro"`, `"analog sensor"`, `"threshold detector"`).
        sensor: &'static str,
        /// Cause.
        source: twin_sensors::SensorError,
    },
    /// The stage left the divergence limit (an unstable closed loop).
    #[error(
        "six_axis: seed {seed}: the stage diverged at tick {tick} (|θ| > {limit_rad} axis units)"
    )]
    Diverged {
        /// Seed index.
        seed: u64,
        /// Where.
        tick: u64,
        /// Limit [axis units].
        limit_rad: f64,
    },
    /// A setup condition of the gyro calibration (a message, no cause below
    /// it).
    #[error("six_axis: {0}")]
    Setup(String),
}

/// Half the platform's x side: translations are divided by it [m].
pub fn edge_m(m: &StageModel) -> f64 {
    0.5 * m.params.platform_x_m
}

/// Axis-unit scale of each DOF (module docs).
pub fn axis_scale(m: &StageModel) -> [f64; 6] {
    let e = edge_m(m);
    [1.0 / e, 1.0 / e, 1.0 / e, 1.0, 1.0, 1.0]
}
