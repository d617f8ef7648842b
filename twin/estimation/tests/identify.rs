//! Identification recovers known second-order parameters from synthetic
//! data, within its stated (jackknife) uncertainty — checked on one record and
//! as a coverage rate over many independent noisy records — and the circle fit
//! and the least-squares cross-check agree.
#![allow(clippy::unwrap_used)]

use nalgebra::Complex;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use twin_estimation::identify::{
    AxisIdentification, FrfPoint, circle_fit, free_decay, least_squares_frf, receptance,
};

/// The paper's experimental stage (section V): 678 Hz, ζ = 1.8 %, 79 mdeg/V.
const F_N: f64 = 678.0;
const ZETA: f64 = 0.018;
const GAIN: f64 = 79e-3 * std::f64::consts::PI / 180.0;

fn sweep(seed: u64, noise_fraction: f64) -> Vec<FrfPoint> {
    let wn = 2.0 * std::f64::consts::PI * F_N;
    let peak = GAIN / (2.0 * ZETA);
    let noise = Normal::new(0.0, noise_fraction * peak).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // A stepped sine from 500 to 900 Hz in 1 Hz steps (≈ 16 points in the
    // half-power band of 2ζ f_n = 24 Hz).
    (0..=400)
        .map(|i| {
            let f = 500.0 + i as f64;
            let w = 2.0 * std::f64::consts::PI * f;
            let h = receptance(wn, ZETA, GAIN, w)
                + Complex::new(noise.sample(&mut rng), noise.sample(&mut rng));
            FrfPoint {
                freq_hz: f,
                h_rad_per_v: h,
            }
        })
        .collect()
}

fn z_scores(id: &AxisIdentification) -> [f64; 3] {
    let g = id.gain_rad_per_v.unwrap();
    [
        (id.natural_freq_hz.value - F_N) / id.natural_freq_hz.std,
        (id.damping_ratio.value - ZETA) / id.damping_ratio.std,
        (g.value - GAIN) / g.std,
    ]
}

#[test]
fn noiseless_sweep_is_recovered_exactly_by_both_methods() {
    let pts = sweep(1, 0.0);
    for id in [circle_fit(&pts).unwrap(), least_squares_frf(&pts).unwrap()] {
        let g = id.gain_rad_per_v.unwrap().value;
        // Both fits are exact for a noiseless second-order response; 1e-6
        // relative leaves room for the SVD and the 1-D angle search.
        assert!(
            ((id.natural_freq_hz.value - F_N) / F_N).abs() < 1e-6,
            "{}: f_n {} vs {F_N}",
            id.method,
            id.natural_freq_hz.value
        );
        assert!(
            ((id.damping_ratio.value - ZETA) / ZETA).abs() < 1e-5,
            "{}: zeta {} vs {ZETA}",
            id.method,
            id.damping_ratio.value
        );
        assert!(
            ((g - GAIN) / GAIN).abs() < 1e-5,
            "{}: gain {g} vs {GAIN}",
            id.method
        );
        // The model's residual against noiseless data is nil (it is what
        // the uncertainties are scaled by).
        let peak = pts.iter().map(|p| p.h_rad_per_v.norm()).fold(0.0, f64::max);
        assert!(
            id.residual_rms < 1e-6 * peak,
            "{}: residual {} vs peak {peak}",
            id.method,
            id.residual_rms
        );
    }
}

