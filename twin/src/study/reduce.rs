//! The Table I reduction: a (case, update, estimator)'s runs over the main
//! and held-out seeds reduced to one row, its gain-augmented figures and its
//! per-phase profile.

use twin_estimation::metrics::{PhaseKey, PhaseStat, Selection};

use crate::scene::{Case, UpdateModel};
use crate::sim::run::{AnalogGainEstimate, RunOutput};
use crate::study::estimator::Estimator;
use crate::study::seeds::{SeedSet, Series, all};
use crate::study::stats::{SeedReduction, mean};
use crate::study::summary::{GainRow, PhaseError, Profile, Row};

/// A readable phase name.
pub fn phase_name(k: &PhaseKey) -> String {
    match k {
        PhaseKey::Sample { index } => format!("sample {index}"),
        PhaseKey::Event {
            sensor,
            direction,
            occurrence,
        } => format!(
            "threshold {sensor} {}{}",
            if *direction > 0 { "rising" } else { "falling" },
            if *occurrence > 0 {
                format!(" #{occurrence}")
            } else {
                String::new()
            }
        ),
    }
}

/// What one row reduces: the phase statistics of its estimator on the main
/// and held-out seeds, and the main seeds' runs.
#[derive(Debug, Clone, Copy)]
pub struct RowInput<'a> {
    /// The case.
    pub case: &'a Case,
    /// Threshold update model.
    pub update: UpdateModel,
    /// Which estimate.
    pub estimator: Estimator,
    /// Phase statistics of the main seeds.
    pub main: &'a [Vec<PhaseStat>],
    /// Phase statistics of the held-out seeds.
    pub held: &'a [Vec<PhaseStat>],
    /// The main seeds' runs.
    pub main_runs: &'a [RunOutput],
}

/// The gain and offset estimates of the augmented runs of one (case, update).
pub fn gain_row(runs: &[RunOutput]) -> Option<GainRow> {
    let g: Vec<_> = runs.iter().filter_map(|r| r.analog_gain).collect();
    let first = g.first()?;
    let err = |e: &AnalogGainEstimate| e.gain - e.true_gain;
    Some(GainRow {
        runs: g.len() as u32,
        true_gain: first.true_gain,
        mean_gain: mean(g.iter().map(|e| e.gain)),
        mean_gain_error_ppm: 1e6 * mean(g.iter().map(err)),
        rms_gain_error_ppm: 1e6 * mean(g.iter().map(|e| err(e).powi(2))).sqrt(),
        mean_gain_std_ppm: 1e6 * mean(g.iter().map(|e| e.gain_std)),
        gain_nees: mean(g.iter().map(|e| (err(e) / e.gain_std).powi(2))),
        gain_within_3sigma: g.iter().filter(|e| err(e).abs() < 3.0 * e.gain_std).count() as u32,
        rms_offset_rad: mean(g.iter().map(|e| e.offset_rad.powi(2))).sqrt(),
        mean_offset_std_rad: mean(g.iter().map(|e| e.offset_std_rad)),
        offset_nees: mean(g.iter().map(|e| (e.offset_rad / e.offset_std_rad).powi(2))),
        per_seed: vec![
            Series::new(
                "gain_error_ppm",
                SeedSet::Fits,
                all(g.iter().map(|e| 1e6 * err(e))),
            ),
            Series::new(
                "offset_rad",
                SeedSet::Fits,
                all(g.iter().map(|e| e.offset_rad)),
            ),
        ],
    })
}

/// The mean relative error at each first-occurrence threshold event phase
/// of the main seeds, in phase order.
fn threshold_phases(main: &[Vec<PhaseStat>]) -> Vec<PhaseError> {
    let mut threshold_keys: Vec<PhaseKey> = main
        .first()
        .map(|st| {
            st.iter()
                .map(|p| p.key)
                .filter(|k| matches!(k, PhaseKey::Event { occurrence: 0, .. }))
                .collect()
        })
        .unwrap_or_default();
    threshold_keys.sort();
    threshold_keys
        .iter()
        .map(|k| {
            let at: Vec<&PhaseStat> = main
                .iter()
                .filter_map(|st| st.iter().find(|p| p.key == *k))
                .collect();
            PhaseError {
                phase: phase_name(k),
                rate_rad_s: mean(at.iter().map(|p| p.mean_rate_rad_s)),
                error_ppm: mean(at.iter().map(|p| p.relative_error() * 1e6)),
            }
        })
        .collect()
}

