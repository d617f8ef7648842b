//! The text tables `twin run` prints: Table I with the online gain
//! estimates, gyro calibrations and ILC searches, and the coupling sweep.

use std::fmt::Write as _;

use crate::study::estimator::Estimator;
use crate::study::runner::SceneResult;
use crate::study::summary::{CouplingRow, Summary};

/// The table in the shape of Table I, then the online gain estimates, gyro
/// calibrations and ILC searches when the scene has them.
pub fn table(r: &SceneResult) -> String {
    let summary = &r.summary;
    let mut t = String::new();
    rows_table(&mut t, summary);
    gains_table(&mut t, summary);
    calibration_table(&mut t, summary);
    footer(&mut t, summary);
    t
}

/// The rows of Table I.
fn rows_table(t: &mut String, summary: &Summary) {
    // The estimator column widens only for the augmented rows' longer names.
    let w = summary
        .rows
        .iter()
        .map(|row| row.estimator.name().len())
        .fold(8, usize::max);
    let _ = writeln!(
        t,
        "{:<4} {:<28} {:<13} {:<w$} | {:>9} {:>9} {:>9} | {:>9} {:>9}",
        "case", "label", "thresholds", "estim.", "best", "2nd", "implied", "ho-best", "ho-impl"
    );
    let _ = writeln!(
        t,
        "{:<pad$} | {:>29} | {:>19}",
        "",
        "(ppm, mean over seeds)",
        "(held-out seeds)",
        pad = 57 + w
    );
    for row in &summary.rows {
        let label: String = row.label.chars().take(28).collect();
        let _ = writeln!(
            t,
            "{:<4} {:<28} {:<13} {:<w$} | {:>9.0} {:>9.0} {:>9.0} | {:>9.0} {:>9.0}",
            row.case,
            label,
            row.update.name(),
            row.estimator.name(),
            row.best_ppm,
            row.second_ppm,
            row.implied_scale_ppm,
            row.heldout_best_ppm,
            row.heldout_implied_scale_ppm
        );
    }
}

/// The augmented filter's final gain and offset estimates.
fn gains_table(t: &mut String, summary: &Summary) {
    let gains: Vec<_> = summary
        .rows
        .iter()
        .filter(|row| row.estimator == Estimator::AugmentedFilter)
        .filter_map(|row| row.analog_gain.as_ref().map(|g| (row, g)))
        .collect();
    if !gains.is_empty() {
        let _ = writeln!(
            t,
            "\nanalog gain estimated online (augmented filter, final posterior, all {} runs per row)\n{:<4} {:<13} | {:>9} {:>10} {:>10} {:>10} {:>10} {:>6} {:>7} | {:>11} {:>11}",
            gains[0].1.runs,
            "case",
            "thresholds",
            "true γ",
            "mean γ̂",
            "bias ppm",
            "rms ppm",
            "σ_γ ppm",
            "NEES",
            "<3σ",
            "rms β rad",
            "σ_β rad"
        );
        for (row, g) in gains {
            let _ = writeln!(
                t,
                "{:<4} {:<13} | {:>9.4} {:>10.6} {:>10.0} {:>10.0} {:>10.0} {:>6.2} {:>3}/{:<3} | {:>11.3e} {:>11.3e}",
                row.case,
                row.update.name(),
                g.true_gain,
                g.mean_gain,
                g.mean_gain_error_ppm,
                g.rms_gain_error_ppm,
                g.mean_gain_std_ppm,
                g.gain_nees,
                g.gain_within_3sigma,
                g.runs,
                g.rms_offset_rad,
                g.mean_offset_std_rad
            );
        }
    }
}

/// The gyro calibrations.
fn calibration_table(t: &mut String, summary: &Summary) {
    if !summary.calibration.is_empty() {
        let w = summary
            .calibration
            .iter()
            .map(|c| c.estimator.name().len())
            .fold(8, usize::max);
        let _ = writeln!(
            t,
            "\ngyro calibration (true errors, RMS over seeds)\n{:<4} {:<13} {:<w$} {:<18} {:<10} | {:>12} {:>12} {:>12} {:>10} {:>10} {:>8}",
            "case",
            "thresholds",
            "estim.",
            "method",
            "source",
            "gain [ppm]",
            "bias [mV]",
            "eq.23/σ [ppm]",
            "mean [ppm]",
            "σ [ppm]",
            "record [s]"
        );
        for c in &summary.calibration {
            let _ = writeln!(
                t,
                "{:<4} {:<13} {:<w$} {:<18} {:<10} | {:>12.0} {:>12.3} {:>12.0} {:>10.0} {:>10} {:>8.3}",
                c.case,
                c.update.name(),
                c.estimator.name(),
                c.method.name(),
                c.source.name(),
                c.gain_error_ppm,
                1e3 * c.bias_error_v,
                c.implied_scale_ppm,
                c.gain_mean_error_ppm,
                c.gain_stated_std_ppm
                    .map_or_else(|| "-".to_owned(), |v| format!("{v:.0}")),
                c.record_s
            );
        }
    }
}

/// The ILC gains searched and the selection rules.
fn footer(t: &mut String, summary: &Summary) {
    for s in &summary.ilc_search {
        let _ = writeln!(
            t,
            "ILC gain (case {}): {} V/rad, chosen by steady-state tracking error",
            s.case, s.chosen_v_per_rad
        );
    }
    let _ = writeln!(
        t,
        "phases eligible above {:.0} % of the peak speed {:.2} rad/s; the two chosen differ by >= {:.0} % of it; drive {:.1} Hz",
        100.0 * summary.min_speed_fraction,
        summary.peak_rate_rad_s,
        100.0 * summary.min_separation_fraction,
        summary.drive_freq_hz
    );
}

/// The coupling sweep as a text table.
pub fn coupling_table(rows: &[CouplingRow]) -> String {
    let mut t = String::new();
    if rows.is_empty() {
        return t;
    }
    let _ = writeln!(
        t,
        "coupling sweep (case {}, update {}, filter; peak-to-peak over the averaged cycles [rad], translations / half the platform's x side):",
        rows[0].case,
        rows[0].update.name()
    );
    let _ = writeln!(
        t,
        "{:>24} {:>10} {:>10} {:>11} | {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} | {:>9}",
        rows[0].knob.name(),
        "best ppm",
        "held ppm",
        "f_n id Hz",
        "x",
        "y",
        "z",
        "rx",
        "ry",
        "rz",
        "max/rx"
    );
    for r in rows {
        let a = r.cross_axis_amplitude_rad;
        let _ = writeln!(
            t,
            "{:>24} {:>10.0} {:>10.0} {:>11.3} | {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} | {:>9.2e}",
            r.value,
            r.best_ppm,
            r.heldout_best_ppm,
            r.identified_hz,
            a[0],
            a[1],
            a[2],
            a[3],
            a[4],
            a[5],
            r.cross_axis_ratio
        );
    }
    t
}
