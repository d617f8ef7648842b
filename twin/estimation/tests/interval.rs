//! Interval calibration against a known trajectory. The truth here is closed
//! form: `θ(t) = a sin(ωt + φ) + c`, `V = K θ̇ + b`, crossing times from
//! `asin`, integrating-ADC samples from `θ` itself; nothing calls the code
//! under test to make its own reference.
#![allow(clippy::unwrap_used)]

use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use twin_estimation::EstimationError;
use twin_estimation::interval::recursive::{RecursiveConfig, calibrate_recursive};
use twin_estimation::interval::{
    Clock, Crossing, Direction, GyroRecord, IntervalConfig, Lag, SamplingModel, calibrate_intervals,
};

const K: f64 = 0.091;
const B: f64 = 1.35;
const DEG: f64 = PI / 180.0;
/// Levels 0.2° and 0.65° for motion between 0 and 1° (the paper's).
const LEVELS: [f64; 2] = [0.2 * DEG, 0.65 * DEG];
/// Motion frequency [Hz]: slow enough that a 28 kHz gyro resolves it.
const F_HZ: f64 = 50.0;
/// Gyro rate [Hz]: 20 kHz · √2, incommensurate with the motion.
const FS_HZ: f64 = 20_000.0 * std::f64::consts::SQRT_2;
/// Record [s]: ten whole cycles.
const RECORD_S: f64 = 0.2;

#[derive(Clone, Copy)]
struct Sine {
    amplitude_rad: f64,
    centre_rad: f64,
    omega: f64,
    phase: f64,
}

impl Default for Sine {
    fn default() -> Self {
        Self {
            amplitude_rad: 0.5 * DEG,
            centre_rad: 0.5 * DEG,
            omega: 2.0 * PI * F_HZ,
            // Starts below both levels, so the record holds whole cycles.
            phase: -0.5 * PI,
        }
    }
}

impl Sine {
    fn angle(&self, t: f64) -> f64 {
        self.amplitude_rad * (self.omega * t + self.phase).sin() + self.centre_rad
    }
    fn rate(&self, t: f64) -> f64 {
        self.amplitude_rad * self.omega * (self.omega * t + self.phase).cos()
    }
    /// Every time in `(0, end)` at which `θ = level`, in closed form.
    fn crossings(&self, level: f64, end_s: f64) -> Vec<(f64, Direction)> {
        let s = ((level - self.centre_rad) / self.amplitude_rad).asin();
        let mut out = Vec::new();
        for k in -1..=(end_s * self.omega / (2.0 * PI)).ceil() as i64 + 1 {
            let base = 2.0 * PI * k as f64 - self.phase;
            for (arg, dir) in [(s, Direction::Rising), (PI - s, Direction::Falling)] {
                let t = (base + arg) / self.omega;
                if t > 0.0 && t < end_s {
                    out.push((t, dir));
                }
            }
        }
        out
    }
}

/// Crossings of `LEVELS`, the sensor at level `i` firing at `level + offset[i]`
/// (labelled `level`), all shifted by `latency_s`.
fn crossings(sine: &Sine, offset_rad: [f64; 2], latency_s: f64, std_s: f64) -> Vec<Crossing> {
    let mut out: Vec<Crossing> = LEVELS
        .iter()
        .zip(offset_rad)
        .flat_map(|(&level, off)| {
            sine.crossings(level + off, RECORD_S)
                .into_iter()
                .map(move |(t, direction)| Crossing {
                    time_s: t + latency_s,
                    level_rad: level,
                    direction,
                    time_std_s: std_s,
                })
        })
        .collect();
    out.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    out
}

/// Gyro sample times: a little beyond the record on both sides.
fn sample_times() -> Vec<f64> {
    let n = ((RECORD_S + 2e-3) * FS_HZ) as usize;
    (0..n).map(|i| -1e-3 + i as f64 / FS_HZ).collect()
}

/// Samples of `V = K θ̇ + b` under `model`, plus `noise` per sample.
fn gyro(sine: &Sine, model: SamplingModel, noise: &[f64], noise_std_v: f64) -> GyroRecord {
    GyroRecord::new(
        sample_times(),
        gyro_values(sine, model, noise),
        model,
        noise_std_v,
    )
    .unwrap()
}