/// Stage plants: the mean over the runs of the peak-to-peak motion per axis.
fn mean_cross_axis(main_runs: &[RunOutput]) -> Option<[f64; 6]> {
    main_runs
        .iter()
        .map(|r| r.cross_axis_amplitude_rad)
        .collect::<Option<Vec<_>>>()
        .filter(|v| !v.is_empty())
        .map(|v| {
            let mut m = [0.0; 6];
            for a in &v {
                for (mj, aj) in m.iter_mut().zip(a) {
                    *mj += aj / v.len() as f64;
                }
            }
            m
        })
}

/// One row of Table I (its `analog_gain` left empty).
pub fn reduce(input: &RowInput<'_>, sel: &Selection) -> Row {
    let RowInput {
        case,
        update,
        estimator,
        main,
        held,
        main_runs,
    } = *input;
    let SeedReduction {
        per_seed: per,
        chosen,
        heldout,
    } = SeedReduction::new(main, held, sel);
    let best: Vec<f64> = per.iter().map(|b| b.best.relative_error() * 1e6).collect();
    let best_mean = mean(best.iter().copied());
    let best_std = (mean(best.iter().map(|b| (b - best_mean).powi(2))) * best.len() as f64
        / (best.len().max(2) - 1) as f64)
        .sqrt();
    Row {
        case: case.id.clone(),
        label: case.label.clone(),
        thresholds: update != UpdateModel::None,
        estimator,
        update,
        best_ppm: best_mean,
        second_ppm: mean(per.iter().map(|b| b.second.relative_error() * 1e6)),
        implied_scale_ppm: mean(per.iter().map(|b| b.implied_scale * 1e6)),
        quadrature_ppm: mean(
            per.iter()
                .map(|b| b.best.relative_error().hypot(b.second.relative_error()) * 1e6),
        ),
        heldout_best_ppm: mean(heldout.iter().map(|b| b.best.relative_error() * 1e6)),
        heldout_second_ppm: mean(heldout.iter().map(|b| b.second.relative_error() * 1e6)),
        heldout_implied_scale_ppm: mean(heldout.iter().map(|b| b.implied_scale * 1e6)),
        best_std_ppm: best_std,
        seeds_without_selection: (main.len() - per.len()) as u32,
        selected_phases: chosen
            .map(|(a, b)| vec![phase_name(&a), phase_name(&b)])
            .unwrap_or_default(),
        threshold_phase_ppm: threshold_phases(main),
        tracking_rms_rad: mean(main_runs.iter().map(|r| r.tracking_rms_rad)),
        capacitive_events_per_run: mean(main_runs.iter().map(|r| r.capacitive_events as f64)),
        capacitive_rejected_per_run: mean(main_runs.iter().map(|r| r.capacitive_rejected as f64)),
        cross_axis_amplitude_rad: mean_cross_axis(main_runs),
        analog_gain: None,
        per_seed: row_series(main, held, main_runs, sel),
    }
}

/// The per-seed values of a row's metrics (`seeds.json`).
fn row_series(
    main: &[Vec<PhaseStat>],
    held: &[Vec<PhaseStat>],
    main_runs: &[RunOutput],
    sel: &Selection,
) -> Vec<Series> {
    crate::study::seeds::row_series(
        main,
        held,
        sel,
        &phase_name,
        None,
        main_runs.iter().map(|r| r.tracking_rms_rad),
    )
}

/// The per-phase mean profile of a row's main seeds (angles from the first
/// seed's run).
pub fn profile(input: &RowInput<'_>) -> Profile {
    let main = input.main;
    let first = &input.main_runs[0];
    let phases = main
        .first()
        .map(|st| {
            st.iter()
                .map(|p| {
                    let at: Vec<&PhaseStat> = main
                        .iter()
                        .filter_map(|s| s.iter().find(|q| q.key == p.key))
                        .collect();
                    let angle = first
                        .phase_extra
                        .iter()
                        .find(|(k, _)| *k == p.key)
                        .map_or(f64::NAN, |(_, x)| x.angle_sum);
                    (
                        p.key,
                        angle,
                        mean(at.iter().map(|q| q.mean_rate_rad_s)),
                        mean(at.iter().map(|q| q.mean_error_rad_s)),
                        mean(at.iter().map(|q| q.relative_error())),
                    )
                })
                .collect()
        })
        .unwrap_or_default();
    Profile {
        case: input.case.id.clone(),
        update: input.update,
        estimator: input.estimator,
        phases,
    }
}