#[test]
fn noisy_sweep_is_within_stated_uncertainty_and_coverage_is_honest() {
    // 1 % of the peak receptance as complex white noise on each point.
    let trials = 60;
    let mut within2 = [[0u32; 3]; 2];
    let mut residual = [0.0; 2];
    for seed in 0..trials {
        let pts = sweep(100 + seed, 0.01);
        let fits = [circle_fit(&pts).unwrap(), least_squares_frf(&pts).unwrap()];
        for (m, id) in fits.iter().enumerate() {
            residual[m] += id.residual_rms / trials as f64;
            let z = z_scores(id);
            // Single record: every parameter within 4.5 σ (a 1-in-10⁵ event
            // per parameter for a Gaussian estimate; 360 checks in all).
            for (k, zk) in z.iter().enumerate() {
                assert!(
                    zk.abs() < 4.5,
                    "{} seed {seed} parameter {k}: z = {zk} ({:?})",
                    id.method,
                    id
                );
                if zk.abs() < 2.0 {
                    within2[m][k] += 1;
                }
            }
        }
        // The two methods agree within their combined uncertainty.
        let (c, l) = (&fits[0], &fits[1]);
        let s = (c.natural_freq_hz.std.powi(2) + l.natural_freq_hz.std.powi(2)).sqrt();
        assert!(
            (c.natural_freq_hz.value - l.natural_freq_hz.value).abs() < 4.5 * s,
            "seed {seed}: circle {} Hz vs LS {} Hz, combined σ {s}",
            c.natural_freq_hz.value,
            l.natural_freq_hz.value
        );
    }
    // The residual RMS is the noise's: √2 σ for complex noise of σ per
    // component (less a few fitted parameters' worth over 401 points; the
    // circle fit's band is the ~20 points near resonance).
    let noise_rms = std::f64::consts::SQRT_2 * 0.01 * GAIN / (2.0 * ZETA);
    for (m, tol) in [(0, 0.15), (1, 0.05)] {
        assert!(
            (residual[m] / noise_rms - 1.0).abs() < tol,
            "method {m}: mean residual RMS {} vs noise RMS {noise_rms}",
            residual[m]
        );
    }
    // Coverage of ±2σ is 95 % for an honest Gaussian uncertainty; with 60
    // trials the binomial 1-in-1000 lower bound is ≈ 82 %; ask for 45/60 = 75 %
    // (the jackknife is known to be mildly conservative or liberal by ~10 %).
    for (m, name) in ["circle_fit", "least_squares"].iter().enumerate() {
        for (k, c) in within2[m].iter().enumerate() {
            assert!(
                *c >= 45,
                "{name} parameter {k}: only {c}/{trials} within 2σ: the stated uncertainty is too small"
            );
        }
    }
}

#[test]
fn free_decay_recovers_frequency_and_damping() {
    let wn = 2.0 * std::f64::consts::PI * F_N;
    let wd = wn * (1.0 - ZETA * ZETA).sqrt();
    let dt = 1.0 / 20e3; // the paper's piezo-sensing rate, ~20 kHz
    let amp = 1e-2;
    let sigma_noise = 0.01 * amp;
    let noise = Normal::new(0.0, sigma_noise).unwrap();
    let mut within = 0;
    let trials = 40;
    for seed in 0..trials {
        let mut rng = ChaCha8Rng::seed_from_u64(7 + seed);
        // 40 ms: 27 cycles, decays to e^{-ζω_n t} ≈ 5 % of its start.
        let y: Vec<f64> = (0..800)
            .map(|k| {
                let t = k as f64 * dt;
                amp * (-ZETA * wn * t).exp() * (wd * t + 0.3).cos() + 2e-4 + noise.sample(&mut rng)
            })
            .collect();
        let id = free_decay(&y, dt).unwrap();
        assert!(id.gain_rad_per_v.is_none(), "a decay has no gain");
        // The residual is the noise: 800 samples, 5 parameters, so its RMS
        // estimates σ to ±3 % (1σ).
        assert!(
            (id.residual_rms / sigma_noise - 1.0).abs() < 0.15,
            "seed {seed}: residual {} vs noise {sigma_noise}",
            id.residual_rms
        );
        let zf = (id.natural_freq_hz.value - F_N) / id.natural_freq_hz.std;
        let zz = (id.damping_ratio.value - ZETA) / id.damping_ratio.std;
        assert!(
            zf.abs() < 4.5 && zz.abs() < 4.5,
            "seed {seed}: f_n {} ± {} , zeta {} ± {}",
            id.natural_freq_hz.value,
            id.natural_freq_hz.std,
            id.damping_ratio.value,
            id.damping_ratio.std
        );
        // 1 % noise: the frequency to better than 0.5 %, the damping to 15 %.
        assert!(
            ((id.natural_freq_hz.value - F_N) / F_N).abs() < 5e-3,
            "{id:?}"
        );
        assert!(
            ((id.damping_ratio.value - ZETA) / ZETA).abs() < 0.15,
            "{id:?}"
        );
        if zf.abs() < 2.0 && zz.abs() < 2.0 {
            within += 1;
        }
    }
    // Both within 2σ: ≈ 90 % for honest uncertainties; a 10-block jackknife
    // has only 9 degrees of freedom, so ask for 70 %.
    assert!(
        within >= 28,
        "only {within}/{trials} decays within 2σ on both"
    );
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    assert!(circle_fit(&sweep(1, 0.0)[..3]).is_err(), "too few points");
    let mut pts = sweep(1, 0.0);
    pts.swap(10, 11);
    assert!(least_squares_frf(&pts).is_err(), "non-increasing frequency");
    assert!(free_decay(&[1.0; 10], 1e-4).is_err(), "too short");
    assert!(free_decay(&[0.0; 100], 1e-4).is_err(), "no oscillation");
}