/// The values of [`gyro`]'s samples at [`sample_times`].
fn gyro_values(sine: &Sine, model: SamplingModel, noise: &[f64]) -> Vec<f64> {
    let t = sample_times();
    (0..t.len())
        .map(|i| {
            let clean = match model {
                SamplingModel::IntegratingAdc if i > 0 => {
                    K * (sine.angle(t[i]) - sine.angle(t[i - 1])) / (t[i] - t[i - 1]) + B
                }
                _ => K * sine.rate(t[i]) + B,
            };
            clean + noise.get(i).copied().unwrap_or(0.0)
        })
        .collect()
}

fn chi2(dof: f64, p: f64) -> f64 {
    ChiSquared::new(dof).unwrap().inverse_cdf(p)
}

#[test]
fn exact_gain_and_bias_on_a_noiseless_sine() {
    let sine = Sine::default();
    let c = crossings(&sine, [0.0; 2], 0.0, 1e-9);
    assert_eq!(c.len(), 40, "ten cycles, four crossings each");
    for model in [SamplingModel::PointCubic, SamplingModel::IntegratingAdc] {
        let fit = calibrate_intervals(
            &c,
            &gyro(&sine, model, &[], 0.0),
            &IntervalConfig::default(),
        )
        .unwrap();
        let (ek, eb) = (fit.gain_v_per_rad_s / K - 1.0, fit.bias_v / B - 1.0);
        // ωh = 0.011: the cubic's O((ωh)⁴) error per sample and the
        // partial-sample interpolation leave ≪ 1e-9.
        assert!(
            ek.abs() < 1e-9 && eb.abs() < 1e-9,
            "{model:?}: K error {ek:e}, b error {eb:e}"
        );
    }
    // Trapezoid: −h²V''/12 per unit time, a relative (ωh)²/12 = 1e-5 on each
    // interval's integral; it must be that small, not exact.
    let fit = calibrate_intervals(
        &c,
        &gyro(&sine, SamplingModel::PointLinear, &[], 0.0),
        &IntervalConfig::default(),
    )
    .unwrap();
    let ek = fit.gain_v_per_rad_s / K - 1.0;
    let bound = (sine.omega / FS_HZ).powi(2) / 12.0;
    assert!(
        ek.abs() < bound,
        "linear: K error {ek:e} vs (ωh)²/12 = {bound:e}"
    );
}

/// The steady-state output of a first-order lag `τ` driven by `K θ̇ + b`.
fn lagged_gyro(sine: &Sine, tau_s: f64) -> GyroRecord {
    let t = sample_times();
    let wt = sine.omega * tau_s;
    let v = t
        .iter()
        .map(|&ti| {
            B + K * sine.amplitude_rad * sine.omega / (1.0 + wt * wt).sqrt()
                * (sine.omega * ti + sine.phase - wt.atan()).cos()
        })
        .collect();
    GyroRecord::new(t, v, SamplingModel::PointCubic, 0.0).unwrap()
}

#[test]
fn a_known_lag_is_corrected_exactly_and_a_fitted_one_is_found() {
    let sine = Sine::default();
    let c = crossings(&sine, [0.0; 2], 0.0, 1e-9);
    // A 20 kHz first-order gyro.
    let tau_s = 1.0 / (2.0 * PI * 20e3);
    let g = lagged_gyro(&sine, tau_s);
    let ignored = calibrate_intervals(&c, &g, &IntervalConfig::default()).unwrap();
    let known = IntervalConfig {
        lag: Lag::Known(tau_s),
        ..Default::default()
    };
    let corrected = calibrate_intervals(&c, &g, &known).unwrap();
    let fitted_cfg = IntervalConfig {
        lag: Lag::Fitted,
        ..Default::default()
    };
    let fitted = calibrate_intervals(&c, &g, &fitted_cfg).unwrap();
    let e = |k: f64| k / K - 1.0;
    assert!(
        e(ignored.gain_v_per_rad_s).abs() > 1e-6,
        "ignoring the lag must bias K: {:e}",
        e(ignored.gain_v_per_rad_s)
    );
    assert!(
        e(corrected.gain_v_per_rad_s).abs() < 1e-9,
        "known τ: {:e}",
        e(corrected.gain_v_per_rad_s)
    );
    assert!(
        e(fitted.gain_v_per_rad_s).abs() < 1e-8,
        "fitted τ: K {:e}",
        e(fitted.gain_v_per_rad_s)
    );
    assert!(
        (fitted.lag_s / tau_s - 1.0).abs() < 1e-5,
        "fitted τ {} vs {tau_s}",
        fitted.lag_s
    );
}

