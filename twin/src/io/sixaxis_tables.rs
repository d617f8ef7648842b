//! Text tables of the six-axis study and its three-axis calibration.

use crate::scene::UpdateModel;
use crate::study::estimator::Estimator;
use crate::study::sixaxis::calibrate3::*;
use crate::study::sixaxis::metrics::SixAxisFilter;
use crate::study::sixaxis::summary::SixAxisSummary;

/// The study as a text table: per axis, the identified model and the
/// smoother's best / held-out velocity errors of both filter kinds for each
/// update model.
pub fn table(x: &SixAxisSummary) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let _ = writeln!(
        t,
        "six-axis estimation on the {:?} stage ({} seeds + {} held out); drive map singular values [rad/V]: {}; drivable: {}",
        x.plant,
        x.seeds,
        x.seeds,
        x.singular_values_rad_per_v
            .iter()
            .map(|v| format!("{v:.3e}"))
            .collect::<Vec<_>>()
            .join(" "),
        x.drivable.join(", ")
    );
    let _ = writeln!(
        t,
        "{:<4} {:<6} {:>10} {:>9} {:>9} {:>10} {:>10} | {:<13} {:>10} {:>10} {:>10} {:>10} | {:>9} {:>9}",
        "axis",
        "driven",
        "f_id Hz",
        "f_lin Hz",
        "zeta_id",
        "a [rad]",
        "p-p [rad]",
        "update",
        "axis best",
        "axis held",
        "12st best",
        "12st held",
        "axis rms",
        "12st rms"
    );
    for a in &x.axes {
        let mut first = true;
        let updates: Vec<UpdateModel> = {
            let mut u: Vec<UpdateModel> = a.results.iter().map(|r| r.update).collect();
            u.dedup();
            u
        };
        for u in updates {
            let find = |kind: SixAxisFilter| {
                a.results.iter().find(|r| {
                    r.update == u && r.filter == kind && r.estimator == Estimator::Smoother
                })
            };
            let get = |kind: SixAxisFilter, held: bool| {
                find(kind).map_or(
                    f64::NAN,
                    |r| if held { r.heldout_best_ppm } else { r.best_ppm },
                )
            };
            let rms = |kind: SixAxisFilter| find(kind).map_or(f64::NAN, |r| r.rms_error_rad_s);
            let head = if first {
                format!(
                    "{:<4} {:<6} {:>10.3} {:>9.3} {:>9.5} {:>10.3e} {:>10.3e}",
                    a.axis,
                    if a.driven { "yes" } else { "no" },
                    a.identified.natural_freq_hz,
                    a.linear_hz,
                    a.identified.damping_ratio,
                    a.amplitude_rad,
                    a.motion_pp_rad
                )
            } else {
                format!("{:<70}", "")
            };
            first = false;
            let _ = writeln!(
                t,
                "{head} | {:<13} {:>10.0} {:>10.0} {:>10.0} {:>10.0} | {:>9.2e} {:>9.2e}",
                u.name(),
                get(SixAxisFilter::PerAxis, false),
                get(SixAxisFilter::PerAxis, true),
                get(SixAxisFilter::Coupled, false),
                get(SixAxisFilter::Coupled, true),
                rms(SixAxisFilter::PerAxis),
                rms(SixAxisFilter::Coupled)
            );
        }
    }
    let _ = writeln!(
        t,
        "(smoother's cycle-averaged relative velocity error [ppm]: best phase, mean over seeds; held = phases chosen on the main seeds, measured on the held-out ones; axis = six per-axis 2-state filters, 12st = coupled 12-state filter; same runs; NaN: no phase faster than min_speed_fraction of a·ω; rms = RMS velocity error at the slow samples [rad/s])"
    );
    if let Some(c) = x.control {
        let _ = writeln!(
            t,
            "tracking RMS of theta - r per driven axis and update model in the loop (control = {c:?}):"
        );
        for a in &x.axes {
            for tr in a.tracking.iter().flatten() {
                let _ = writeln!(
                    t,
                    "  {:<3} {:<13} {:>9.3e} rad",
                    a.axis,
                    tr.update.name(),
                    tr.rms_rad
                );
            }
        }
    }
    t
}

