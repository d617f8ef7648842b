//! What a one-axis run is asked for and what it yields: the run's spec, its
//! output and trace rows, the sensor log kept for recording, and its errors.

use std::sync::Arc;

use twin_estimation::kalman::Gaussian;
use twin_estimation::metrics::{PhaseKey, PhaseStat};
use twin_estimation::{EstimationError, Node};
use twin_mechanics::MechanicsError;
use twin_sensors::{GyroSample, SensorError};

use crate::model::capacitive::{CapacitiveError, CapacitiveSetup};
use crate::model::derived::DeriveError;
use crate::model::six_axis::SixAxisError;
use crate::model::stage::StageError;
use crate::scene::UpdateModel;

/// A failure of one run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The estimator failed numerically.
    #[error("case {case}, seed {seed}: estimation: {source}")]
    Estimation {
        /// Case id.
        case: String,
        /// Seed index.
        seed: u64,
        /// Cause.
        source: EstimationError,
    },
    /// The modal plant or the periodic disturbance could not be built.
    #[error("case {case}: setup: {source}")]
    Mechanics {
        /// Case id.
        case: String,
        /// Cause.
        source: MechanicsError,
    },
    /// The stage plant could not be built.
    #[error("case {case}: setup: {source}")]
    Stage {
        /// Case id.
        case: String,
        /// Cause.
        source: StageError,
    },
    /// A sensor could not be built or stepped.
    #[error("case {case}: setup: {sensor}: {source}")]
    Sensor {
        /// Case id.
        case: String,
        /// Which sensor (`"analog sensor"`, `"threshold detector"`, `"gyro"`).
        sensor: &'static str,
        /// Cause.
        source: SensorError,
    },
    /// The capacitive thresholds could not be set up.
    #[error("case {case}: setup: electrodes: {source}")]
    Capacitive {
        /// Case id.
        case: String,
        /// Cause.
        source: CapacitiveError,
    },
    /// Capacitive thresholds were asked for without their electrode tables.
    #[error("case {case}: setup: capacitive thresholds without electrode tables")]
    MissingElectrodeTables {
        /// Case id.
        case: String,
    },
    /// An ILC case with an empty period.
    #[error("case {case}: setup: the ILC period is empty or its learned harmonics exceed Nyquist")]
    EmptyIlcPeriod {
        /// Case id.
        case: String,
    },
    /// The scene's constants could not be derived.
    #[error("setup: {source}")]
    Derive {
        /// Cause.
        source: DeriveError,
    },
    /// The scene's six-axis study failed.
    #[error("setup: {source}")]
    SixAxis {
        /// Cause.
        source: SixAxisError,
    },
    /// A scene-level condition of the study (a message, no cause below it).
    #[error("case {case}: setup: {message}")]
    Setup {
        /// Case id.
        case: String,
        /// What is wrong.
        message: String,
    },
    /// The closed loop diverged (e.g. an unstable ILC gain).
    #[error(
        "case {case}, seed {seed}: the closed loop diverged (|θ| > {limit_rad} rad at tick {tick})"
    )]
    Diverged {
        /// Case id.
        case: String,
        /// Seed index.
        seed: u64,
        /// Where.
        tick: u64,
        /// Limit [rad].
        limit_rad: f64,
    },
}

/// One row of a run's trace: a filter node with its truth and input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// The filter node.
    pub node: Node<2>,
    /// True `[θ, θ̇]` at the node.
    pub truth: [f64; 2],
    /// Smoothed estimate.
    pub smoothed: Gaussian<2>,
    /// Nominal input held over the node's period [V].
    pub input_v: f64,
}

/// What a run yields.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// Per-phase errors of the filter's a posteriori rate.
    pub filter_phases: Vec<PhaseStat>,
    /// Per-phase errors of the smoothed rate.
    pub smoother_phases: Vec<PhaseStat>,
    /// RMS of `θ − r` over the slow samples of the averaged cycles [rad].
    pub tracking_rms_rad: f64,
    /// Per-phase means of the true angle (Fig. 4's abscissa), estimator
    /// variances and gyro output.
    pub phase_extra: Vec<(PhaseKey, PhaseExtra)>,
    /// Gyro samples taken.
    pub gyro_samples: usize,
    /// Capacitive maxima rejected as turnarounds.
    pub capacitive_rejected: u64,
    /// Capacitive events emitted.
    pub capacitive_events: u64,
    /// The full trace, when asked for.
    pub trace: Option<Vec<TraceRow>>,
    /// Stage plants: peak-to-peak motion of each axis `[x, y, z, rx, ry, rz]`
    /// over the ticks of the averaged cycles, translations divided by half
    /// the platform's x side (the tilt-equivalent angle at its edge) [rad].
    pub cross_axis_amplitude_rad: Option<[f64; 6]>,
    /// Augmented-filter runs: the final estimate of the analog sensor's gain
    /// and offset.
    pub analog_gain: Option<AnalogGainEstimate>,
    /// The sensor streams for recording (runs with `keep_trace` only).
    pub sensor_log: Option<SensorLog>,
    /// The threshold-interval calibrations of the gyro (`[gyro] enabled`,
    /// thresholds on, `calibration.intervals`): the whole run, then each
    /// `calibration.record_s`.
    pub interval: Vec<crate::model::gyro::IntervalRecord>,
}

