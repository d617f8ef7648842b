//! Headless regression tests on per-axis estimation accuracy, and cross-checks
//! between independently written parts of the twin.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::path::Path;

use twin::study::calibrate::CalibrationMethod;
use twin::study::estimator::Estimator;
use twin::study::experiment::run_scene;
use twin::study::runner::RunOptions;
use twin::study::summary::{Row, Summary};
use twin_estimation::ContinuousModel;
use twin_estimation::discretise::discretise;
use twin_mechanics::ModalAxis;

const TABLE1: &str = include_str!("../scenes/paper/table1.toml");

fn reduced_table1(seeds: u32) -> Summary {
    let scene = twin::scene::parse(Path::new("scenes/paper/table1.toml"), TABLE1).unwrap();
    run_scene(
        &scene,
        &RunOptions {
            threads: 2,
            seeds: Some(seeds),
            record_seed: None,
        },
    )
    .unwrap()
    .summary
}

fn row<'a>(s: &'a Summary, case: &str, update: &str, estimator: Estimator) -> &'a Row {
    s.rows
        .iter()
        .find(|r| {
            r.case == case
                && serde_json::to_value(r.update).unwrap() == update
                && r.estimator == estimator
        })
        .unwrap_or_else(|| panic!("row {case}/{update}/{estimator:?} missing"))
}

/// The per-seed values of `metric` of a row (`seeds.json`).
fn per_seed(r: &Row, metric: &str) -> Vec<Option<f64>> {
    r.per_seed
        .iter()
        .find(|s| s.metric == metric)
        .map(|s| s.values.clone())
        .unwrap_or_else(|| panic!("{metric} missing"))
}

/// Per-seed log ratios `ln(without_i / with_i)` over the seeds both have.
fn log_ratios(without: &[Option<f64>], with: &[Option<f64>]) -> Vec<f64> {
    without
        .iter()
        .zip(with)
        .filter_map(|(a, b)| Some(a.as_ref()?.ln() - b.as_ref()?.ln()))
        .collect()
}

/// Table I at 100 seeds (issue 13: the former 6-seed orderings held or failed
/// by the draw): threshold sensing must lower the smoothed velocity error in
/// every case, tested per seed. The runs with and without thresholds share
/// each seed's plant, disturbance and analog noise, so the test is the
/// paired one-sided t test of `ln(without/with)` over the seeds, each at
/// p < 1e-3 / 16 (Bonferroni over the 4 cases × 2 updates × 2 metrics).
/// The per-seed log ratios spread by 1.3–2.0 (seed-to-seed sd), so 100
/// seeds are needed: measured on the 60 seeds of tests/baselines/table1.json,
/// geometric-mean ratios 2.3–4.5 (held-out) and 4.2–9.7 (best), t 4.5–11
/// (t ≈ 5.8–14 expected at 100 seeds; the critical t at df 99 is ≈ 4.0).
/// Table I at 100 seeds, run once for the tests that read it.
fn table1_100() -> &'static Summary {
    static S: std::sync::OnceLock<Summary> = std::sync::OnceLock::new();
    S.get_or_init(|| reduced_table1(100))
}

#[test]
fn thresholds_lower_velocity_error_in_every_case() {
    use twin_estimation::hypothesis::paired_t;
    let s = table1_100();
    let alpha = 1e-3 / 16.0;
    for case in ["1", "2", "3", "5"] {
        let without = row(s, case, "none", Estimator::Smoother);
        for update in ["perfect", "timing_aware"] {
            let with = row(s, case, update, Estimator::Smoother);
            for metric in ["heldout_best_ppm", "best_ppm"] {
                let d = log_ratios(&per_seed(without, metric), &per_seed(with, metric));
                assert!(
                    d.len() >= 95,
                    "case {case} {update} {metric}: {} seeds",
                    d.len()
                );
                let t = paired_t(&d, 0.0).unwrap();
                assert!(
                    t.p < alpha,
                    "case {case} {update} {metric}: thresholds do not lower the error \
                     significantly: geometric-mean ratio {:.2}, t = {:.2}, p = {:.2e} (n = {})",
                    t.shift.exp(),
                    t.t,
                    t.p,
                    t.n
                );
            }
        }
    }
    // The per-seed values are the ones the row's means are made of.
    for r in &s.rows {
        let best: Vec<f64> = per_seed(r, "best_ppm").into_iter().flatten().collect();
        let mean = best.iter().sum::<f64>() / best.len() as f64;
        assert!((mean / r.best_ppm - 1.0).abs() < 1e-12, "{}", r.case);
    }
}

