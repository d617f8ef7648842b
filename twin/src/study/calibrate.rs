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

use crate::model::gyro::{IntervalEstimate, IntervalRecord};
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
    /// Generalised least squares over every consecutive threshold interval
    /// of the run (`∫(V − b) dt = K Δθ`, no plant model:
    /// `twin_estimation::interval::calibrate_intervals`).
    Intervals,
    /// The recursive form: a Kalman filter on `[θ, 1/K, b/K]` with the gyro
    /// as input (`twin_estimation::interval::recursive`).
    Recursive,
}

/// What a calibration row takes as the stage's side.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum CalibrationSource {
    /// The estimator's rates (two-point, WLS) or the detected crossing times
    /// (intervals): what a real calibration has.
    #[default]
    Estimate,
    /// The true rates at the same phases (two-point, WLS) or the true
    /// crossing times (intervals): only the gyro side's error is left.
    TrueRates,
}

impl CalibrationSource {
    /// The name in `summary.json` and tables.
    pub const fn name(self) -> &'static str {
        match self {
            Self::Estimate => "estimate",
            Self::TrueRates => "true_rates",
        }
    }
}

impl CalibrationMethod {
    /// The name in `summary.json` and tables.
    pub const fn name(self) -> &'static str {
        match self {
            Self::TwoPoint => "two_point",
            Self::TwoPointHeldout => "two_point_heldout",
            Self::Wls => "wls",
            Self::Intervals => "intervals",
            Self::Recursive => "recursive",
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
    /// The stage's side: estimates or truth.
    pub source: CalibrationSource,
    /// Seconds of motion used: the run (two-point, WLS: the filter runs
    /// over it all), or first to last crossing (intervals), mean over seeds.
    pub record_s: f64,
    /// Interval rows on a `calibration.record_s` prefix: its requested
    /// length [s]; `None` for the whole run.
    pub requested_record_s: Option<f64>,
    /// True gain [V/(rad/s)].
    pub gain_true: f64,
    /// Mean estimated gain over seeds.
    pub gain_est: f64,
    /// RMS over seeds of the relative gain error [ppm].
    pub gain_error_ppm: f64,
    /// Mean over seeds of the relative gain error [ppm].
    pub gain_mean_error_ppm: f64,
    /// The method's own relative σ of K, mean over seeds [ppm] (WLS: from
    /// its weights; intervals: from their covariance); `None` for two-point.
    pub gain_stated_std_ppm: Option<f64>,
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

/// `(ω̂, V, var(ω̂ of one node))` at a phase; with
/// [`CalibrationSource::TrueRates`] the true mean rate replaces `ω̂`.
fn point(
    r: &RunOutput,
    estimator: Estimator,
    key: PhaseKey,
    source: CalibrationSource,
) -> Option<(f64, f64, f64)> {
    let p = stats(r, estimator).iter().find(|p| p.key == key)?;
    let x = r.phase_extra.iter().find(|(k, _)| *k == key)?.1;
    let var = if estimator.is_filter() {
        x.rate_var_filter_sum
    } else {
        x.rate_var_smoother_sum
    };
    let rate = match source {
        CalibrationSource::Estimate => p.mean_rate_rad_s + p.mean_error_rad_s,
        CalibrationSource::TrueRates => p.mean_rate_rad_s,
    };
    Some((rate, x.gyro_v_sum, var))
}

/// The row of one method from its per-seed fits `(K, V_b, implied)`, against
/// the true gain `k` and bias `b`.
fn summarise(
    runs: &CalibrationRuns<'_>,
    (method, source): (CalibrationMethod, CalibrationSource),
    fits: &[(f64, f64, f64)],
    (k, b): (f64, f64),
    record_s: f64,
) -> CalibrationRow {
    let n = fits.len().max(1) as f64;
    let mean = |f: &dyn Fn(&(f64, f64, f64)) -> f64| fits.iter().map(f).sum::<f64>() / n;
    let stated = matches!(
        method,
        CalibrationMethod::Wls | CalibrationMethod::Intervals | CalibrationMethod::Recursive
    );
    CalibrationRow {
        source,
        record_s,
        requested_record_s: None,
        gain_mean_error_ppm: mean(&|f| (f.0 - k) / k * 1e6),
        gain_stated_std_ppm: stated.then(|| mean(&|f| f.2)),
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

/// All calibration rows of one (case, update, estimator): two-point,
/// held-out two-point and WLS on the estimates and on the true rates, then
/// (under the smoother only, since they use no estimate) the interval
/// methods on the detected and on the true crossing times, over all `2S`
/// seeds (they select nothing, so the held-out seeds are as good as the
/// main ones).
pub fn calibrate(s: &Scene, runs: &CalibrationRuns<'_>, sel: &Selection) -> Vec<CalibrationRow> {
    let mut rows = Vec::new();
    for source in [CalibrationSource::Estimate, CalibrationSource::TrueRates] {
        rows.extend(phase_rows(s, runs, sel, source));
    }
    if runs.estimator == Estimator::Smoother {
        rows.extend(interval_rows(s, runs));
    }
    rows
}

/// The interval rows of one (case, update): the whole runs, then each
/// `calibration.record_s` prefix.
fn interval_rows(s: &Scene, runs: &CalibrationRuns<'_>) -> Vec<CalibrationRow> {
    let (k, b) = (s.gyro.scale_v_per_rad_s, s.gyro.bias_v);
    let every: Vec<&[IntervalRecord]> = runs
        .main
        .iter()
        .chain(runs.held)
        .map(|r| &r.interval[..])
        .filter(|r| !r.is_empty())
        .collect();
    let prefixes = every.iter().map(|r| r.len()).min().unwrap_or(0);
    let mut rows = Vec::new();
    for p in 0..prefixes {
        let all: Vec<&IntervalRecord> = every.iter().map(|r| &r[p]).collect();
        let record_s = all.iter().map(|r| r.record_s).sum::<f64>() / all.len() as f64;
        for (kind, pick) in interval_kinds() {
            let fits: Vec<_> = all.iter().filter_map(|r| pick(r)).map(fit_triple).collect();
            let mut row = summarise(runs, kind, &fits, (k, b), record_s);
            row.requested_record_s = all[0].requested_s;
            rows.push(row);
        }
    }
    rows
}

/// Which estimate of an [`IntervalRecord`].
pub type IntervalPick = fn(&IntervalRecord) -> Option<IntervalEstimate>;

/// The four interval rows: (method, source) and where each reads its
/// estimate.
pub fn interval_kinds() -> [((CalibrationMethod, CalibrationSource), IntervalPick); 4] {
    use CalibrationMethod::{Intervals, Recursive};
    use CalibrationSource::{Estimate, TrueRates};
    [
        ((Intervals, Estimate), |r| r.intervals),
        ((Recursive, Estimate), |r| r.recursive),
        ((Intervals, TrueRates), |r| r.intervals_true),
        ((Recursive, TrueRates), |r| r.recursive_true),
    ]
}

/// `(K, b, stated relative σ of K [ppm])` of an interval estimate.
pub fn fit_triple(e: IntervalEstimate) -> (f64, f64, f64) {
    (
        e.gain_v_per_rad_s,
        e.bias_v,
        e.gain_std_v_per_rad_s / e.gain_v_per_rad_s.abs() * 1e6,
    )
}

/// Two-point, held-out two-point and WLS rows of one source.
fn phase_rows(
    s: &Scene,
    runs: &CalibrationRuns<'_>,
    sel: &Selection,
    source: CalibrationSource,
) -> Vec<CalibrationRow> {
    let CalibrationRuns {
        estimator,
        main,
        held,
        ..
    } = *runs;
    let (k, b) = (s.gyro.scale_v_per_rad_s, s.gyro.bias_v);
    let averaged = f64::from(s.metrics.averaged_cycles);
    let run_s = f64::from(s.metrics.cycles)
        * f64::from(s.reference.samples_per_cycle)
        * s.timing.sample_period_s;
    let two = |r: &RunOutput, k1: PhaseKey, k2: PhaseKey, implied: f64| {
        let (p1, p2) = (
            point(r, estimator, k1, source)?,
            point(r, estimator, k2, source)?,
        );
        // A degenerate pair (equal rates) gives no calibration for this seed.
        let g = two_point(p1.1, p2.1, p1.0, p2.0).ok()?;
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
                .filter_map(|p| point(r, estimator, p.key, source))
                // Residual variance of the cycle-averaged V: K² var(ω̂)/L.
                .map(|(w, v, var)| (w, v, averaged / (k * k * var.max(f64::MIN_POSITIVE))))
                .collect();
            let fit = weighted_line_fit(&pts).ok()?;
            let rel = fit.gain_variance.sqrt() / fit.gyro.gain_v_per_rad_s.abs() * 1e6;
            Some((fit.gyro.gain_v_per_rad_s, fit.gyro.bias_v, rel))
        })
        .collect();
    vec![
        summarise(
            runs,
            (CalibrationMethod::TwoPoint, source),
            &per_seed,
            (k, b),
            run_s,
        ),
        summarise(
            runs,
            (CalibrationMethod::TwoPointHeldout, source),
            &heldout,
            (k, b),
            run_s,
        ),
        summarise(runs, (CalibrationMethod::Wls, source), &wls, (k, b), run_s),
    ]
}
