//! The result of a scene as `summary.json` holds it: the rows of Table I,
//! ILC searches, calibrations, the coupling sweep and the six-axis study.

use serde::Serialize;
use twin_estimation::metrics::PhaseKey;

use crate::model::stage::Identified;
use crate::scene::{CouplingKnob, UpdateModel};
use crate::study::calibrate::CalibrationRow;
use crate::study::estimator::Estimator;
use crate::study::sixaxis::summary::SixAxisSummary;

/// One row of the results table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Case id.
    pub case: String,
    /// Case label.
    pub label: String,
    /// Threshold sensing used.
    pub thresholds: bool,
    /// Which estimate.
    pub estimator: Estimator,
    /// Threshold update model.
    pub update: UpdateModel,
    /// Mean over seeds of the per-seed best relative velocity error [ppm].
    pub best_ppm: f64,
    /// Mean over seeds of the per-seed second best [ppm].
    pub second_ppm: f64,
    /// Mean over seeds of the implied scale error (eq. 23) [ppm].
    pub implied_scale_ppm: f64,
    /// Mean over seeds of `√(best² + second²)` of the relative errors [ppm]:
    /// every "implied scale error" of the paper's Table I equals this
    /// combination of its two columns (e.g. √(326² + 681²) = 755), not eq. 23
    /// evaluated with absolute errors; reported for comparison.
    pub quadrature_ppm: f64,
    /// Selection-free best: phases chosen on the main seeds, error measured on
    /// an independent set of as many seeds [ppm].
    pub heldout_best_ppm: f64,
    /// Selection-free second [ppm].
    pub heldout_second_ppm: f64,
    /// Selection-free implied scale error [ppm].
    pub heldout_implied_scale_ppm: f64,
    /// Standard deviation over seeds of the per-seed best [ppm].
    pub best_std_ppm: f64,
    /// Seeds for which no two eligible phases existed.
    pub seeds_without_selection: u32,
    /// The phases chosen on the main seeds.
    pub selected_phases: Vec<String>,
    /// Stage plants: mean over the main seeds of the peak-to-peak motion of
    /// each axis over the averaged cycles (see
    /// [`crate::sim::run::RunOutput::cross_axis_amplitude_rad`]) [rad].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cross_axis_amplitude_rad: Option<[f64; 6]>,
    /// Mean over seeds of the relative error at each threshold event phase [ppm].
    pub threshold_phase_ppm: Vec<PhaseError>,
    /// Mean RMS tracking error `θ − r` over the averaged cycles [rad].
    pub tracking_rms_rad: f64,
    /// Capacitive thresholds: mean events per run.
    pub capacitive_events_per_run: f64,
    /// Capacitive thresholds: mean maxima rejected (turnarounds) per run.
    pub capacitive_rejected_per_run: f64,
    /// Augmented-filter rows (`filter.estimate_analog_gain`): the online
    /// estimate of the analog sensor's gain and offset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub analog_gain: Option<GainRow>,
    /// The per-seed values of this row's metrics (`seeds.json`, not in
    /// `summary.json`).
    #[serde(skip)]
    pub per_seed: Vec<crate::study::seeds::Series>,
}

/// The augmented filter's final gain and offset estimates of one (case,
/// update), over all `2S` seeds (main and held-out: no phase is selected, so
/// there is no selection bias to guard against).
#[derive(Debug, Clone, Serialize)]
pub struct GainRow {
    /// Runs summarised.
    pub runs: u32,
    /// The true analog gain `1 + analog_gain_error`.
    pub true_gain: f64,
    /// Mean final `γ̂`.
    pub mean_gain: f64,
    /// Mean of `γ̂ − γ` [ppm].
    pub mean_gain_error_ppm: f64,
    /// RMS over runs of `γ̂ − γ` [ppm].
    pub rms_gain_error_ppm: f64,
    /// Mean of the filter's `σ_γ` [ppm].
    pub mean_gain_std_ppm: f64,
    /// Mean of `((γ̂ − γ)/σ_γ)²`: 1 for a consistent filter.
    pub gain_nees: f64,
    /// Runs with `|γ̂ − γ| < 3 σ_γ`.
    pub gain_within_3sigma: u32,
    /// RMS over runs of `β̂` (the true offset is 0) [rad].
    pub rms_offset_rad: f64,
    /// Mean of the filter's `σ_β` [rad].
    pub mean_offset_std_rad: f64,
    /// Mean of `(β̂/σ_β)²`.
    pub offset_nees: f64,
    /// Per-run values (`seeds.json`, not in `summary.json`): `gain_error_ppm`
    /// (`γ̂ − γ`) and `offset_rad` (`β̂`, the true offset being 0), over the
    /// runs in seed order (main seeds, then held-out).
    #[serde(skip)]
    pub per_seed: Vec<crate::study::seeds::Series>,
}

/// The error at one named phase.
#[derive(Debug, Clone, Serialize)]
pub struct PhaseError {
    /// Phase name.
    pub phase: String,
    /// Mean true rate there [rad/s].
    pub rate_rad_s: f64,
    /// Mean relative error [ppm].
    pub error_ppm: f64,
}

/// The ILC gain search of one case.
#[derive(Debug, Clone, Serialize)]
pub struct IlcSearchReport {
    /// Case id.
    pub case: String,
    /// `(gain [V/rad], steady-state RMS tracking error [rad])`, wide grid.
    pub coarse: Vec<(f64, f64)>,
    /// The same for the refined search.
    pub fine: Vec<(f64, f64)>,
    /// Chosen gain [V/rad].
    pub chosen_v_per_rad: f64,
}

