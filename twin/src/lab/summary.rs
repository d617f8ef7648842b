//! `summary.json` of `twin estimate`: what the command computes on a
//! recording, and nothing else.
//!
//! The keys it shares with `twin run`'s summary ([`crate::study::summary::Summary`])
//! have the same names, JSON types and meanings: `scene` (here the recording's
//! analog file), `seeds` (1: one recording), and per row `case` (`"recording"`),
//! `label` (the analog file), `thresholds`, `estimator`, `update`. Everything
//! of the run's summary that needs the truth (errors in ppm, phase selection,
//! tracking error) or a scene (selection rules, drive frequency, peak
//! reference rate, capacitive counts, ILC searches, calibrations) is absent,
//! not `null`. The recording's own statistics go under `recording`, a key
//! only `twin estimate` writes (as `identified` and `coupling` are written
//! only by some scenes).

use serde::{Serialize, Serializer};
use twin_estimation::ThresholdUpdate;
use twin_estimation::hysteresis::Z_INDEX;
use twin_estimation::kalman::Gaussian;

use crate::study::estimator::Estimator;

/// `summary.json` of a recording.
#[derive(Debug, Clone, Serialize)]
pub struct LabSummary {
    /// The recording's analog file (the place of the run's scene name).
    pub scene: String,
    /// Runs summarised: 1 (one recording).
    pub seeds: u32,
    /// One row per estimator (filter, smoother) of the model's update.
    pub rows: Vec<LabRow>,
    /// What the recording contained and how the model fitted it.
    pub recording: Recording,
}

/// One estimator's row (the identity fields of [`crate::study::summary::Row`]).
#[derive(Debug, Clone, Serialize)]
pub struct LabRow {
    /// `"recording"` (the run's case id).
    pub case: &'static str,
    /// The recording's analog file (the run's case label).
    pub label: String,
    /// Threshold sensing used (the update is not `none`).
    pub thresholds: bool,
    /// Which estimate: [`Estimator::Filter`] or [`Estimator::Smoother`]
    /// (the run's names).
    pub estimator: Estimator,
    /// The threshold update of the model.
    #[serde(serialize_with = "update_name")]
    pub update: ThresholdUpdate,
}

/// The recording's statistics (`summary.json` key `recording`).
#[derive(Debug, Clone, Serialize)]
pub struct Recording {
    /// The analog file.
    pub analog: String,
    /// The events file.
    pub events: String,
    /// The model file.
    pub model: String,
    /// The model's threshold update.
    #[serde(serialize_with = "update_name")]
    pub update: ThresholdUpdate,
    /// Analog rows read (the first sets the start).
    pub analog_rows: u64,
    /// Event rows read.
    pub event_rows: u64,
    /// Filter nodes that are events.
    pub event_nodes: u64,
    /// Filter nodes (samples after the first, and events used).
    pub nodes: u64,
    /// Tick of the first analog row.
    pub first_tick: u64,
    /// Tick of the last analog row.
    pub last_tick: u64,
    /// `T_t` [s].
    pub tick_s: f64,
    /// `(last_tick − first_tick) · T_t` [s].
    pub duration_s: f64,
    /// Sample intervals.
    pub interval_ticks: IntervalTicks,
    /// Mean normalised innovation squared `ν²/S`.
    pub mean_nis: MeanNis,
    /// Largest |rate| at an analog sample.
    pub max_abs_rate_rad_s: MaxRate,
    /// Whether `trace.csv` was written.
    pub trace_csv: bool,
    /// The tables written besides `summary.json` (`trace.csv`, `rates.csv`
    /// or `trace.parquet`, `rates.parquet`; no trace with `--no-trace`).
    pub outputs: Vec<String>,
    /// The filter's states beyond `[θ, θ̇]` and their final estimates.
    pub states: FilterStates,
    /// How to read the files.
    pub notes: &'static str,
}

/// The sample intervals of a recording [ticks].
#[derive(Debug, Clone, Copy, Serialize)]
pub struct IntervalTicks {
    /// The model's `ticks_per_sample`.
    pub nominal: u64,
    /// Shortest interval.
    pub min: u64,
    /// Longest interval.
    pub max: u64,
    /// Intervals different from `nominal`.
    pub off_nominal: u64,
}

/// Mean NIS by node kind: near 1 when the model's noise levels fit the data.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MeanNis {
    /// Over the analog samples.
    pub analog: f64,
    /// Over the threshold events with a noisy update (`null` if none: the
    /// perfect update has `S = 0`).
    pub threshold: Option<f64>,
}