#[test]
fn a_clock_error_is_applied_exactly_when_given_and_found_when_fitted() {
    let sine = Sine::default();
    let c = crossings(&sine, [0.0; 2], 0.0, 1e-9);
    // Gyro stamps on a clock 50 ppm fast: sample i is stamped i/fs but taken
    // at stage time (i/fs)/(1 + ε).
    let eps = 50e-6;
    let t = sample_times();
    let v = t
        .iter()
        .map(|&tg| K * sine.rate(tg / (1.0 + eps)) + B)
        .collect();
    let g = GyroRecord::new(t, v, SamplingModel::PointCubic, 0.0).unwrap();
    let e = |k: f64| k / K - 1.0;
    let naive = calibrate_intervals(&c, &g, &IntervalConfig::default()).unwrap();
    let given = calibrate_intervals(
        &c,
        &g,
        &IntervalConfig {
            clock: Clock::Given(50.0),
            ..Default::default()
        },
    )
    .unwrap();
    let fitted = calibrate_intervals(
        &c,
        &g,
        &IntervalConfig {
            clock: Clock::Fitted,
            ..Default::default()
        },
    )
    .unwrap();
    // Ignored, it is an error of order ε: a scale (1 + ε) on the integrals,
    // less the time offset ε t that grows along the record (about half of it
    // for this trajectory).
    let naive_err = e(naive.gain_v_per_rad_s);
    assert!(
        naive_err.abs() > 0.2 * eps && naive_err.abs() < 2.0 * eps,
        "naive K error {naive_err:e} vs ε = {eps:e}"
    );
    assert!(
        e(given.gain_v_per_rad_s).abs() < 1e-9,
        "given ε: {:e}",
        e(given.gain_v_per_rad_s)
    );
    assert!(
        (fitted.clock_error_ppm - 50.0).abs() < 1e-3,
        "fitted ε {} ppm",
        fitted.clock_error_ppm
    );
    assert!(
        e(fitted.gain_v_per_rad_s).abs() < 1e-9,
        "fitted ε: {:e}",
        e(fitted.gain_v_per_rad_s)
    );
}

/// σ_t: a 1 MHz clock's T/√12.
const SIGMA_T_S: f64 = 1e-6 / 3.464_101_615_137_754_6;
/// Gyro noise per sample [V]: makes gyro and timing errors comparable here.
const SIGMA_V: f64 = 0.5e-3;

/// One noisy realisation: crossing-time and gyro-sample noise from `seed`.
fn noisy(seed: u64, model: SamplingModel) -> (Vec<Crossing>, GyroRecord) {
    noisy_at(seed, model, 0.0)
}

/// [`noisy`] with every time stamp (both clocks) `t0_s` later.
fn noisy_at(seed: u64, model: SamplingModel, t0_s: f64) -> (Vec<Crossing>, GyroRecord) {
    let sine = Sine::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut c = crossings(&sine, [0.0; 2], 0.0, SIGMA_T_S);
    for x in &mut c {
        let n: f64 = rng.sample(StandardNormal);
        x.time_s += SIGMA_T_S * n + t0_s;
    }
    let noise: Vec<f64> = (0..sample_times().len())
        .map(|_| SIGMA_V * rng.sample::<f64, _>(StandardNormal))
        .collect();
    let t = sample_times().iter().map(|t| t + t0_s).collect();
    let g = GyroRecord::new(t, gyro_values(&sine, model, &noise), model, SIGMA_V).unwrap();
    (c, g)
}

