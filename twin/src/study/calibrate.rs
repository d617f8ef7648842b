//! Calibrating the virtual gyro with the stage's estimated rates (paper
//! section IV-D, and beyond it: many phases by weighted least squares).
//!
//! At each phase of the averaged cycles a run has the cycle-averaged
//! estimated rate `ω̂` (filter or smoother) and the gyro's output `V`
//! interpolated to the node times on the gyro's own clock and averaged over
//! the same cycles. The calibration sees only `(ω̂, V)`; its result is
//! compared with the gyro's true `K` and `V_b` — the true calibration error,
//! not only eq. 23's implied one.

use serde::Serialize;
use twin_estimation::calibration::{two_point, weighted_line_fit};
use twin_estimation::metrics::{PhaseKey, PhaseStat, Selection, best_two, select_phases};

use crate::scene::{Scene, UpdateModel};
use crate::sim::run::RunOutput;
use crate::study::estimator::Estimator;

/// How a calibration row was fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationMethod {
    /// Eq. 22 at each seed's best two phases.
    TwoPoint,
    /// Eq. 22 at two phases chosen on the main seeds, calibrated on
    /// independent seeds.
    TwoPointHeldout,
    /// All eligible phases, weights from the estimator's variance.
    Wls,
}

impl CalibrationMethod {
    /// The name in `summary.json` and tables.
    pub const fn name(self) -> &'static str {
        match self {
            Self::TwoPoint => "two_point",
            Self::TwoPointHeldout => "two_point_heldout",
            Self::Wls => "wls",
        }
    }
}

/// The runs the calibration rows of one (case, update, estimator) are
/// computed from.
#[derive(Debug, Clone, Copy)]
pub struct CalibrationRuns<'a> {
    /// Case id.
    pub case: &'a str,
    /// Threshold update model.
    pub update: UpdateModel,
    /// Which estimate the calibration uses.
    pub estimator: Estimator,
    /// The main seeds' runs.
    pub main: &'a [RunOutput],
    /// The held-out seeds' runs.
    pub held: &'a [RunOutput],
}

/// One calibration result (mean and RMS over seeds).
#[derive(Debug, Clone, Serialize)]
pub struct CalibrationRow {
    /// Case id.
    pub case: String,
    /// Threshold sensing used.
    pub thresholds: bool,
    /// Threshold update model.
    pub update: UpdateModel,
    /// Which estimate.
    pub estimator: Estimator,
    /// How it was fitted.
    pub method: CalibrationMethod,
    /// True gain [V/(rad/s)].
    pub gain_true: f64,
    /// Mean estimated gain over seeds.
    pub gain_est: f64,
    /// RMS over seeds of the relative gain error [ppm].
    pub gain_error_ppm: f64,
    /// True bias [V].
    pub bias_true_v: f64,
    /// Mean estimated bias [V].
    pub bias_est_v: f64,
    /// RMS over seeds of the bias error [V].
    pub bias_error_v: f64,
    /// Eq. 23 at the same phases (two-point), or the formal relative standard
    /// deviation of K from the weights (WLS) [ppm].
    pub implied_scale_ppm: f64,
    /// Seeds calibrated.
    pub seeds: usize,
    /// The per-fit values (`seeds.json`, not in `summary.json`).
    #[serde(skip)]
    pub per_seed: Vec<crate::study::seeds::Series>,
}

fn stats(r: &RunOutput, estimator: Estimator) -> &[PhaseStat] {
    if estimator.is_filter() {
        &r.filter_phases
    } else {
        &r.smoother_phases
    }
}

/// `(ω̂, V, var(ω̂ of one node))` at a phase.
fn point(r: &RunOutput, estimator: Estimator, key: PhaseKey) -> Option<(f64, f64, f64)> {
    let p = stats(r, estimator).iter().find(|p| p.key == key)?;
    let x = r.phase_extra.iter().find(|(k, _)| *k == key)?.1;
    let var = if estimator.is_filter() {
        x.rate_var_filter_sum
    } else {
        x.rate_var_smoother_sum
    };
    Some((p.mean_rate_rad_s + p.mean_error_rad_s, x.gyro_v_sum, var))
}