/// The filter model of a recording (`model.toml`'s `[input_bias]`,
/// `[hysteresis]`) and the final estimates of its offsets: the filter's
/// posterior at the last node, which is also the smoother's estimate there
/// (with a walk PSD of 0, the estimate of a constant from the whole record).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct FilterStates {
    /// `"axis"` (`[θ, θ̇]`), `"input_bias"` (`[θ, θ̇, b]`) or
    /// `"hysteresis"` (`[θ, θ̇, b, z]`).
    pub filter: &'static str,
    /// The input bias `b` [V] (absent for `"axis"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub input_bias_v: Option<MeanStd>,
    /// Eq. 2's hysteresis amplitude `δu = s z` [V], `s` the sign of the
    /// input's last direction (`"hysteresis"` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hysteresis_amplitude_v: Option<MeanStd>,
}

/// An estimate and its standard deviation.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MeanStd {
    /// The estimate.
    pub mean: f64,
    /// Its standard deviation.
    pub std: f64,
}

impl MeanStd {
    /// Entry `i` of a Gaussian, its sign times `sign`.
    fn of<const NX: usize>(g: &Gaussian<NX>, i: usize, sign: f64) -> Self {
        Self {
            mean: sign * g.x[i],
            std: g.p[(i, i)].max(0.0).sqrt(),
        }
    }
}

impl FilterStates {
    /// The 2-state filter: no offsets.
    pub fn axis() -> Self {
        Self {
            filter: "axis",
            input_bias_v: None,
            hysteresis_amplitude_v: None,
        }
    }

    /// The input-bias filter at its posterior `g` (`[θ, θ̇, b]`).
    pub fn input_bias(g: &Gaussian<3>) -> Self {
        Self {
            filter: "input_bias",
            input_bias_v: Some(MeanStd::of(g, 2, 1.0)),
            hysteresis_amplitude_v: None,
        }
    }

    /// The hysteresis filter at its posterior `g` (`[θ, θ̇, b, z]`), `sign`
    /// the sign `s` of `z = s δu` there.
    pub fn hysteresis(g: &Gaussian<4>, sign: f64) -> Self {
        Self {
            filter: "hysteresis",
            input_bias_v: Some(MeanStd::of(g, 2, 1.0)),
            hysteresis_amplitude_v: Some(MeanStd::of(g, Z_INDEX, sign)),
        }
    }
}

/// Largest |rate| at an analog sample [rad/s].
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct MaxRate {
    /// Of the filter's estimate.
    pub filter: f64,
    /// Of the smoother's estimate.
    pub smoother: f64,
}

impl IntervalTicks {
    /// No interval seen yet.
    pub fn new(nominal: u64) -> Self {
        Self {
            nominal,
            min: u64::MAX,
            max: 0,
            off_nominal: 0,
        }
    }

    /// Count one interval of `ticks`.
    pub fn add(&mut self, ticks: u64) {
        self.min = self.min.min(ticks);
        self.max = self.max.max(ticks);
        self.off_nominal += u64::from(ticks != self.nominal);
    }
}

impl MaxRate {
    /// The larger of each.
    pub fn max(self, other: Self) -> Self {
        Self {
            filter: self.filter.max(other.filter),
            smoother: self.smoother.max(other.smoother),
        }
    }
}

/// What `notes` says.
pub const NOTES: &str = "No truth in a recording: the rows carry no error metrics, phase selection or tracking error \
                         (they need the true rate); trace.csv has the columns of `twin run` with x_true, v_true empty; \
                         rates.csv has the filtered and smoothed rate (and std) at every analog sample. NIS (nu^2/S) near 1 \
                         means the model's noise levels are consistent with the data.";

impl LabSummary {
    /// The summary of a recording: a filter and a smoother row for the
    /// model's update, named `estimators` (the names `twin run` gives the
    /// same filter: `filter`/`smoother`, `bias_filter`/`bias_smoother`,
    /// `hyst_filter`/`hyst_smoother`).
    pub fn new(recording: Recording, estimators: [Estimator; 2]) -> Self {
        let row = |estimator| LabRow {
            case: "recording",
            label: recording.analog.clone(),
            thresholds: recording.update != ThresholdUpdate::None,
            estimator,
            update: recording.update,
        };
        Self {
            scene: recording.analog.clone(),
            seeds: 1,
            rows: estimators.into_iter().map(row).collect(),
            recording,
        }
    }

    /// The JSON text, pretty-printed, keys sorted at every level (through a
    /// `serde_json::Value`, whose maps are ordered by key: the order
    /// `twin estimate` has always written).
    ///
    /// # Errors
    /// Serialisation failure (not expected for these types).
    pub fn to_json(&self) -> serde_json::Result<String> {
        serde_json::to_string_pretty(&serde_json::to_value(self)?)
    }
}

fn update_name<S: Serializer>(u: &ThresholdUpdate, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(u.name())
}
