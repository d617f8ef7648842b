//! The threshold-interval gyro calibration in the app (`scenes/twin/calibrate.toml`,
//! `method = "intervals"` / `"recursive"` rows; docs/calibration.md): against
//! the gyro's TRUE gain, over Monte Carlo seeds.
//! * switching the input disturbances and the hysteresis on leaves `K`
//!   unchanged within its standard error (the interval identity holds for any
//!   motion: no plant model is involved);
//! * the method's own stated σ matches the spread over seeds inside χ² bounds;
//! * the recursive filter agrees with the batch fit;
//! * bad `[calibration]` keys are errors naming the key.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::Path;

use twin::model::derived::Derived;
use twin::scene::load_with_overrides;
use twin::study::calibrate::{CalibrationMethod, CalibrationRow, CalibrationSource};
use twin::study::experiment::run_scene_with;
use twin::study::runner::RunOptions;
use twin::study::summary::Summary;

const SCENE: &str = "scenes/twin/calibrate.toml";

fn run(extra: &[&str]) -> Summary {
    let mut o: Vec<String> = [
        "thresholds.sensor=\"ideal\"",
        "thresholds.updates=[\"perfect\"]",
    ]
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

fn row<'a>(
    s: &'a Summary,
    case: &str,
    method: CalibrationMethod,
    source: CalibrationSource,
) -> &'a CalibrationRow {
    s.calibration
        .iter()
        .find(|c| {
            c.case == case
                && c.method == method
                && c.source == source
                && c.requested_record_s.is_none()
        })
        .expect("interval row")
}

#[test]
fn disturbances_and_hysteresis_leave_k_unchanged_within_sigma() {
    let quiet = run(&[
        "seeds=10",
        "disturbance.random_fraction=0.0",
        "disturbance.periodic_fraction=0.0",
        "plant.hysteresis_fraction=0.0",
    ]);
    let loud = run(&["seeds=10"]);
    // Case 3 (PD): the analog noise fed back dithers the crossings' sub-tick
    // phase even without disturbances; case 2 open loop without them repeats
    // one trajectory, whose fixed quantisation pattern is a bias of its own.
    for method in [CalibrationMethod::Intervals, CalibrationMethod::Recursive] {
        let (a, b) = (
            row(&quiet, "3", method, CalibrationSource::Estimate),
            row(&loud, "3", method, CalibrationSource::Estimate),
        );
        assert_eq!(a.seeds, 20);
        let se = ((a.gain_error_ppm.powi(2) + b.gain_error_ppm.powi(2)) / a.seeds as f64).sqrt();
        let shift = b.gain_mean_error_ppm - a.gain_mean_error_ppm;
        eprintln!(
            "{}: mean {:.1} -> {:.1} ppm (shift {shift:.1}, se {se:.1})",
            method.name(),
            a.gain_mean_error_ppm,
            b.gain_mean_error_ppm
        );
        assert!(
            shift.abs() < 3.0 * se,
            "{}: shift {shift} ppm vs se {se}",
            method.name()
        );
        // And the level is the one the stated σ gives, not the plant-model
        // rows' thousands of ppm.
        assert!(b.gain_error_ppm < 3.0 * b.gain_stated_std_ppm.unwrap());
    }
}

#[test]
fn stated_sigma_matches_the_monte_carlo_spread() {
    let s = run(&["seeds=20"]);
    for case in ["2", "3"] {
        for method in [CalibrationMethod::Intervals, CalibrationMethod::Recursive] {
            // The detected crossings' rows only: on the true crossings the
            // stated σ holds the gyro's noise alone, while the quadrature of
            // the partial windows at each interval's ends across the held
            // input's kinks adds an error of its own (measured: RMS 31 ppm
            // against a stated 18.7 ppm in case 3).
            let source = CalibrationSource::Estimate;
            let r = row(&s, case, method, source);
            let n = r.seeds as f64;
            assert_eq!(r.seeds, 40);
            // RMS²/σ² ~ χ²_n/n (the mean error included: no floor
            // expected); inside the two-sided 99.9 % band for n = 40, [0.42, 1.90]
            // (Wilson–Hilferty).
            let q = (r.gain_error_ppm / r.gain_stated_std_ppm.unwrap()).powi(2);
            eprintln!(
                "case {case} {} {}: RMS {:.1} ppm, stated {:.1} ppm, mean {:.1}, ratio² {q:.3} (n {n})",
                method.name(),
                source.name(),
                r.gain_error_ppm,
                r.gain_stated_std_ppm.unwrap(),
                r.gain_mean_error_ppm
            );
            assert!(q > 0.43 && q < 1.84, "ratio² {q}");
        }
        let (a, b) = (
            row(
                &s,
                case,
                CalibrationMethod::Intervals,
                CalibrationSource::Estimate,
            ),
            row(
                &s,
                case,
                CalibrationMethod::Recursive,
                CalibrationSource::Estimate,
            ),
        );
        // The recursive filter with a constant bias is the batch fit's
        // recursive form: their mean errors agree far inside the spread.
        assert!((a.gain_mean_error_ppm - b.gain_mean_error_ppm).abs() < 0.3 * a.gain_error_ppm);
    }
}

