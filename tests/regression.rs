//! Headless regression tests on per-axis estimation accuracy, and cross-checks
//! between independently written parts of the twin.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::path::Path;

use twin::experiment::{RunOptions, Summary, run_scene};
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

fn row<'a>(s: &'a Summary, case: &str, update: &str, estimator: &str) -> &'a twin::experiment::Row {
    s.rows
        .iter()
        .find(|r| {
            r.case == case
                && serde_json::to_value(r.update).unwrap() == update
                && r.estimator == estimator
        })
        .unwrap_or_else(|| panic!("row {case}/{update}/{estimator} missing"))
}

/// A reduced Table I (6 seeds instead of 15, full 100 cycles so ILC
/// converges): threshold sensing must lower the selection-free (held-out)
/// smoothed velocity error in every case, by at least 2× where the analog gain
/// is perturbed. Measured with 15 seeds: 3–6×; the 2× bound leaves room for
/// the seed-to-seed spread of a 6-seed mean (about ±30 %).
#[test]
fn thresholds_lower_velocity_error_in_every_case() {
    let s = reduced_table1(6);
    for case in ["1", "2", "3", "5"] {
        let without = row(&s, case, "none", "smoother");
        for update in ["perfect", "timing_aware"] {
            let with = row(&s, case, update, "smoother");
            assert!(
                with.heldout_best_ppm < without.heldout_best_ppm,
                "case {case} {update}: held-out best {} ppm with thresholds is not below {} ppm without",
                with.heldout_best_ppm,
                without.heldout_best_ppm
            );
            assert!(
                with.best_ppm < without.best_ppm,
                "case {case} {update}: best {} ppm with thresholds is not below {} ppm without",
                with.best_ppm,
                without.best_ppm
            );
            if case != "1" {
                assert!(
                    2.0 * with.heldout_best_ppm < without.heldout_best_ppm,
                    "case {case} {update}: held-out best {} ppm is not 2x below {} ppm (perturbed gain)",
                    with.heldout_best_ppm,
                    without.heldout_best_ppm
                );
            }
        }
    }
    // The selection bias of "best": a minimum over ~24 noisy phase averages
    // is on the whole below the same phases' error on independent seeds
    // (measured: about 2x). Row by row this can flip with 6 seeds, so the
    // check is on the sum over all rows.
    let best: f64 = s.rows.iter().map(|r| r.best_ppm).sum();
    let held: f64 = s.rows.iter().map(|r| r.heldout_best_ppm).sum();
    assert!(
        best < held,
        "sum of best {best} ppm is not below the sum of held-out {held} ppm"
    );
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