/// An overdamped record (two real exponentials, no oscillation) has no
/// complex pole pair: a typed error, not a fit.
#[test]
fn an_overdamped_decay_is_an_error() {
    let dt = 1.0 / 20e3;
    let y: Vec<f64> = (0..800)
        .map(|k| {
            let t = k as f64 * dt;
            1e-2 * (-300.0 * t).exp() - 4e-3 * (-2000.0 * t).exp()
        })
        .collect();
    assert!(free_decay(&y, dt).is_err());
}

/// A sensor of the opposite sign (`h → −h`: the phase runs through ±π
/// instead of −π/2, so the circle fit's phase unwrapping is exercised) and a
/// sweep sampled unevenly, densely on one flank: both fits recover f_n and ζ
/// exactly (noiseless), and the gain's magnitude with its sign.
#[test]
fn an_inverted_unevenly_sampled_sweep_is_recovered_exactly() {
    let wn = 2.0 * std::f64::consts::PI * F_N;
    let pts: Vec<FrfPoint> = (0..=300)
        .map(|i| {
            // 560–800 Hz, points crowded towards the low end.
            let x = f64::from(i) / 300.0;
            let f = 560.0 + 240.0 * x * x;
            let w = 2.0 * std::f64::consts::PI * f;
            FrfPoint {
                freq_hz: f,
                h_rad_per_v: -receptance(wn, ZETA, GAIN, w),
            }
        })
        .collect();
    for id in [circle_fit(&pts).unwrap(), least_squares_frf(&pts).unwrap()] {
        assert!(
            ((id.natural_freq_hz.value - F_N) / F_N).abs() < 1e-6,
            "{}: f_n {}",
            id.method,
            id.natural_freq_hz.value
        );
        assert!(
            ((id.damping_ratio.value - ZETA) / ZETA).abs() < 1e-5,
            "{}: zeta {}",
            id.method,
            id.damping_ratio.value
        );
        let g = id.gain_rad_per_v.unwrap().value;
        assert!(
            ((g.abs() - GAIN) / GAIN).abs() < 1e-5,
            "{}: gain {g} vs ±{GAIN}",
            id.method
        );
        let peak = pts.iter().map(|p| p.h_rad_per_v.norm()).fold(0.0, f64::max);
        assert!(
            id.residual_rms < 1e-6 * peak,
            "{}: residual {}",
            id.method,
            id.residual_rms
        );
    }
}