/// The whole result of a scene.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Scene name.
    pub scene: String,
    /// Seeds `S` in the main set (the held-out set has as many).
    pub seeds: u32,
    /// Rows of the table.
    pub rows: Vec<Row>,
    /// ILC gain searches.
    pub ilc_search: Vec<IlcSearchReport>,
    /// Gyro calibrations (scenes with `[gyro] enabled = true`).
    pub calibration: Vec<CalibrationRow>,
    /// Selection rules used.
    pub min_speed_fraction: f64,
    /// Selection rules used.
    pub min_separation_fraction: f64,
    /// Drive frequency [Hz].
    pub drive_freq_hz: f64,
    /// Peak reference rate [rad/s].
    pub peak_rate_rad_s: f64,
    /// Stage plants: the rx model identified from the twin.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub identified: Option<Identified>,
    /// `[coupling]` scenes: one entry per knob value.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub coupling: Vec<CouplingRow>,
    /// `[six_axis]` scenes: the six-axis estimation study.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub six_axis: Option<SixAxisSummary>,
}

impl Summary {
    /// The per-seed values of every row (`seeds.json`), keyed
    /// `rows/<case>/<update>/<estimator>`,
    /// `calibration/<case>/<update>/<estimator>/<method>/<source>[/record_<s>]`
    /// and `six_axis/<axis>/<filter>/<update>/<estimator>`.
    pub fn seeds(&self, base_seed: u64) -> crate::study::seeds::SceneSeeds {
        use crate::study::seeds::{RowSeeds, SceneSeeds};
        let mut rows: Vec<RowSeeds> = self
            .rows
            .iter()
            .map(|r| RowSeeds {
                row: format!("rows/{}/{}/{}", r.case, r.update.name(), r.estimator.name()),
                series: r.per_seed.clone(),
            })
            .collect();
        // Calibration rows: `.../<method>/<source>[/record_<s>]`. The held-out
        // two-point calibration is measured at the phases its Table I row
        // chose (the same selection on the same main seeds).
        for c in &self.calibration {
            let tail = format!("{}/{}/{}", c.case, c.update.name(), c.estimator.name());
            let mut row = format!("calibration/{tail}/{}/{}", c.method.name(), c.source.name());
            if let Some(r) = c.requested_record_s {
                row.push_str(&format!("/record_{r}"));
            }
            let mut series = c.per_seed.clone();
            if c.method == crate::study::calibrate::CalibrationMethod::TwoPointHeldout {
                let at = rows
                    .iter()
                    .find(|r| r.row == format!("rows/{tail}"))
                    .and_then(|r| r.series.iter().find(|s| s.metric == "heldout_best_ppm"))
                    .map(|s| s.phases.clone())
                    .unwrap_or_default();
                for s in &mut series {
                    s.phases.clone_from(&at);
                }
            }
            rows.push(RowSeeds { row, series });
        }
        // The gain-augmented filter's online gain and offset estimates.
        for r in &self.rows {
            if let Some(g) = &r.analog_gain {
                rows.push(RowSeeds {
                    row: format!(
                        "analog_gain/{}/{}/{}",
                        r.case,
                        r.update.name(),
                        r.estimator.name()
                    ),
                    series: g.per_seed.clone(),
                });
            }
        }
        if let Some(c) = self.six_axis.as_ref().and_then(|x| x.calibration3.as_ref()) {
            for r in &c.rows {
                let update = r.update.map_or("none", UpdateModel::name);
                rows.push(RowSeeds {
                    row: format!("calibration3/{}/{update}", r.filter),
                    series: r.per_seed.clone(),
                });
            }
        }
        if let Some(x) = &self.six_axis {
            for a in &x.axes {
                rows.extend(a.results.iter().map(|r| RowSeeds {
                    row: format!(
                        "six_axis/{}/{}/{}/{}",
                        a.axis,
                        r.filter.name(),
                        r.update.name(),
                        r.estimator.name()
                    ),
                    series: r.per_seed.clone(),
                }));
            }
        }
        crate::study::seeds::dedup_row_keys(rows.iter_mut().map(|r| &mut r.row));
        SceneSeeds {
            format: SceneSeeds::FORMAT.to_owned(),
            scene: self.scene.clone(),
            base_seed,
            seeds: self.seeds,
            rows,
        }
    }
}

/// One stage variant of a `[coupling]` sweep: the driven axis's accuracy
/// (first case, primary update model, filter) and the cross-axis motion.
#[derive(Debug, Clone, Serialize)]
pub struct CouplingRow {
    /// The knob swept.
    pub knob: CouplingKnob,
    /// Its value.
    pub value: f64,
    /// Case reported.
    pub case: String,
    /// Update model reported.
    pub update: UpdateModel,
    /// Estimator reported.
    pub estimator: Estimator,
    /// Mean per-seed best velocity error of rx [ppm].
    pub best_ppm: f64,
    /// Held-out (selection-free) best velocity error of rx [ppm].
    pub heldout_best_ppm: f64,
    /// Peak-to-peak motion of `[x, y, z, rx, ry, rz]` over the averaged
    /// cycles, mean over the main seeds; translations divided by half the
    /// platform's x side [rad].
    pub cross_axis_amplitude_rad: [f64; 6],
    /// Largest non-rx entry over the rx entry.
    pub cross_axis_ratio: f64,
    /// The identified rx natural frequency of this variant [Hz].
    pub identified_hz: f64,
    /// The identified rx damping ratio.
    pub identified_zeta: f64,
}

/// Per-phase mean profile of one (case, update, estimator) over the main seeds.
#[derive(Debug, Clone)]
pub struct Profile {
    /// Case id.
    pub case: String,
    /// Update.
    pub update: UpdateModel,
    /// Which estimate.
    pub estimator: Estimator,
    /// `(phase, mean angle, mean rate, mean error, mean relative error)`.
    pub phases: Vec<(PhaseKey, f64, f64, f64, f64)>,
}