/// The hysteresis filter (`filter.estimate_hysteresis`, states `[θ, θ̇, b,
/// z]`) against the paper's 2-state filter on the same 100 seeds, timing-aware
/// update, per seed (paired one-sided t of the log ratio, p < 1e-3 / 12,
/// Bonferroni over the 4 cases × 3 comparisons):
/// - its smoother lowers the best error in every case;
/// - its filter rows with thresholds are better than its own without (the
///   analog sensor alone), in best and held-out.
///
/// Not tested: the held-out smoother gain over the 2-state smoother (on these
/// seeds case 1's is a geometric-mean ratio of 1.51 at t = 2.46, with a
/// per-seed log spread ≈ 1.7: about 270 seeds for t = 4; scenes/paper/README.md
/// gives it at 200 seeds).
#[test]
fn the_hysteresis_state_lowers_the_error_in_every_case() {
    use twin_estimation::hypothesis::paired_t;
    let s = table1_100();
    let alpha = 1e-3 / 12.0;
    let test = |a: &Row, b: &Row, metric: &str, what: &str| {
        let d = log_ratios(&per_seed(a, metric), &per_seed(b, metric));
        assert!(d.len() >= 95, "{what}: {} seeds", d.len());
        let t = paired_t(&d, 0.0).unwrap();
        eprintln!("{what} {metric}: ratio {:.2}, t {:.2}", t.shift.exp(), t.t);
        assert!(
            t.p < alpha,
            "{what} {metric}: geometric-mean ratio {:.2}, t = {:.2}, p = {:.2e} (n = {})",
            t.shift.exp(),
            t.t,
            t.p,
            t.n
        );
    };
    for case in ["1", "2", "3", "5"] {
        let two = row(s, case, "timing_aware", Estimator::Smoother);
        let hyst = row(s, case, "timing_aware", Estimator::HystSmoother);
        test(
            two,
            hyst,
            "best_ppm",
            &format!("case {case} smoother → hyst_smoother"),
        );
        let none = row(s, case, "none", Estimator::HystFilter);
        let with = row(s, case, "timing_aware", Estimator::HystFilter);
        for metric in ["best_ppm", "heldout_best_ppm"] {
            test(
                none,
                with,
                metric,
                &format!("case {case} hyst_filter none → timing_aware"),
            );
        }
    }
}

/// The filter's Van Loan discretisation (matrix exponential of a block
/// matrix) equals the plant's closed-form underdamped transition, written
/// independently in twin-mechanics, to 1e-12 relative.
#[test]
fn exact_discretisation_matches_closed_form_damped_oscillator() {
    let axis = ModalAxis {
        natural_freq_hz: 1200.0,
        damping_ratio: 0.05,
        gain_rad_per_v: 1.3788e-3,
    };
    let psd = 3.0e-6;
    let model = ContinuousModel::second_order(1200.0, 0.05, 1.3788e-3, psd).unwrap();
    let w = axis.natural_freq_rad_s();
    for tau in [1e-6, 1e-5, 50e-6, 3.3e-4, 2e-3] {
        let d = discretise(&model, tau).unwrap();
        let (phi, gamma) = axis.transition(tau);
        let q = axis.process_noise_cov(tau, psd);
        // Scale rows/columns by the natural frequency so angle and rate entries compare alike.
        let sc = [1.0, 1.0 / w];
        for i in 0..2 {
            for j in 0..2 {
                let e = (d.a[(i, j)] - phi[i][j]).abs() * sc[i] / sc[j];
                assert!(
                    e < 1e-12,
                    "A[{i}{j}] at tau={tau}: {} vs {} (closed form)",
                    d.a[(i, j)],
                    phi[i][j]
                );
                let qs = (q[0][0] * q[1][1]).sqrt().max(1e-300);
                let eq = (d.q[(i, j)] - q[i][j]).abs() / qs;
                assert!(
                    eq < 1e-9,
                    "Q[{i}{j}] at tau={tau}: {} vs {} (quadrature)",
                    d.q[(i, j)],
                    q[i][j]
                );
            }
            let eb = (d.b[(i, 0)] - gamma[i]).abs() * sc[i] / axis.gain_rad_per_v;
            assert!(
                eb < 1e-12,
                "B[{i}] at tau={tau}: {} vs {}",
                d.b[(i, 0)],
                gamma[i]
            );
        }
    }
}