#[test]
fn stated_gain_std_matches_the_monte_carlo_spread() {
    let seeds = 400u64;
    let (mut ks, mut stated) = (Vec::new(), Vec::new());
    for seed in 0..seeds {
        let (c, g) = noisy(seed, SamplingModel::IntegratingAdc);
        let fit = calibrate_intervals(&c, &g, &IntervalConfig::default()).unwrap();
        ks.push(fit.gain_v_per_rad_s);
        stated.push(fit.gain_std_v_per_rad_s);
    }
    let m = seeds as f64;
    let mean = ks.iter().sum::<f64>() / m;
    let var = ks.iter().map(|k| (k - mean).powi(2)).sum::<f64>() / (m - 1.0);
    let sigma = stated.iter().sum::<f64>() / m;
    let ratio = var.sqrt() / sigma;
    // (m−1) s²/σ² ~ χ²(m−1) if the stated σ is right; 99 % two-sided.
    let (lo, hi) = (
        chi2(m - 1.0, 0.005) / (m - 1.0),
        chi2(m - 1.0, 0.995) / (m - 1.0),
    );
    assert!(
        ratio * ratio > lo && ratio * ratio < hi,
        "MC std / stated σ_K = {ratio:.3} (σ_K = {:.1} ppm), allowed [{:.3}, {:.3}]",
        sigma / K * 1e6,
        lo.sqrt(),
        hi.sqrt()
    );
    // No bias: the mean within 3.3 standard errors (99.9 %).
    let z = (mean - K) / (sigma / m.sqrt());
    assert!(
        z.abs() < 3.3,
        "mean K error {:.2} ppm is {z:.2} standard errors",
        (mean / K - 1.0) * 1e6
    );
}

#[test]
fn a_common_latency_cancels_and_a_level_offset_biases_as_predicted() {
    let sine = Sine::default();
    let g = gyro(&sine, SamplingModel::IntegratingAdc, &[], SIGMA_V);
    let cfg = IntervalConfig::default();
    let base = calibrate_intervals(&crossings(&sine, [0.0; 2], 0.0, SIGMA_T_S), &g, &cfg).unwrap();
    // Two ticks of a 1 MHz clock on every crossing: rising and falling
    // crossings of a level see opposite angle errors ±ω δ, which the bias
    // absorbs, so K does not move (to first order in δ).
    let delta_s = 2e-6;
    let late =
        calibrate_intervals(&crossings(&sine, [0.0; 2], delta_s, SIGMA_T_S), &g, &cfg).unwrap();
    let shift = (late.gain_v_per_rad_s - base.gain_v_per_rad_s).abs();
    assert!(
        shift < 0.01 * base.gain_std_v_per_rad_s,
        "common latency moved K by {:.3} ppm, σ_K = {:.1} ppm",
        shift / K * 1e6,
        base.gain_std_v_per_rad_s / K * 1e6
    );
    // Without cancellation the same latency would be an angle error ω δ at
    // each level: compare with the span it would corrupt.
    let uncancelled = K * sine.rate(0.25 / F_HZ).abs() * delta_s / (LEVELS[1] - LEVELS[0]);
    assert!(shift < 1e-3 * uncancelled, "{shift:e} vs {uncancelled:e}");
    // A detector at 0.65° firing 1 µrad late in angle, both ways: the gyro
    // integrates a span 1 µrad longer than the labels say, so
    // K̂ = K (1 + δθ/(θ₂ − θ₁)) exactly.
    let offset_rad = 1e-6;
    let biased = calibrate_intervals(
        &crossings(&sine, [0.0, offset_rad], 0.0, SIGMA_T_S),
        &g,
        &cfg,
    )
    .unwrap();
    let predicted = offset_rad / (LEVELS[1] - LEVELS[0]);
    let got = biased.gain_v_per_rad_s / K - 1.0;
    assert!(
        (got - predicted).abs() < 1e-9,
        "level offset: K error {:.3} ppm, predicted {:.3} ppm",
        got * 1e6,
        predicted * 1e6
    );
}

