//! The six-axis study's results (the `six_axis` part of summary.json).

use serde::Serialize;

use crate::scene::{ControlKind, PlantKind, UpdateModel};

use crate::model::six_axis::identify::AxisIdentified;
use crate::study::estimator::Estimator;
use crate::study::sixaxis::calibrate3::*;
use crate::study::sixaxis::metrics::SixAxisFilter;

/// One result of one axis.
#[derive(Debug, Clone, Serialize)]
pub struct AxisResult {
    /// Which filter.
    pub filter: SixAxisFilter,
    /// Threshold update model.
    pub update: UpdateModel,
    /// Which estimate.
    pub estimator: Estimator,
    /// Mean over the main seeds of the per-seed best relative velocity
    /// error [ppm] (NaN where no phase was eligible).
    pub best_ppm: f64,
    /// Selection-free best: phases chosen on the main seeds, measured on the
    /// held-out seeds [ppm].
    pub heldout_best_ppm: f64,
    /// Mean over the main seeds of the RMS velocity error at the slow
    /// samples of the averaged cycles [axis units/s].
    pub rms_error_rad_s: f64,
    /// The RMS true velocity over the same samples [axis units/s].
    pub rms_rate_rad_s: f64,
    /// Main seeds without two eligible phases.
    pub seeds_without_selection: u32,
    /// The per-seed values (`seeds.json`, not in `summary.json`).
    #[serde(skip)]
    pub per_seed: Vec<crate::study::seeds::Series>,
}

/// One axis of the summary.
#[derive(Debug, Clone, Serialize)]
pub struct AxisSummary {
    /// Axis name.
    pub axis: &'static str,
    /// Driven by its own pattern.
    pub driven: bool,
    /// Its reach `(H H⁺)_nn` (module docs).
    pub reach: f64,
    /// Its least-squares leg pattern [V/V].
    pub pattern: [f64; 4],
    /// Identified from the twin.
    pub identified: AxisIdentified,
    /// The linearisation's mode [Hz].
    pub linear_hz: f64,
    /// The linearisation's damping ratio.
    pub linear_zeta: f64,
    /// Scale `a` [axis units].
    pub amplitude_rad: f64,
    /// Predicted steady-state amplitude (linearisation) [axis units].
    pub predicted_rad: f64,
    /// Mean over the main seeds of the peak-to-peak motion over the
    /// averaged cycles [axis units].
    pub motion_pp_rad: f64,
    /// Drive frequency of its phase clock [Hz].
    pub clock_freq_hz: f64,
    /// Threshold levels [axis units].
    pub levels_rad: Vec<f64>,
    /// Analog noise std [axis units].
    pub analog_noise_std_rad: f64,
    /// Results per filter kind, update model and estimator.
    pub results: Vec<AxisResult>,
    /// With `six_axis.control` given: per update model (the one closing
    /// the loop; the same recording for every model in open loop), the
    /// RMS tracking error of a driven axis.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking: Option<Vec<Tracking>>,
}

/// The tracking error of one driven axis under one update model.
#[derive(Debug, Clone, Serialize)]
pub struct Tracking {
    /// Threshold update model of the per-axis filter in the loop (open
    /// loop: of the filters run on the shared recording).
    pub update: UpdateModel,
    /// Mean over the main seeds of the RMS of `θ − r` at the slow samples
    /// of the averaged cycles [axis units].
    pub rms_rad: f64,
}

/// `summary.json` `"six_axis"`.
#[derive(Debug, Clone, Serialize)]
pub struct SixAxisSummary {
    /// The plant stepped.
    pub plant: PlantKind,
    /// Main seeds (as many held out).
    pub seeds: u32,
    /// Singular values of the drive map `H` [rad/V].
    pub singular_values_rad_per_v: Vec<f64>,
    /// Independent drive patterns.
    pub rank: usize,
    /// Axes with reach >= [`MIN_REACH`].
    pub drivable: Vec<&'static str>,
    /// `six_axis.control` when given: `"none"` (open loop) or `"pd"` (per
    /// driven axis, a PD on its per-axis filter; the coupled filter runs on
    /// the same samples and applied inputs without closing the loop).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlKind>,
    /// Per axis.
    pub axes: Vec<AxisSummary>,
    /// The three-axis gyro's sensitivity-matrix calibration (`[gyro]
    /// enabled`; module docs of [`Calibration3`]).
    pub calibration3: Option<Calibration3>,
}