/// The row of one method from its per-seed fits `(K, V_b, implied)`, against
/// the true gain `k` and bias `b`.
fn summarise(
    runs: &CalibrationRuns<'_>,
    method: CalibrationMethod,
    fits: &[(f64, f64, f64)],
    (k, b): (f64, f64),
) -> CalibrationRow {
    let n = fits.len().max(1) as f64;
    let mean = |f: &dyn Fn(&(f64, f64, f64)) -> f64| fits.iter().map(f).sum::<f64>() / n;
    CalibrationRow {
        case: runs.case.to_owned(),
        thresholds: runs.update != UpdateModel::None,
        update: runs.update,
        estimator: runs.estimator,
        method,
        gain_true: k,
        gain_est: mean(&|f| f.0),
        gain_error_ppm: mean(&|f| ((f.0 - k) / k * 1e6).powi(2)).sqrt(),
        bias_true_v: b,
        bias_est_v: mean(&|f| f.1),
        bias_error_v: mean(&|f| (f.1 - b).powi(2)).sqrt(),
        implied_scale_ppm: mean(&|f| f.2),
        seeds: fits.len(),
        per_seed: crate::study::seeds::fit_series(fits, (k, b)),
    }
}

/// All calibration rows of one (case, update, estimator).
pub fn calibrate(s: &Scene, runs: &CalibrationRuns<'_>, sel: &Selection) -> Vec<CalibrationRow> {
    let CalibrationRuns {
        estimator,
        main,
        held,
        ..
    } = *runs;
    let (k, b) = (s.gyro.scale_v_per_rad_s, s.gyro.bias_v);
    let averaged = f64::from(s.metrics.averaged_cycles);
    let two = |r: &RunOutput, k1: PhaseKey, k2: PhaseKey, implied: f64| {
        let (p1, p2) = (point(r, estimator, k1)?, point(r, estimator, k2)?);
        let g = two_point(p1.1, p2.1, p1.0, p2.0)?;
        Some((g.gain_v_per_rad_s, g.bias_v, implied))
    };
    let per_seed: Vec<_> = main
        .iter()
        .filter_map(|r| {
            let bt = best_two(stats(r, estimator), sel)?;
            two(r, bt.best.key, bt.second.key, bt.implied_scale * 1e6)
        })
        .collect();
    let main_stats: Vec<Vec<PhaseStat>> =
        main.iter().map(|r| stats(r, estimator).to_vec()).collect();
    let heldout: Vec<_> = select_phases(&main_stats, sel)
        .map(|(k1, k2)| {
            held.iter()
                .filter_map(|r| {
                    let bt = twin_estimation::metrics::evaluate(stats(r, estimator), k1, k2)?;
                    two(r, k1, k2, bt.implied_scale * 1e6)
                })
                .collect()
        })
        .unwrap_or_default();
    let wls: Vec<_> = main
        .iter()
        .filter_map(|r| {
            let st = stats(r, estimator);
            let full = st.iter().map(|p| p.cycles).max()?;
            let peak = st
                .iter()
                .map(|p| p.mean_rate_rad_s.abs())
                .fold(0.0, f64::max);
            let pts: Vec<(f64, f64, f64)> = st
                .iter()
                .filter(|p| {
                    p.cycles == full && p.mean_rate_rad_s.abs() >= sel.min_speed_fraction * peak
                })
                .filter_map(|p| point(r, estimator, p.key))
                // Residual variance of the cycle-averaged V: K² var(ω̂)/L.
                .map(|(w, v, var)| (w, v, averaged / (k * k * var.max(f64::MIN_POSITIVE))))
                .collect();
            let fit = weighted_line_fit(&pts)?;
            let rel = fit.gain_variance.sqrt() / fit.gyro.gain_v_per_rad_s.abs() * 1e6;
            Some((fit.gyro.gain_v_per_rad_s, fit.gyro.bias_v, rel))
        })
        .collect();
    vec![
        summarise(runs, CalibrationMethod::TwoPoint, &per_seed, (k, b)),
        summarise(runs, CalibrationMethod::TwoPointHeldout, &heldout, (k, b)),
        summarise(runs, CalibrationMethod::Wls, &wls, (k, b)),
    ]
}