#[test]
fn the_recursive_filter_agrees_with_the_batch_fit() {
    for seed in [1u64, 2, 3] {
        let (c, g) = noisy(seed, SamplingModel::IntegratingAdc);
        let batch = calibrate_intervals(&c, &g, &IntervalConfig::default()).unwrap();
        let kf = calibrate_recursive(&c, &g, &RecursiveConfig::default()).unwrap();
        let s = batch.gain_std_v_per_rad_s;
        let dk = kf.last.gain_v_per_rad_s - batch.gain_v_per_rad_s;
        let db = kf.last.bias_v - batch.bias_v;
        // Same model, same data: the filter is the batch fit done recursively,
        // up to its prior (10 % on K, 0.1 V on b) and linearised weights.
        assert!(dk.abs() < 0.05 * s, "seed {seed}: ΔK = {:.3} σ", dk / s);
        assert!(
            db.abs() < 0.05 * batch.bias_std_v,
            "seed {seed}: Δb = {:.3} σ",
            db / batch.bias_std_v
        );
        let ratio = kf.last.gain_std_v_per_rad_s / s;
        assert!(
            (ratio - 1.0).abs() < 0.05,
            "seed {seed}: σ_K filter/batch = {ratio:.4}"
        );
    }
}

/// With a datasheet prior that is off (K 8 % high, b 0.05 V low: about one
/// prior σ each), the recursive filter still lands on the batch fit: the data
/// outweigh the prior's 10 %. And a bias walk widens the stated bias σ by
/// no more than what the walk adds over the record.
#[test]
fn the_recursive_filter_outweighs_an_off_prior_and_a_walk_widens_it_as_stated() {
    for seed in [4u64, 5] {
        let (c, g) = noisy(seed, SamplingModel::IntegratingAdc);
        let batch = calibrate_intervals(&c, &g, &IntervalConfig::default()).unwrap();
        let off = RecursiveConfig {
            prior_gain_v_per_rad_s: 1.08 * K,
            prior_bias_v: B - 0.05,
            ..Default::default()
        };
        let kf = calibrate_recursive(&c, &g, &off).unwrap();
        let s = batch.gain_std_v_per_rad_s;
        let dk = kf.last.gain_v_per_rad_s - batch.gain_v_per_rad_s;
        assert!(dk.abs() < 0.1 * s, "seed {seed}: ΔK = {:.3} σ", dk / s);
        let db = kf.last.bias_v - batch.bias_v;
        assert!(
            db.abs() < 0.1 * batch.bias_std_v,
            "seed {seed}: Δb = {:.3} σ",
            db / batch.bias_std_v
        );
        // A walk of 1e-5 V/√s adds at most 1e-5 · √0.2 ≈ 4.5 µV in
        // quadrature over the 0.2 s record: the constant-bias fit estimates
        // a weighted mean of the walking bias, from which its end value
        // departs by at most that, and the filter does no worse.
        let walk = 1e-5;
        let kw = calibrate_recursive(
            &c,
            &g,
            &RecursiveConfig {
                bias_walk_v_per_sqrt_s: walk,
                ..Default::default()
            },
        )
        .unwrap();
        let (still, walking) = (batch.bias_std_v, kw.last.bias_std_v);
        let bound = (still * still + walk * walk * RECORD_S).sqrt();
        assert!(
            walking >= 0.99 * still && walking <= 1.01 * bound,
            "seed {seed}: σ_b {walking} with the walk, {still} without, at most {bound}"
        );
    }
}

