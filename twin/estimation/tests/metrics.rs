//! Calibration (eqs. 21–23) against closed forms and a Monte-Carlo, and the
//! section IV-A metrics on synthetic per-phase statistics whose answers are
//! worked out by hand below.
#![allow(clippy::unwrap_used)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use twin_estimation::EstimationError;
use twin_estimation::calibration::{LinearGyro, implied_scale_error, least_squares_hac, two_point};
use twin_estimation::metrics::{
    PhaseAccumulator, PhaseClock, PhaseKey, PhaseStat, Selection, best_two, evaluate, select_phases,
};

// ---------------------------------------------------------------- calibration

/// `least_squares_hac` against the textbook Newey–West estimator written out
/// here with plain loops (Newey & West 1987, Bartlett weights
/// `1 − l/(L+1)`): a straight line through serially correlated residuals
/// (an AR(1) with coefficient 0.8), lag 4. The coefficients, standard errors
/// and RMS residual agree to 1e-10 relative; and the HAC standard error of
/// the slope is larger than the i.i.d. one here, as positively correlated
/// residuals require.
#[test]
fn least_squares_hac_equals_a_hand_written_newey_west() {
    let n = 400;
    let lag = 4;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let x: Vec<f64> = (0..n)
        .map(|t| (t as f64 * 0.37).sin() + 0.01 * t as f64)
        .collect();
    let mut ar = 0.0;
    let y: Vec<f64> = x
        .iter()
        .map(|xi| {
            let w: f64 = rng.sample(StandardNormal);
            ar = 0.8 * ar + 0.05 * w;
            0.3 + 2.0 * xi + ar
        })
        .collect();
    let one = vec![1.0; n];
    let fit = least_squares_hac(&[&one, &x], &y, lag).unwrap();
    // Normal equations of [1, x] and their 2x2 inverse.
    let (sx, sxx) = (x.iter().sum::<f64>(), x.iter().map(|v| v * v).sum::<f64>());
    let (sy, sxy) = (
        y.iter().sum::<f64>(),
        x.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>(),
    );
    let nn = n as f64;
    let det = nn * sxx - sx * sx;
    let inv = [[sxx / det, -sx / det], [-sx / det, nn / det]];
    let b0 = inv[0][0] * sy + inv[0][1] * sxy;
    let b1 = inv[1][0] * sy + inv[1][1] * sxy;
    let e: Vec<f64> = x.iter().zip(&y).map(|(a, b)| b - b0 - b1 * a).collect();
    let g: Vec<[f64; 2]> = x.iter().zip(&e).map(|(a, r)| [*r, a * r]).collect();
    let mut s = [[0.0; 2]; 2];
    for l in 0..=lag {
        let w = if l == 0 {
            1.0
        } else {
            1.0 - l as f64 / (lag as f64 + 1.0)
        };
        for t in l..n {
            for i in 0..2 {
                for j in 0..2 {
                    let term = g[t][i] * g[t - l][j];
                    // l > 0 adds the lag and its transpose.
                    let both = if l == 0 {
                        term
                    } else {
                        term + g[t - l][i] * g[t][j]
                    };
                    s[i][j] += w * both;
                }
            }
        }
    }
    let mut cov = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            for a in 0..2 {
                for b in 0..2 {
                    cov[i][j] += inv[i][a] * s[a][b] * inv[b][j];
                }
            }
        }
    }
    let rel = |a: f64, b: f64| ((a - b) / b).abs();
    assert!(rel(fit.coef[0], b0) < 1e-10, "{} vs {b0}", fit.coef[0]);
    assert!(rel(fit.coef[1], b1) < 1e-10, "{} vs {b1}", fit.coef[1]);
    for (k, (std, row)) in fit.std.iter().zip(&cov).enumerate() {
        assert!(
            rel(*std, row[k].sqrt()) < 1e-10,
            "std[{k}] {std} vs {}",
            row[k].sqrt()
        );
    }
    let rms = (e.iter().map(|r| r * r).sum::<f64>() / nn).sqrt();
    assert!(rel(fit.residual_rms, rms) < 1e-10);
    assert_eq!(fit.points, n);
    // No column, or a column whose length is not y's, is a typed error.
    for cols in [&[][..], &[&one[..], &x[..n - 1]][..], &[&x[..n - 1]][..]] {
        assert!(
            matches!(
                least_squares_hac(cols, &y, lag),
                Err(twin_estimation::EstimationError::InvalidParameter { .. })
            ),
            "{} columns",
            cols.len()
        );
    }
    // The lag-0 (White) slope error, for the direction of the correction.
    let iid = least_squares_hac(&[&one, &x], &y, 0).unwrap();
    assert!(
        fit.std[1] > 1.5 * iid.std[1],
        "{} vs {}",
        fit.std[1],
        iid.std[1]
    );
}

