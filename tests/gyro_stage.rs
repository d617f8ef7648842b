//! Gyro calibration on the linearised stage (`scenes/twin/calibrate_stage.toml`):
//! with one stiffer leg the rx drive also rocks the platform about y, and a
//! gyro with cross-axis sensitivity `S_xy` lets that rate into its x output.
//! Paired runs on the same seeds (`S_xy` = 2 % vs 0) must differ in the
//! calibrated gain by `S_xy · ω_y/ω_x`: for the WLS fit at most `S_xy` times
//! the stage's ry/rx amplitude ratio (equality when in phase), exactly 0 on
//! the symmetric stage; bad gyro keys are errors naming the key.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use twin::model::derived::Derived;
use twin::scene::load_with_overrides;
use twin::study::calibrate::{CalibrationMethod, CalibrationSource};
use twin::study::estimator::Estimator;
use twin::study::experiment::run_scene_with;
use twin::study::runner::RunOptions;
use twin::study::summary::Summary;

const SCENE: &str = "scenes/twin/calibrate_stage.toml";
const NO_CROSS: &str = "gyro.cross_axis=[[0.0,0.0,0.0],[0.0,0.0,0.0],[0.0,0.0,0.0]]";
const SYMMETRIC: &str = "stage.leg_stiffness_scale=[1.0,1.0,1.0,1.0]";

fn run(extra: &[&str]) -> Summary {
    let mut o: Vec<String> = ["seeds=2", "metrics.cycles=40", "metrics.averaged_cycles=10"]
        .iter()
        .map(|s| (*s).to_owned())
        .collect();
    o.extend(extra.iter().map(|s| (*s).to_owned()));
    let s = load_with_overrides(Path::new(SCENE), &o).unwrap();
    let d = Derived::new(&s).unwrap();
    run_scene_with(
        &s,
        &d,
        &RunOptions {
            threads: 2,
            seeds: None,
            record_seed: None,
        },
    )
    .unwrap()
    .summary
}

/// `(case, update, method) -> gain_est / gain_true` of the smoother's
/// phase-based rows on the estimated rates (two-point, held-out, WLS).
fn gains(s: &Summary) -> Vec<(String, f64)> {
    s.calibration
        .iter()
        .filter(|c| {
            c.estimator == Estimator::Smoother
                && c.source == CalibrationSource::Estimate
                && !matches!(
                    c.method,
                    CalibrationMethod::Intervals | CalibrationMethod::Recursive
                )
        })
        .map(|c| {
            (
                format!("{} {:?} {}", c.case, c.update, c.method.name()),
                c.gain_est / c.gain_true,
            )
        })
        .collect()
}

#[test]
fn cross_axis_sensitivity_biases_the_calibration_by_s_times_the_cross_rate() {
    let with = run(&[]);
    let without = run(&[NO_CROSS]);
    let amp = with
        .rows
        .iter()
        .find(|r| r.case == "1" && r.estimator == Estimator::Smoother)
        .and_then(|r| r.cross_axis_amplitude_rad)
        .expect("stage amplitudes");
    let ratio = amp[4] / amp[3];
    assert!(
        ratio > 0.02 && ratio < 0.05,
        "ry/rx of the 10 % stiffer leg: {ratio} (coupling sweep: 3.2 %)"
    );
    let bound = 0.02 * ratio;
    let (a, b) = (gains(&with), gains(&without));
    assert_eq!(a.len(), b.len());
    assert!(a.len() >= 12);
    // WLS fits V against the rate over phases spread around the cycle:
    // its slope picks up S_xy · (ry/rx) · cos φ, φ the ry–rx phase, so the
    // shift is at most the bound (measured: 0.95 of it, nearly in phase).
    // A two-point fit picks up S_xy · Δω_y/Δω_x between its two phases,
    // which with φ ≠ 0 is not bounded by the amplitude ratio (measured
    // 0.85–1.11 of it): only its sign and size are checked.
    for ((name, ga), (nb, gb)) in a.iter().zip(&b) {
        assert_eq!(name, nb);
        let shift = ga - gb;
        eprintln!("{name}: {:.0} ppm vs {:.0} ppm", shift * 1e6, bound * 1e6);
        let (lo, hi) = if name.ends_with("wls") {
            (0.8, 1.0)
        } else {
            (0.5, 1.5)
        };
        assert!(
            shift > lo * bound && shift < hi * bound,
            "{name}: paired gain shift {:.0} ppm vs S_xy·ry/rx = {:.0} ppm",
            shift * 1e6,
            bound * 1e6
        );
    }
    // The symmetric stage does not rock about y: S_xy changes nothing.
    let sym = gains(&run(&[SYMMETRIC]));
    let sym0 = gains(&run(&[SYMMETRIC, NO_CROSS]));
    for ((name, ga), (_, gb)) in sym.iter().zip(&sym0) {
        assert!((ga - gb).abs() < 1e-9, "{name}: {ga} vs {gb}");
    }
}

#[test]
fn bad_gyro_axis_keys_are_errors_naming_the_key() {
    for (o, key) in [
        (
            "gyro.cross_axis=[[0.1,0.0,0.0],[0.0,0.0,0.0],[0.0,0.0,0.0]]",
            "gyro.cross_axis",
        ),
        (
            "gyro.cross_axis=[[0.0,0.7,0.0],[0.0,0.0,0.0],[0.0,0.0,0.0]]",
            "gyro.cross_axis",
        ),
        (
            "gyro.misalignment_rad=[0.0,0.0,1.0]",
            "gyro.misalignment_rad",
        ),
    ] {
        let err = load_with_overrides(Path::new(SCENE), &[o.to_owned()])
            .expect_err("bad gyro key accepted")
            .to_string();
        assert!(
            err.contains(&format!("key `{key}`")) && err.contains(SCENE),
            "{o}: {err}"
        );
    }
}