/// Where the data carry almost nothing (the gyro stated a million times
/// noisier than it is), the recursive filter gives back its prior: `(K, b)`
/// and their σ as configured, through `(κ, β) = (1/K, b/K)` to first order and
/// back. With a bias walk `w` the stated σ_b grows to `√(σ_b0² + w² T)` over
/// the `T` between the first and the last crossing (the walk in `β` is
/// `w² κ² dt` per interval).
#[test]
fn the_recursive_prior_alone_gives_back_its_gain_and_bias() {
    let sine = Sine::default();
    let g = gyro(&sine, SamplingModel::IntegratingAdc, &[], SIGMA_V * 1e6);
    let c = crossings(&sine, [0.0; 2], 0.0, SIGMA_T_S);
    let span_s = c[c.len() - 1].time_s - c[0].time_s;
    for walk in [0.0, 0.2] {
        let cfg = RecursiveConfig {
            bias_walk_v_per_sqrt_s: walk,
            ..Default::default()
        };
        let kf = calibrate_recursive(&c, &g, &cfg).unwrap();
        let l = &kf.last;
        let rel = |a: f64, b: f64| (a / b - 1.0).abs();
        let sigma_b = (cfg.prior_bias_std_v.powi(2) + walk * walk * span_s).sqrt();
        assert!(
            rel(l.gain_std_v_per_rad_s, cfg.prior_gain_std_v_per_rad_s) < 1e-3
                && rel(l.bias_std_v, sigma_b) < 1e-3,
            "walk {walk}: σ_K {} (prior {}), σ_b {} (expected {sigma_b})",
            l.gain_std_v_per_rad_s,
            cfg.prior_gain_std_v_per_rad_s,
            l.bias_std_v
        );
        assert!(
            (l.gain_v_per_rad_s - cfg.prior_gain_v_per_rad_s).abs()
                < 1e-2 * cfg.prior_gain_std_v_per_rad_s
                && (l.bias_v - cfg.prior_bias_v).abs() < 1e-2 * cfg.prior_bias_std_v,
            "walk {walk}: K {} b {}: the prior's",
            l.gain_v_per_rad_s,
            l.bias_v
        );
    }
}

fn assert_err<T: std::fmt::Debug>(
    r: twin_estimation::Result<T>,
    want: fn(&EstimationError) -> bool,
    what: &str,
) {
    match r {
        Err(e) if want(&e) => {}
        other => panic!("{what}: got {other:?}"),
    }
}

#[test]
fn bad_inputs_give_typed_errors() {
    let sine = Sine::default();
    let g = gyro(&sine, SamplingModel::IntegratingAdc, &[], SIGMA_V);
    let c = crossings(&sine, [0.0; 2], 0.0, SIGMA_T_S);
    let cfg = IntervalConfig::default();
    let kcfg = RecursiveConfig::default();
    let run = |c: &[Crossing]| {
        (
            calibrate_intervals(c, &g, &cfg).map(|_| ()),
            calibrate_recursive(c, &g, &kcfg).map(|_| ()),
        )
    };
    let both = |c: &[Crossing], want: fn(&EstimationError) -> bool, what: &str| {
        let (a, b) = run(c);
        assert_err(a, want, what);
        assert_err(b, want, what);
    };
    both(
        &c[..3],
        |e| {
            matches!(
                e,
                EstimationError::TooFewIntervals {
                    intervals: 2,
                    needed: 3
                }
            )
        },
        "too few",
    );
    let one_level: Vec<Crossing> = c
        .iter()
        .copied()
        .filter(|x| x.level_rad == LEVELS[0])
        .collect();
    both(
        &one_level,
        |e| matches!(e, EstimationError::TooFewLevels { levels: 1 }),
        "one level",
    );
    let mut nan = c.clone();
    nan[5].time_s = f64::NAN;
    both(
        &nan,
        |e| matches!(e, EstimationError::NonFinite { .. }),
        "NaN time",
    );
    let mut swapped = c.clone();
    swapped.swap(4, 5);
    both(
        &swapped,
        |e| matches!(e, EstimationError::NotSorted { index: 5, .. }),
        "unsorted",
    );
    let mut dropped = c.clone();
    dropped.remove(6);
    both(
        &dropped,
        |e| matches!(e, EstimationError::InconsistentCrossing { .. }),
        "missing crossing",
    );
    let mut late = c.clone();
    let last = late.last().copied().unwrap();
    for (k, level) in LEVELS.iter().rev().enumerate() {
        late.push(Crossing {
            time_s: last.time_s + 1.0 + k as f64,
            level_rad: *level,
            direction: Direction::Rising,
            ..last
        });
    }
    both(
        &late,
        |e| matches!(e, EstimationError::NotCovered { .. }),
        "beyond the gyro",
    );
    // With the lag fitted three unknowns need four intervals.
    assert_err(
        calibrate_intervals(
            &c[..4],
            &g,
            &IntervalConfig {
                lag: Lag::Fitted,
                ..cfg
            },
        ),
        |e| {
            matches!(
                e,
                EstimationError::TooFewIntervals {
                    intervals: 3,
                    needed: 4
                }
            )
        },
        "lag fitted",
    );
    // No time error and no gyro noise: no weights.
    let exact: Vec<Crossing> = c
        .iter()
        .map(|x| Crossing {
            time_std_s: 0.0,
            ..*x
        })
        .collect();
    let silent = gyro(&sine, SamplingModel::IntegratingAdc, &[], 0.0);
    assert_err(
        calibrate_intervals(&exact, &silent, &cfg),
        |e| matches!(e, EstimationError::NotPositiveSemiDefinite { .. }),
        "no noise at all",
    );
    // Gyro records.
    let t = sample_times();
    let v = vec![B; t.len()];
    let mut t_bad = t.clone();
    t_bad.swap(10, 11);
    assert_err(
        GyroRecord::new(t_bad, v.clone(), SamplingModel::PointLinear, 0.0),
        |e| matches!(e, EstimationError::NotSorted { index: 11, .. }),
        "gyro unsorted",
    );
    assert_err(
        GyroRecord::new(
            t[..3].to_vec(),
            v[..3].to_vec(),
            SamplingModel::PointLinear,
            0.0,
        ),
        |e| matches!(e, EstimationError::InvalidParameter { .. }),
        "three samples",
    );
    let mut v_bad = v.clone();
    v_bad[3] = f64::INFINITY;
    assert_err(
        GyroRecord::new(t.clone(), v_bad, SamplingModel::PointLinear, 0.0),
        |e| matches!(e, EstimationError::NonFinite { .. }),
        "infinite value",
    );
    assert_err(
        GyroRecord::new(t, v[1..].to_vec(), SamplingModel::PointLinear, 0.0),
        |e| matches!(e, EstimationError::InvalidParameter { .. }),
        "lengths",
    );
}