#[test]
fn two_point_recovers_gain_and_bias_from_exact_rates() {
    // Eq. 21 written out: V = 0.091 ω + 1.35 (ISZ-505).
    let (k, vb) = (0.091, 1.35);
    assert_eq!(LinearGyro::ISZ_505.gain_v_per_rad_s, k);
    assert_eq!(LinearGyro::ISZ_505.bias_v, vb);
    let mut rng = ChaCha8Rng::seed_from_u64(61);
    for _ in 0..1000 {
        let w1: f64 = rng.random_range(-200.0..200.0);
        let w2: f64 = rng.random_range(-200.0..200.0);
        if (w1 - w2).abs() < 1.0 {
            continue;
        }
        let (v1, v2) = (k * w1 + vb, k * w2 + vb);
        assert!((LinearGyro::ISZ_505.output_v(w1) - v1).abs() <= 1e-15 * v1.abs().max(1.0));
        let g = two_point(v1, v2, w1, w2).unwrap();
        // (v1 − v2) carries ~1e-16·|v| rounding over |v1 − v2| ≥ 0.091 V.
        assert!(
            (g.gain_v_per_rad_s / k - 1.0).abs() <= 1e-12,
            "exact rates {w1}, {w2}: K̂ must be 0.091 to 1e-12 relative (rounding): {}",
            g.gain_v_per_rad_s
        );
        // V̂_b = V₁ − K̂ ω₁: the gain's rounding times |ω₁| ≤ 200.
        assert!(
            (g.bias_v / vb - 1.0).abs() <= 1e-11,
            "exact rates {w1}, {w2}: V̂_b must be 1.35 V to 1e-11 relative (rounding × |ω|): {}",
            g.bias_v
        );
    }
    assert!(
        matches!(
            two_point(1.0, 2.0, 3.0, 3.0),
            Err(EstimationError::SingularDesign { .. })
        ),
        "coincident rates give no calibration"
    );
    assert!(
        matches!(
            two_point(1.0, 2.0, f64::NAN, 3.0),
            Err(EstimationError::NonFinite { .. })
        ),
        "a NaN rate gives no calibration"
    );
}

#[test]
fn implied_scale_error_matches_a_monte_carlo_of_two_point_calibration() {
    const TRIALS: usize = 20_000;
    let gyro = LinearGyro::ISZ_505;
    let mut rng = ChaCha8Rng::seed_from_u64(62);
    for (w1, w2, e1, e2) in [(80.0, -30.0, 0.01, 0.01), (120.0, 40.0, 0.005, 0.02)] {
        let (v1, v2) = (gyro.output_v(w1), gyro.output_v(w2));
        let mut sq = 0.0;
        for _ in 0..TRIALS {
            let n1: f64 = rng.sample(StandardNormal);
            let n2: f64 = rng.sample(StandardNormal);
            let g = two_point(v1, v2, w1 + e1 * n1, w2 + e2 * n2).unwrap();
            let rel = (g.gain_v_per_rad_s - gyro.gain_v_per_rad_s) / gyro.gain_v_per_rad_s;
            sq += rel * rel;
        }
        let rms = (sq / TRIALS as f64).sqrt();
        let predicted = implied_scale_error(e1, e2, w1, w2);
        // Sampling: the RMS of n Gaussian draws has relative sd 1/√(2n) ≈ 0.5 %;
        // the linearisation of eq. 23 is off by O(e/|Δω|) ≈ 1e-4.
        assert!(
            (rms / predicted - 1.0).abs() <= 0.03,
            "ω = {w1}, {w2}, e = {e1}, {e2}: Monte-Carlo RMS gain error {rms:e} must match \
             eq. 23 √(e₁²+e₂²)/|ω₁−ω₂| = {predicted:e} within 3 % (6 sampling sd)"
        );
    }
    // Eq. 23 closed form on a 3-4-5 triangle.
    assert!((implied_scale_error(3.0, -4.0, 2.0, 7.0) - 1.0).abs() <= 1e-15);
}