/// The truth simulation's per-tick noise accumulated over N ticks has the
/// covariance the filter assumes over one slow sample:
/// `Σ_k Φ^k Q_d(T_t) Φ^k' = Q_d(N T_t)` (plant: quadrature of the closed form;
/// filter: Van Loan).
#[test]
fn per_tick_truth_noise_composes_to_filter_q() {
    let axis = ModalAxis {
        natural_freq_hz: 1200.0,
        damping_ratio: 0.05,
        gain_rad_per_v: 1.3788e-3,
    };
    let psd = 2.0e-6;
    let (n, tick) = (50usize, 1e-6);
    let (phi, _) = axis.transition(tick);
    let q1 = axis.process_noise_cov(tick, psd);
    let mut acc = [[0.0; 2]; 2];
    for _ in 0..n {
        // acc ← Φ acc Φ' + Q1
        let mut t = [[0.0; 2]; 2];
        for i in 0..2 {
            for j in 0..2 {
                for k in 0..2 {
                    for l in 0..2 {
                        t[i][j] += phi[i][k] * acc[k][l] * phi[j][l];
                    }
                }
                t[i][j] += q1[i][j];
            }
        }
        acc = t;
    }
    let model = ContinuousModel::second_order(1200.0, 0.05, 1.3788e-3, psd).unwrap();
    let d = discretise(&model, n as f64 * tick).unwrap();
    let qs = (d.q[(0, 0)] * d.q[(1, 1)]).sqrt();
    for i in 0..2 {
        for j in 0..2 {
            assert!(
                (d.q[(i, j)] - acc[i][j]).abs() < 1e-9 * qs,
                "Q[{i}{j}]: filter {} vs composed truth {}",
                d.q[(i, j)],
                acc[i][j]
            );
        }
    }
}