/// Lag and clock error fitted together (a lagged 20 kHz gyro on a clock
/// 50 ppm fast): both are found, and K is exact, as when each is fitted alone.
#[test]
fn a_lag_and_a_clock_error_are_fitted_together() {
    let sine = Sine::default();
    let c = crossings(&sine, [0.0; 2], 0.0, 1e-9);
    let tau_s = 1.0 / (2.0 * PI * 20e3);
    let eps = 50e-6;
    let wt = sine.omega * tau_s;
    let t = sample_times();
    let v = t
        .iter()
        .map(|&tg| {
            let ts = tg / (1.0 + eps);
            B + K * sine.amplitude_rad * sine.omega / (1.0 + wt * wt).sqrt()
                * (sine.omega * ts + sine.phase - wt.atan()).cos()
        })
        .collect();
    let g = GyroRecord::new(t, v, SamplingModel::PointCubic, 0.0).unwrap();
    let fit = calibrate_intervals(
        &c,
        &g,
        &IntervalConfig {
            lag: Lag::Fitted,
            clock: Clock::Fitted,
        },
    )
    .unwrap();
    let ek = fit.gain_v_per_rad_s / K - 1.0;
    assert!(ek.abs() < 1e-7, "K error {ek:e}");
    assert!(
        (fit.lag_s / tau_s - 1.0).abs() < 1e-3,
        "fitted τ {} vs {tau_s}",
        fit.lag_s
    );
    assert!(
        (fit.clock_error_ppm - 50.0).abs() < 1e-2,
        "fitted ε {} ppm",
        fit.clock_error_ppm
    );
}

/// `GyroRecord::integral_v_s` against the closed form
/// `∫ₐᵇ (K θ̇ + b) dt = K (θ(b) − θ(a)) + b (b − a)`, on both sampling
/// models, over spans that start and end between samples.
#[test]
fn the_gyro_integral_is_the_closed_form() {
    let sine = Sine::default();
    for model in [SamplingModel::PointCubic, SamplingModel::IntegratingAdc] {
        // The record keeps the stated noise and its documented variance.
        let noisy = gyro(&sine, model, &[], SIGMA_V);
        assert_eq!(noisy.noise_std_v(), SIGMA_V);
        let h = noisy.mean_interval_s();
        assert!((h * FS_HZ - 1.0).abs() < 1e-12, "mean interval {h}");
        let var = noisy.noise_variance_v2_s2(0.01);
        assert!((var / (SIGMA_V * SIGMA_V * h * 0.01) - 1.0).abs() < 1e-12);
        let g = gyro(&sine, model, &[], 0.0);
        for (a, b) in [(1.3e-3, 4.71e-3), (2.05e-3, 2.2e-3), (0.7e-3, 9.1e-3)] {
            let exact = K * (sine.angle(b) - sine.angle(a)) + B * (b - a);
            let got = g.integral_v_s(a, b).unwrap();
            assert!(
                (got - exact).abs() < 1e-9 * exact.abs(),
                "{model:?} [{a}, {b}]: {got:e} vs {exact:e}"
            );
        }
    }
}