/// Coarse sweeps that start, or end, at the resonance: the peak is the first
/// (last) point and fewer than the circle fit's 6 points lie above half the
/// peak, so the band is widened from its edge, upwards (downwards) only.
/// Both fits stay exact.
#[test]
fn a_sweep_starting_or_ending_at_the_resonance_is_recovered_exactly() {
    let wn = 2.0 * std::f64::consts::PI * F_N;
    // 10 Hz steps: |H| ≥ half the peak only within √3·ζ·f_n ≈ 21 Hz of it.
    for step_hz in [10.0, -10.0] {
        let mut pts: Vec<FrfPoint> = (0..12)
            .map(|i| {
                let f = F_N + step_hz * f64::from(i);
                FrfPoint {
                    freq_hz: f,
                    h_rad_per_v: receptance(wn, ZETA, GAIN, 2.0 * std::f64::consts::PI * f),
                }
            })
            .collect();
        pts.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
        for id in [circle_fit(&pts).unwrap(), least_squares_frf(&pts).unwrap()] {
            assert!(
                ((id.natural_freq_hz.value - F_N) / F_N).abs() < 1e-6,
                "step {step_hz} Hz, {}: f_n {}",
                id.method,
                id.natural_freq_hz.value
            );
            assert!(
                ((id.damping_ratio.value - ZETA) / ZETA).abs() < 1e-5,
                "step {step_hz} Hz, {}: zeta {}",
                id.method,
                id.damping_ratio.value
            );
        }
        // The circle fit used the 6 points it needs, no more.
        assert_eq!(
            circle_fit(&pts).unwrap().points_used,
            6,
            "step {step_hz} Hz"
        );
    }
}

/// The least-squares fit is a Sanathanan–Koerner iteration: at convergence
/// its parameters `θ = (ω_n², 2ζω_n, g ω_n²)` solve the equation-error least
/// squares weighted by `1/|ω_n² − ω² + i 2ζω_n ω|` evaluated at `θ` itself.
/// Checked on a noisy sweep (noiseless data fit exactly whatever the weights)
/// by solving that weighted problem here, independently of the crate.
#[test]
fn the_least_squares_fit_is_a_sanathanan_koerner_fixed_point() {
    for seed in [7u64, 8, 9] {
        let pts = sweep(seed, 0.05);
        let id = least_squares_frf(&pts).unwrap();
        let wn = 2.0 * std::f64::consts::PI * id.natural_freq_hz.value;
        let theta = [
            wn * wn,
            2.0 * id.damping_ratio.value * wn,
            id.gain_rad_per_v.unwrap().value * wn * wn,
        ];
        // Normal equations of the weighted problem (3 × 3).
        let mut ata = nalgebra::Matrix3::<f64>::zeros();
        let mut atb = nalgebra::Vector3::<f64>::zeros();
        for p in &pts {
            let w = 2.0 * std::f64::consts::PI * p.freq_hz;
            let weight = 1.0 / Complex::new(theta[0] - w * w, theta[1] * w).norm();
            let h = p.h_rad_per_v;
            for (row, rhs) in [
                (nalgebra::Vector3::new(h.re, -h.im * w, -1.0), h.re * w * w),
                (nalgebra::Vector3::new(h.im, h.re * w, 0.0), h.im * w * w),
            ] {
                let (row, rhs) = (row * weight, rhs * weight);
                ata += row * row.transpose();
                atb += row * rhs;
            }
        }
        let again = ata.lu().solve(&atb).unwrap();
        for k in 0..3 {
            assert!(
                ((again[k] - theta[k]) / theta[k]).abs() < 1e-8,
                "seed {seed}: θ[{k}] = {} but its own weights give {}",
                theta[k],
                again[k]
            );
        }
        // And the noise moved the fit (else the check would be vacuous).
        assert!(((id.damping_ratio.value - ZETA) / ZETA).abs() > 1e-6);
    }
}