/// The calibration scene made noiseless (no analog/gyro noise, no
/// disturbance, no hysteresis, an ideal wide-band gyro sampled on the stage's
/// ticks, exact analog gain): calibrating the gyro from the stage's estimated
/// rates must recover its true gain to 1 ppm and bias to 1 ppm of 1.35 V —
/// the gyro's true parameters are independent of the estimator. With the
/// paper's perfect threshold update the same run is off by tens of ppm or
/// more: the update asserts the crossing at the recorded tick with R = 0,
/// ignoring the up-to-one-tick quantisation, which on exact data is the only
/// error left. The timing-aware update does not have that bias.
#[test]
fn noiseless_calibration_recovers_gyro_to_1_ppm() {
    let src = include_str!("../scenes/twin/calibrate.toml");
    let (head, _) = src.split_once("[[case]]").unwrap();
    let mut text = head.to_owned();
    for (a, b) in [
        ("seeds = 15", "seeds = 1"),
        ("sensor = \"capacitive\"", "sensor = \"ideal\""),
        ("noise_fraction = 0.17 ", "noise_fraction = 1e-6 "),
        ("input_noise_fraction = 0.02", "input_noise_fraction = 1e-6"),
        ("random_fraction = 0.01 ", "random_fraction = 0.0 "),
        ("periodic_fraction = 0.05 ", "periodic_fraction = 0.0 "),
        ("hysteresis_fraction = 0.01 ", "hysteresis_fraction = 0.0 "),
        (
            "noise_density_v_per_sqrt_hz = 2.2e-5",
            "noise_density_v_per_sqrt_hz = 0.0",
        ),
        ("output = \"integrating\"", "output = \"point\""),
        ("sample_rate_hz = 40000.0 ", "sample_rate_hz = 1.0e6 "),
        ("cycles = 100 ", "cycles = 30 "),
        ("averaged_cycles = 20 ", "averaged_cycles = 10 "),
    ] {
        assert!(text.contains(a), "calibrate.toml no longer has `{a}`");
        text = text.replace(a, b);
    }
    text.push_str("[[case]]\nid = \"ideal\"\nlabel = \"noiseless\"\ncontrol = \"none\"\n");
    let scene = twin::scene::parse(Path::new("noiseless.toml"), &text).unwrap();
    let s = run_scene(
        &scene,
        &RunOptions {
            threads: 2,
            seeds: None,
            record_seed: None,
        },
    )
    .unwrap()
    .summary;
    let get = |update: &str, estimator: Estimator, method: CalibrationMethod| {
        s.calibration
            .iter()
            .find(|c| {
                serde_json::to_value(c.update).unwrap() == update
                    && c.estimator == estimator
                    && c.method == method
            })
            .unwrap()
    };
    for update in ["none", "timing_aware"] {
        for method in [CalibrationMethod::TwoPoint, CalibrationMethod::Wls] {
            let c = get(update, Estimator::Smoother, method);
            assert!(
                c.gain_error_ppm < 1.0,
                "{update} {}: gain error {} ppm on a noiseless stage",
                method.name(),
                c.gain_error_ppm
            );
            assert!(
                c.bias_error_v < 1.35e-6,
                "{update} {}: bias error {} V on a noiseless stage",
                method.name(),
                c.bias_error_v
            );
        }
    }
    let perfect = get("perfect", Estimator::Smoother, CalibrationMethod::TwoPoint);
    assert!(
        perfect.gain_error_ppm > 10.0,
        "the perfect update's tick bias should show on exact data (got {} ppm)",
        perfect.gain_error_ppm
    );
}

/// The calibration scene with capacitive electrodes (peak detection, late
/// events) on a reduced run: it completes, the detectors emit events in every
/// thresholded run (four crossings a cycle: two arrays, both directions), and
/// the smoothed held-out error with thresholds stays below the analog-only
/// one in both cases (measured with 15 seeds: 1742–2175 vs 4184–8601 ppm true
/// calibration error; 2.0–2.4x on held-out velocity error).
#[test]
fn capacitive_thresholds_run_end_to_end() {
    let src = include_str!("../scenes/twin/calibrate.toml").replace("seeds = 15", "seeds = 4");
    let scene = twin::scene::parse(Path::new("scenes/twin/calibrate.toml"), &src).unwrap();
    let s = run_scene(
        &scene,
        &RunOptions {
            threads: 2,
            seeds: None,
            record_seed: None,
        },
    )
    .unwrap()
    .summary;
    for case in ["2", "3"] {
        let without = row(&s, case, "none", Estimator::Smoother);
        assert_eq!(without.capacitive_events_per_run, 0.0);
        for update in ["perfect", "timing_aware"] {
            let with = row(&s, case, update, Estimator::Smoother);
            let cycles = 100.0;
            assert!(
                with.capacitive_events_per_run > 3.0 * cycles,
                "case {case} {update}: only {} events per run (4 crossings a cycle expected)",
                with.capacitive_events_per_run
            );
            assert!(
                with.heldout_best_ppm < without.heldout_best_ppm,
                "case {case} {update}: held-out {} ppm with capacitive thresholds vs {} without",
                with.heldout_best_ppm,
                without.heldout_best_ppm
            );
        }
    }
}