/// The calibration does not depend on where the clocks' origin lies: the same
/// noiseless record stamped 100 s later (both clocks, no clock error) gives K
/// and b exactly, with the clock error fitted (its Jacobian column then holds
/// `t·V` terms of order 100 V·s) or not.
#[test]
fn a_record_stamped_late_calibrates_as_one_stamped_at_zero() {
    const T0_S: f64 = 100.0;
    let sine = Sine::default();
    let mut c = crossings(&sine, [0.0; 2], 0.0, 1e-9);
    for x in &mut c {
        x.time_s += T0_S;
    }
    let t = sample_times();
    let v = t.iter().map(|&ti| K * sine.rate(ti) + B).collect();
    let late: Vec<f64> = t.iter().map(|ti| ti + T0_S).collect();
    let g = GyroRecord::new(late, v, SamplingModel::PointCubic, 0.0).unwrap();
    for clock in [Clock::Given(0.0), Clock::Fitted] {
        let fit = calibrate_intervals(
            &c,
            &g,
            &IntervalConfig {
                clock,
                ..Default::default()
            },
        )
        .unwrap();
        let ek = fit.gain_v_per_rad_s / K - 1.0;
        assert!(ek.abs() < 1e-7, "{clock:?}: K error {ek:e}");
        assert!(
            (fit.bias_v - B).abs() < 1e-7,
            "{clock:?}: b {} vs {B}",
            fit.bias_v
        );
        assert!(
            fit.clock_error_ppm.abs() < 1e-3,
            "{clock:?}: fitted ε {} ppm",
            fit.clock_error_ppm
        );
    }
}

/// With the clock error fitted, its stated σ is its Monte Carlo spread, on a
/// record stamped at 0 and on the same record stamped 100 s later (where the
/// clock's Jacobian column holds `t·V` terms of order 100 V·s), and the
/// stated σ of K is still its spread.
#[test]
fn stated_clock_std_matches_the_monte_carlo_spread() {
    let seeds = 300u64;
    let (lo, hi) = (
        chi2(seeds as f64 - 1.0, 0.005) / (seeds as f64 - 1.0),
        chi2(seeds as f64 - 1.0, 0.995) / (seeds as f64 - 1.0),
    );
    let spread = |x: &[f64]| {
        let m = x.len() as f64;
        let mean = x.iter().sum::<f64>() / m;
        (x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (m - 1.0)).sqrt()
    };
    for t0_s in [0.0, 100.0] {
        let (mut eps, mut eps_std, mut ks, mut k_std) = (vec![], vec![], vec![], vec![]);
        for seed in 0..seeds {
            let (c, g) = noisy_at(seed, SamplingModel::IntegratingAdc, t0_s);
            let fit = calibrate_intervals(
                &c,
                &g,
                &IntervalConfig {
                    clock: Clock::Fitted,
                    ..Default::default()
                },
            )
            .unwrap();
            eps.push(fit.clock_error_ppm);
            eps_std.push(fit.clock_std_ppm.unwrap());
            ks.push(fit.gain_v_per_rad_s);
            k_std.push(fit.gain_std_v_per_rad_s);
        }
        let m = seeds as f64;
        for (name, x, stated) in [("ε", &eps, &eps_std), ("K", &ks, &k_std)] {
            let ratio = spread(x) / (stated.iter().sum::<f64>() / m);
            assert!(
                ratio * ratio > lo && ratio * ratio < hi,
                "t0 {t0_s} s: MC std / stated σ of {name} = {ratio:.3}, allowed [{:.3}, {:.3}]",
                lo.sqrt(),
                hi.sqrt()
            );
        }
    }
}