#[test]
fn record_prefixes_shrink_the_error_and_bad_keys_name_themselves() {
    let s = run(&["seeds=8", "calibration.record_s=[0.02,0.08]"]);
    let at = |r: f64| {
        s.calibration
            .iter()
            .find(|c| {
                c.case == "3"
                    && c.method == CalibrationMethod::Intervals
                    && c.source == CalibrationSource::Estimate
                    && c.requested_record_s == Some(r)
            })
            .expect("prefix row")
    };
    let (short, long) = (at(0.02), at(0.08));
    assert!(short.record_s < 0.021 && long.record_s > 0.07 && long.record_s < 0.081);
    // σ ∝ 1/√T: four times the record, half the stated σ (within 25 %).
    let ratio = short.gain_stated_std_ppm.unwrap() / long.gain_stated_std_ppm.unwrap();
    assert!(ratio > 1.5 && ratio < 2.5, "stated σ ratio {ratio}");
    for (key, value) in [
        ("calibration.record_s", "[0.5]"),
        ("calibration.record_s", "[0.05,0.02]"),
        ("calibration.bias_walk_v_per_sqrt_s", "-1.0"),
        ("calibration.node_interpolation", "\"spline\""),
        ("gyro.output", "\"sampled\""),
    ] {
        let o = vec![format!("{key}={value}")];
        let e = load_with_overrides(Path::new(SCENE), &o).expect_err("bad key accepted");
        let msg = format!("{e:#}");
        let leaf = key.rsplit('.').next().unwrap();
        assert!(msg.contains(leaf), "{key}: {msg}");
    }
}

#[test]
fn a_detuned_threshold_clock_removes_the_phase_locked_quantisation_bias() {
    // The quiet open-loop stage repeats one trajectory every cycle: each
    // crossing keeps its sub-tick phase, so its quantisation error is the same
    // every cycle and does not average. A threshold clock 137 ppm fast makes
    // the drive period 999.863 of its ticks: the phases dither.
    let quiet = [
        "seeds=6",
        "metrics.cycles=300",
        "disturbance.random_fraction=0.0",
        "disturbance.periodic_fraction=0.0",
        "plant.hysteresis_fraction=0.0",
    ];
    let locked = run(&quiet);
    let mut o = quiet.to_vec();
    o.push("calibration.threshold_clock_ppm=137.0");
    let detuned = run(&o);
    let (a, b) = (
        row(
            &locked,
            "2",
            CalibrationMethod::Intervals,
            CalibrationSource::Estimate,
        ),
        row(
            &detuned,
            "2",
            CalibrationMethod::Intervals,
            CalibrationSource::Estimate,
        ),
    );
    eprintln!(
        "locked {:.1} ppm (mean {:.1}), detuned {:.1} ppm (mean {:.1}), stated {:.1}",
        a.gain_error_ppm,
        a.gain_mean_error_ppm,
        b.gain_error_ppm,
        b.gain_mean_error_ppm,
        b.gain_stated_std_ppm.unwrap()
    );
    // Locked: a bias well above the stated σ; detuned: below it.
    assert!(a.gain_mean_error_ppm.abs() > 2.0 * a.gain_stated_std_ppm.unwrap());
    assert!(b.gain_error_ppm < b.gain_stated_std_ppm.unwrap());
    assert!(b.gain_error_ppm < 0.2 * a.gain_error_ppm);
    // The capacitive readout has its own clock: the key is refused there.
    let e = load_with_overrides(
        Path::new(SCENE),
        &["calibration.threshold_clock_ppm=137.0".to_owned()],
    )
    .expect_err("capacitive with a threshold clock accepted");
    assert!(format!("{e:#}").contains("threshold_clock_ppm"), "{e:#}");
}