/// Most capacitance readouts kept per array and run for recording (8 MiB).
pub const MAX_READOUT_SAMPLES: usize = 1 << 20;

/// Sensor streams of a run kept for the Rerun recording (`keep_trace` runs
/// only, so the other runs do not pay for them).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorLog {
    /// Every sample of the virtual gyro (`[gyro] enabled`), on its own clock.
    pub gyro: Vec<GyroSample>,
    /// Capacitive thresholds: the noisy readout of every array at every tick
    /// of the averaged cycles (at most [`MAX_READOUT_SAMPLES`] per array).
    pub capacitance: Option<crate::model::capacitive::CapacitanceReadout>,
    /// Stage plants: `(tick, [x, y, z, rx, ry, rz])` of the platform at
    /// every slow sample [m, rad].
    pub pose: Vec<(u64, [f64; 6])>,
    /// The rapier plant: `(tick, every body's true pose)` at the slow
    /// samples of the recorded 3D window ([`crate::scene::Scene::stage_window`]:
    /// the last averaged cycles, at most [`crate::scene::MAX_STAGE_FRAMES`]),
    /// bodies in `display_geometry`'s order; empty for other plants.
    pub body_poses: Vec<(u64, Vec<twin_mechanics::stage::BodyPose>)>,
}

/// Which estimator a run uses.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum FilterKind {
    /// The paper's 2-state `[θ, θ̇]` filter, which believes the analog gain is 1.
    #[default]
    TwoState,
    /// The 4-state `[θ, θ̇, γ, β]` filter that estimates the analog sensor's
    /// gain and offset online (`twin_estimation::augmented`).
    AugmentedGain,
    /// The 3-state `[θ, θ̇, b]` filter with an input bias
    /// (`filter.estimate_input_bias`).
    InputBias,
    /// The 4-state `[θ, θ̇, b, z]` filter with the input bias and eq. 2's
    /// hysteresis offset (`filter.estimate_hysteresis`).
    Hysteresis,
}

/// The augmented filter's final posterior of the analog sensor's gain and
/// offset (= the smoothed value: the end of the run has seen all the data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalogGainEstimate {
    /// The true gain `1 + analog_gain_error`.
    pub true_gain: f64,
    /// `γ̂`.
    pub gain: f64,
    /// `√P_γγ`.
    pub gain_std: f64,
    /// `β̂` [rad] (the true offset is 0).
    pub offset_rad: f64,
    /// `√P_ββ` [rad].
    pub offset_std_rad: f64,
}

/// What to run: one update model and seed of a case.
#[derive(Debug, Clone)]
pub struct RunSpec {
    /// Threshold update model (`None`: analog only).
    pub update: UpdateModel,
    /// Seed index (main seeds `0..S`, held-out `S..2S`).
    pub seed_index: u64,
    /// ILC learning gain [V/rad] for ILC cases.
    pub ilc_gain_v_per_rad: Option<f64>,
    /// Keep the full trace.
    pub keep_trace: bool,
    /// Tabulated electrodes when the scene's thresholds are capacitive.
    pub capacitive: Option<Arc<CapacitiveSetup>>,
}

/// Per-phase means beyond the rate error (after `finish`, the `_sum` fields
/// hold means over the averaged cycles).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseExtra {
    /// True angle [rad].
    pub angle_sum: f64,
    /// Filter's a posteriori rate variance [(rad/s)²].
    pub rate_var_filter_sum: f64,
    /// Smoother's rate variance [(rad/s)²].
    pub rate_var_smoother_sum: f64,
    /// Gyro output interpolated at the node's time [V].
    pub gyro_v_sum: f64,
    /// Cycles averaged.
    pub n: u32,
}