/// The gyro calibration as a text table: per rate source, the mean error of
/// every identifiable `K` entry (ppm of scale) with its regression standard
/// error, and the bias errors.
pub fn table3(c: &Calibration3) -> String {
    use std::fmt::Write;
    let mut t = String::new();
    let axes = ["x", "y", "z"];
    let cols: Vec<usize> = (0..3).filter(|j| c.identifiable[0][*j]).collect();
    let missing: Vec<&str> = (0..3)
        .filter(|j| !c.identifiable[0][*j])
        .map(|j| ["rx", "ry", "rz"][j])
        .collect();
    let _ = writeln!(
        t,
        "gyro sensitivity matrix v = b + K w, regressed on the estimated {} rates at the gyro's own {} samples per seed ({} seeds, HAC lag {} samples); columns not identifiable (axis not driven): {}",
        c.regressors.join(", "),
        c.window_samples,
        c.seeds,
        c.hac_lag,
        if missing.is_empty() {
            "none".to_owned()
        } else {
            missing.join(", ")
        }
    );
    let _ = writeln!(
        t,
        "K_true [V/(rad/s)] rows x,y,z: {}; rate RMS [rad/s] x,y,z: {:.3e} {:.3e} {:.3e}; gyro noise {:.2e} V/sample",
        c.k_true
            .iter()
            .map(|r| format!("[{:.6} {:.6} {:.6}]", r[0], r[1], r[2]))
            .collect::<Vec<_>>()
            .join(" "),
        c.rate_rms_rad_s[0],
        c.rate_rms_rad_s[1],
        c.rate_rms_rad_s[2],
        c.noise_std_v[0]
    );
    let mut head = format!("{:<15} {:<13}", "rates", "update");
    for i in 0..3 {
        for &j in &cols {
            let _ = write!(head, " {:>17}", format!("K{}{} ppm", axes[i], axes[j]));
        }
    }
    for a in axes {
        let _ = write!(head, " {:>12}", format!("b{a} uV"));
    }
    let _ = writeln!(t, "{head}");
    for r in &c.rows {
        let mut line = format!(
            "{:<15} {:<13}",
            r.filter,
            r.update.map_or("-", UpdateModel::name)
        );
        for i in 0..3 {
            for &j in &cols {
                let _ = write!(
                    line,
                    " {:>17}",
                    format!(
                        "{:+.0}/{:.0}/{:.0}",
                        r.k_error_ppm[i][j], r.k_rms_error_ppm[i][j], r.k_std_ppm[i][j]
                    )
                );
            }
        }
        for i in 0..3 {
            let _ = write!(
                line,
                " {:>12}",
                format!(
                    "{:+.1}/{:.1}",
                    r.bias_error_v[i] * 1e6,
                    r.bias_rms_error_v[i] * 1e6
                )
            );
        }
        let _ = writeln!(t, "{line}");
    }
    let _ = writeln!(
        t,
        "(K: mean / RMS over seeds of K_est - K_true, and the regression's HAC standard error of one seed, in ppm of the output's scale; b: mean / RMS of b_est - b_true in uV; truth = the true rates; analog = smoothers without threshold updates; rz leak (true rz motion into the fit): K {} ppm, b {} uV)",
        c.leak_k_ppm
            .iter()
            .flat_map(|r| cols.iter().map(move |&j| format!("{:+.2}", r[j])))
            .collect::<Vec<_>>()
            .join(" "),
        c.leak_bias_v
            .iter()
            .map(|b| format!("{:+.3}", b * 1e6))
            .collect::<Vec<_>>()
            .join(" ")
    );
    t
}