// -------------------------------------------------------------------- metrics

fn sample(index: u32) -> PhaseKey {
    PhaseKey::Sample { index }
}

fn stat(key: PhaseKey, rate: f64, rel: f64, cycles: u32) -> PhaseStat {
    PhaseStat {
        key,
        mean_error_rad_s: rel * rate,
        mean_rate_rad_s: rate,
        cycles,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * b.abs().max(1e-300)
}

#[test]
fn phase_accumulator_averages_per_phase() {
    let ev = PhaseKey::Event {
        sensor: 1,
        direction: -1,
        occurrence: 0,
    };
    let mut acc = PhaseAccumulator::default();
    // Added out of order: the result comes in phase order (samples, then events).
    acc.add(ev, 5.02, 5.0).unwrap();
    acc.add(sample(3), -2.97, -3.0).unwrap();
    acc.add(sample(0), 10.1, 10.0).unwrap();
    acc.add(sample(3), -3.03, -3.1).unwrap();
    acc.add(sample(0), 9.8, 10.0).unwrap();
    acc.add(sample(3), -2.9, -2.9).unwrap();
    let st = acc.finish();
    let keys: Vec<PhaseKey> = st.iter().map(|s| s.key).collect();
    assert_eq!(keys, vec![sample(0), sample(3), ev], "phase order");
    // By hand: sample 0: errors +0.1, −0.2 → −0.05; rates 10, 10.
    // sample 3: errors +0.03, +0.07, 0 → 0.1/3; rates −3, −3.1, −2.9 → −3.
    // event: error 0.02, rate 5.
    let expect = [(-0.05, 10.0, 2), (0.1 / 3.0, -3.0, 3), (0.02, 5.0, 1)];
    for (s, (e, r, n)) in st.iter().zip(expect) {
        assert!(
            (s.mean_error_rad_s - e).abs() <= 1e-14 && close(s.mean_rate_rad_s, r) && s.cycles == n,
            "{:?}: expected mean error {e}, mean rate {r}, {n} cycles (to rounding), got {s:?}",
            s.key
        );
    }
    assert!(
        close(st[1].relative_error(), (0.1 / 3.0) / 3.0),
        "relative error = |ē|/|ω̄|"
    );
}

#[test]
fn phase_clock_maps_ticks_to_cycles_and_samples() {
    let c = PhaseClock {
        ticks_per_sample: 10,
        samples_per_cycle: 18,
    };
    assert_eq!(c.ticks_per_cycle(), 180);
    assert_eq!((c.cycle(179), c.cycle(180), c.cycle(365)), (0, 1, 2));
    assert_eq!(
        c.sample_phase(190),
        sample(1),
        "tick 190 = sample 19 = phase 1 of cycle 1"
    );
    assert_eq!(c.sample_phase(170), sample(17));
}

/// Peak speed 120, so with the selection below phases under 24 rad/s are not
/// eligible and the two chosen ones must differ in rate by ≥ 12 rad/s.
const SEL: Selection = Selection {
    min_speed_fraction: 0.2,
    min_separation_fraction: 0.1,
};

fn ev0() -> PhaseKey {
    PhaseKey::Event {
        sensor: 0,
        direction: 1,
        occurrence: 0,
    }
}

fn run_a() -> Vec<PhaseStat> {
    vec![
        stat(sample(0), 100.0, 2e-6, 20), // best
        stat(sample(1), 102.0, 3e-6, 20), // 2nd smallest, but only 2 rad/s from the best
        stat(sample(2), -50.0, 4e-6, 20), // best at a distinct speed
        stat(sample(3), 1.0, 1e-7, 20),   // smallest, but slower than 0.2 · peak
        stat(sample(4), 120.0, 1e-5, 20), // the peak
        stat(ev0(), 60.0, 1e-7, 19),      // smallest eligible by speed, but missed a cycle
        PhaseStat {
            // A phase at rest: 0/0 relative error, never eligible.
            key: sample(5),
            mean_error_rad_s: 0.0,
            mean_rate_rad_s: 0.0,
            cycles: 20,
        },
    ]
}

#[test]
fn best_two_applies_speed_separation_and_completeness_rules() {
    let stats = run_a();
    let b = best_two(&stats, &SEL).unwrap();
    assert_eq!(
        b.best.key,
        sample(0),
        "best: smallest relative error among eligible phases"
    );
    assert_eq!(
        b.second.key,
        sample(2),
        "second: the next at a rate ≥ 12 rad/s away"
    );
    // Eq. 23 by hand: errors 2e-4 and −2e-4, rates 100 and −50.
    let expected = (2e-4f64.powi(2) + 2e-4f64.powi(2)).sqrt() / 150.0;
    assert!(
        close(b.implied_scale, expected),
        "implied scale {} vs {expected}",
        b.implied_scale
    );

    // Without a distinct-speed phase there is no pair.
    let two = vec![
        stat(sample(0), 100.0, 2e-6, 20),
        stat(sample(1), 102.0, 3e-6, 20),
    ];
    assert_eq!(
        best_two(&two, &SEL),
        None,
        "no phase at a distinct speed: no pair"
    );
    assert_eq!(best_two(&[], &SEL), None);

    // A looser speed rule admits sample 3 (rate 1 ≥ 0.005 · 120): it becomes
    // the best; the next by score, sample 0, is 99 rad/s away: the second.
    let loose = Selection {
        min_speed_fraction: 0.005,
        min_separation_fraction: 0.1,
    };
    let b = best_two(&stats, &loose).unwrap();
    assert_eq!((b.best.key, b.second.key), (sample(3), sample(0)));
    // With no speed or separation rule at all (both are valid scene values:
    // fractions in [0, 1)), the phase at rest (NaN score) is still skipped and
    // the second is still a distinct phase at a distinct speed, so eq. 23 is
    // finite: sample 3 (1e-7), then sample 0 (2e-6, rate 100 ≠ 1).
    let none = Selection {
        min_speed_fraction: 0.0,
        min_separation_fraction: 0.0,
    };
    let b = best_two(&stats, &none).unwrap();
    assert_eq!((b.best.key, b.second.key), (sample(3), sample(0)));
    assert!(
        b.implied_scale.is_finite(),
        "eq. 23 must be finite: {}",
        b.implied_scale
    );
    // Two phases at exactly the same speed are not a pair either.
    let same = vec![
        stat(sample(0), 100.0, 2e-6, 20),
        stat(sample(1), 100.0, 3e-6, 20),
    ];
    assert_eq!(
        best_two(&same, &none),
        None,
        "equal speeds give no eq. 23 pair"
    );
}

#[test]
fn select_phases_ranks_by_mean_over_runs_and_needs_every_run() {
    let a = run_a();
    // Run B: sample 0 missed a cycle (not eligible any more); sample 2 worse,
    // sample 4 better.
    let b = vec![
        stat(sample(0), 100.0, 1e-7, 19),
        stat(sample(1), 102.0, 3e-6, 20),
        stat(sample(2), -50.0, 8e-6, 20),
        stat(sample(3), 1.0, 1e-7, 20),
        stat(sample(4), 120.0, 1e-6, 20),
        stat(ev0(), 60.0, 1e-7, 20),
        stat(sample(5), 0.0, 0.0, 20),
    ];
    // Means over the runs, eligible ones: s1 3e-6 (102), s4 5.5e-6 (120),
    // s2 6e-6 (−50). Best s1; s4 is 18 ≥ 12 rad/s away: second.
    let (k1, k2) = select_phases(&[a.clone(), b.clone()], &SEL).unwrap();
    assert_eq!((k1, k2), (sample(1), sample(4)));

    // Evaluated on run A at those phases, by hand.
    let e = evaluate(&a, k1, k2).unwrap();
    let expected = ((3e-6f64 * 102.0).powi(2) + (1e-5f64 * 120.0).powi(2)).sqrt() / 18.0;
    assert!(
        close(e.implied_scale, expected),
        "implied scale {} vs {expected}",
        e.implied_scale
    );
    assert_eq!((e.best.key, e.second.key), (sample(1), sample(4)));
    assert_eq!(
        evaluate(&a, sample(1), sample(9)),
        None,
        "a phase the run lacks"
    );
    assert_eq!(select_phases(&[], &SEL), None);
}

/// Weighted least squares: an exact line is recovered to rounding; the
/// formal gain variance equals the textbook `Σw/Δ` computed here by hand; and
/// over many noisy fits the scatter of K matches that variance.
#[test]
fn weighted_line_fit_recovers_a_line_and_its_variance() {
    use rand_distr::Distribution;
    use twin_estimation::calibration::weighted_line_fit;
    let g = LinearGyro::ISZ_505;
    let rates = [-50.0, -31.0, -7.5, 12.0, 33.0, 48.0];
    let sig = [1e-3, 2e-3, 5e-4, 1e-3, 3e-3, 1e-3];
    let exact: Vec<(f64, f64, f64)> = rates
        .iter()
        .zip(&sig)
        .map(|(&w, &s)| (w, g.output_v(w), 1.0 / (s * s)))
        .collect();
    let fit = weighted_line_fit(&exact).unwrap();
    assert!(
        (fit.gyro.gain_v_per_rad_s - g.gain_v_per_rad_s).abs() < 1e-14,
        "exact line: K"
    );
    assert!(
        (fit.gyro.bias_v - g.bias_v).abs() < 1e-12,
        "exact line: V_b"
    );
    let (s, sx, sxx) = exact.iter().fold((0.0, 0.0, 0.0), |a, p| {
        (a.0 + p.2, a.1 + p.2 * p.0, a.2 + p.2 * p.0 * p.0)
    });
    let var = s / (s * sxx - sx * sx);
    assert!((fit.gain_variance - var).abs() <= 1e-12 * var);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let n = 4000;
    let mut sum2 = 0.0;
    for _ in 0..n {
        let noisy: Vec<(f64, f64, f64)> = exact
            .iter()
            .zip(&sig)
            .map(|(p, &sd)| {
                let e: f64 = StandardNormal.sample(&mut rng);
                (p.0, p.1 + sd * e, p.2)
            })
            .collect();
        let f = weighted_line_fit(&noisy).unwrap();
        sum2 += (f.gyro.gain_v_per_rad_s - g.gain_v_per_rad_s).powi(2);
    }
    let mc = sum2 / f64::from(n);
    // Sampling error of a variance estimate from 4000 draws: sqrt(2/4000) ≈ 2.2 %.
    assert!(
        (mc / var - 1.0).abs() < 0.1,
        "Monte-Carlo var(K) {mc:e} vs formal {var:e}"
    );
    assert!(matches!(
        weighted_line_fit(&exact[..1]),
        Err(EstimationError::SingularDesign { .. })
    ));
    assert!(
        matches!(
            weighted_line_fit(&[(1.0, 1.0, 1.0), (1.0, 2.0, 1.0)]),
            Err(EstimationError::SingularDesign { .. })
        ),
        "one distinct rate"
    );
    assert!(matches!(
        weighted_line_fit(&[(1.0, 1.0, 1.0), (2.0, 2.0, 0.0)]),
        Err(EstimationError::InvalidParameter { name: "weight", .. })
    ));
    // Exactly two distinct rates determine the line (kills `< 2` → `<= 2`).
    let two = weighted_line_fit(&[(1.0, 1.441, 2.0), (-2.0, 1.168, 0.5)]).unwrap();
    assert!((two.gyro.gain_v_per_rad_s - 0.091).abs() < 1e-14, "{two:?}");
    assert!((two.gyro.bias_v - 1.35).abs() < 1e-14, "{two:?}");
    assert_eq!(two.points, 2);
}
