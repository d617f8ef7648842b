//! Virtual gyro: exact K ω + V_b at its own sample times, axis errors,
//! the low-pass against its closed-form ramp and sine responses, noise
//! statistics.
#![allow(clippy::needless_range_loop)] // axis index i runs over parallel arrays

use rand::SeedableRng;
use twin_sensors::{Gyro3, GyroSample, GyroSampler, SensorError};

const TICK_S: f64 = 1.0e-6;

/// Feeds ticks `0..ticks` of `rate(t)` and returns the samples.
fn run(gyro: Gyro3, ticks: u64, rate: impl Fn(f64) -> [f64; 3], seed: u64) -> Vec<GyroSample> {
    let mut s = GyroSampler::new(gyro).expect("valid");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for n in 0..ticks {
        let t = n as f64 * TICK_S;
        s.observe_tick(n, t, rate(t), &mut rng, &mut out)
            .expect("monotone");
    }
    out
}

fn noiseless() -> Gyro3 {
    Gyro3 {
        noise_density_v_per_sqrt_hz: [0.0; 3],
        bandwidth_hz: f64::INFINITY,
        sample_rate_hz: 7919.0,
        clock_offset_s: 3.3e-6,
        clock_ppm: 50.0,
        scale_v_per_rad_s: [0.091, 0.089, 0.093],
        bias_v: [1.35, 1.30, 1.40],
        ..Gyro3::default()
    }
}

#[test]
fn noiseless_gyro_reproduces_k_omega_plus_bias_at_its_own_times() {
    let g = noiseless();
    // A linear rate is reproduced exactly by the linear interpolation.
    let rate = |t: f64| [2.0 + 300.0 * t, -1.0 + 50.0 * t, 0.5 - 900.0 * t];
    let ticks = 10_000;
    let out = run(g, ticks, rate, 1);
    let f_eff = g.sample_rate_hz * (1.0 + 50e-6);
    let expected = (((ticks - 1) as f64 * TICK_S - g.clock_offset_s) * f_eff).floor() as usize + 1;
    assert_eq!(out.len(), expected);
    for (j, s) in out.iter().enumerate() {
        assert_eq!(s.index, j as u64);
        assert_eq!(
            s.time_s,
            g.clock_offset_s + j as f64 / f_eff,
            "own clock, derived from j"
        );
        assert!(
            s.last_tick as f64 * TICK_S <= s.time_s && s.time_s < (s.last_tick + 1) as f64 * TICK_S
        );
        let w = rate(s.time_s);
        for i in 0..3 {
            let want = g.scale_v_per_rad_s[i] * w[i] + g.bias_v[i];
            // Rounding of the interpolation and the sum: a few ulp of 1.5 V.
            assert!(
                (s.vout_v[i] - want).abs() < 1e-14,
                "axis {i}, sample {j}: {} vs {want}",
                s.vout_v[i]
            );
        }
    }
}

#[test]
fn cross_axis_and_misalignment_follow_the_stated_model() {
    // Misalignment about z by m: Rᵀ ω = (c ωx + s ωy, −s ωx + c ωy, ωz);
    // then (I + S) and diag(K).
    let m = 0.01;
    let mut cross = [[0.0; 3]; 3];
    cross[0][1] = 0.02;
    cross[2][0] = -0.015;
    let g = Gyro3 {
        misalignment_rad: [0.0, 0.0, m],
        cross_axis: cross,
        ..noiseless()
    };
    let w = [1.5, -0.7, 0.3];
    let out = run(g, 2000, |_| w, 2);
    let (c, s) = (m.cos(), m.sin());
    let v = [c * w[0] + s * w[1], -s * w[0] + c * w[1], w[2]];
    let u = [v[0] + 0.02 * v[1], v[1], v[2] - 0.015 * v[0]];
    for smp in &out {
        for i in 0..3 {
            let want = g.scale_v_per_rad_s[i] * u[i] + g.bias_v[i];
            assert!((smp.vout_v[i] - want).abs() < 1e-14, "axis {i}");
        }
    }
    assert!(!out.is_empty());
}

#[test]
fn low_pass_matches_the_closed_form_ramp_response() {
    // Rate ramp from steady state at t₀ = 0: y(t) = K (ω(t) − τ ω̇ (1 − e^{−t/τ})).
    // The input is exactly piecewise linear, so the first-order-hold
    // discretisation is exact up to rounding.
    let g = Gyro3 {
        bandwidth_hz: 2000.0,
        ..noiseless()
    };
    let tau = 1.0 / (std::f64::consts::TAU * g.bandwidth_hz);
    let (w0, slope) = (1.0, 4000.0);
    let out = run(g, 5000, |t| [w0 + slope * t; 3], 3);
    for s in &out {
        let t = s.time_s;
        for i in 0..3 {
            let want = g.bias_v[i]
                + g.scale_v_per_rad_s[i]
                    * (w0 + slope * t - tau * slope * (1.0 - (-t / tau).exp()));
            assert!(
                (s.vout_v[i] - want).abs() < 1e-12,
                "t = {t}: {} vs {want}",
                s.vout_v[i]
            );
        }
    }
}

#[test]
fn low_pass_matches_the_closed_form_sine_response() {
    // The 1 kHz drive through the 2 kHz first-order bandwidth, from rest
    // (y(0) = u(0) = 0): y(t) = K W |H| (sin(ωt + φ) − sin φ · e^{−t/τ}),
    // |H| = 1/√(1 + (f/B)²) = 0.894, φ = −atan(f/B) = −26.57°. The input is
    // interpolated linearly between 1 µs ticks, an error ≤ (ω T_t)²/8 ≈ 5e-6
    // of the amplitude.
    let g = Gyro3 {
        bandwidth_hz: 2000.0,
        sample_rate_hz: 40_000.0,
        clock_offset_s: 0.0,
        clock_ppm: 0.0,
        ..noiseless()
    };
    let (w_amp, f_hz) = (10.0, 1000.0);
    let w = std::f64::consts::TAU * f_hz;
    let tau = 1.0 / (std::f64::consts::TAU * g.bandwidth_hz);
    let ratio = f_hz / g.bandwidth_hz;
    let (gain, phase) = (1.0 / (1.0 + ratio * ratio).sqrt(), -ratio.atan());
    assert!((phase.to_degrees() + 26.565).abs() < 1e-3);
    let out = run(g, 5000, |t| [w_amp * (w * t).sin(); 3], 6);
    assert_eq!(out.len(), 200);
    for s in &out {
        let t = s.time_s;
        for i in 0..3 {
            let k = g.scale_v_per_rad_s[i];
            let want = g.bias_v[i]
                + k * w_amp * gain * ((w * t + phase).sin() - phase.sin() * (-t / tau).exp());
            assert!(
                (s.vout_v[i] - want).abs() < 1e-5 * k * w_amp,
                "t = {t}: {} vs {want}",
                s.vout_v[i]
            );
        }
    }
}

#[test]
fn noise_has_the_stated_variance_and_correlation() {
    // Band-limited: σ² = N² π B / 2, lag-1 correlation e^{−Δ/τ}.
    let n_v = 2.2e-5;
    let g = Gyro3 {
        noise_density_v_per_sqrt_hz: [n_v; 3],
        bandwidth_hz: 2000.0,
        sample_rate_hz: 8000.0,
        ..Gyro3::default()
    };
    let out = run(g, 1_000_000, |_| [0.0; 3], 4);
    let m = out.len() as f64; // 8000 samples
    let sigma = n_v * (std::f64::consts::PI * 2000.0 / 2.0).sqrt();
    let x: Vec<f64> = out.iter().map(|s| s.vout_v[0] - 1.35).collect();
    let var = x.iter().map(|v| v * v).sum::<f64>() / m;
    let rho = x.windows(2).map(|p| p[0] * p[1]).sum::<f64>() / (m - 1.0) / var;
    let rho_want = (-1.0 / 8000.0 * std::f64::consts::TAU * 2000.0).exp();
    // AR(1) with ρ ≈ 0.21: s.e.(var) ≈ σ²√(2(1+ρ²)/((1−ρ²)m)), s.e.(ρ) ≈ √((1−ρ²)/m);
    // 5 s.e. bounds.
    let se_var =
        sigma * sigma * (2.0 * (1.0 + rho_want.powi(2)) / ((1.0 - rho_want.powi(2)) * m)).sqrt();
    assert!(
        (var - sigma * sigma).abs() < 5.0 * se_var,
        "var {var} vs {}",
        sigma * sigma
    );
    assert!(
        (rho - rho_want).abs() < 5.0 * ((1.0 - rho_want.powi(2)) / m).sqrt(),
        "ρ {rho} vs {rho_want}"
    );
    // Unfiltered: white with σ = N √(f_s/2).
    let g = Gyro3 {
        bandwidth_hz: f64::INFINITY,
        ..g
    };
    let s = GyroSampler::new(g).expect("valid");
    assert!((s.noise_std_v()[1] - n_v * 4000.0_f64.sqrt()).abs() < 1e-18);
}

#[test]
fn errors_are_typed() {
    let mut s = GyroSampler::new(Gyro3::default()).expect("valid");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut out = Vec::new();
    s.observe_tick(10, 1e-5, [0.0; 3], &mut rng, &mut out)
        .expect("first");
    assert!(matches!(
        s.observe_tick(10, 1e-5, [0.0; 3], &mut rng, &mut out),
        Err(SensorError::NonMonotonicTime { .. })
    ));
    assert!(
        s.observe_tick(11, 1.1e-5, [f64::NAN, 0.0, 0.0], &mut rng, &mut out)
            .is_err()
    );
    let d = Gyro3::default();
    let mut cross = [[0.0; 3]; 3];
    cross[1][1] = 0.1;
    for bad in [
        Gyro3 {
            sample_rate_hz: 0.0,
            ..d
        },
        Gyro3 {
            bandwidth_hz: -1.0,
            ..d
        },
        Gyro3 {
            scale_v_per_rad_s: [0.0, 0.091, 0.091],
            ..d
        },
        Gyro3 {
            noise_density_v_per_sqrt_hz: [-1.0, 0.0, 0.0],
            ..d
        },
        Gyro3 {
            cross_axis: cross,
            ..d
        },
        Gyro3 {
            clock_ppm: f64::NAN,
            ..d
        },
    ] {
        assert!(GyroSampler::new(bad).is_err(), "{bad:?}");
    }
}

#[test]
fn integrating_output_is_the_window_mean_of_the_closed_form_response() {
    // A ramp ω = a t from y = u at tick 0: without the low-pass the window
    // mean is K a (t₁+t₂)/2; with it, y = K a (t − τ) + K a τ e^{−t/τ}, whose
    // window mean is K a ((t₁+t₂)/2 − τ) + K a τ² (e^{−t₁/τ} − e^{−t₂/τ})/h.
    let a = 4000.0;
    let rate = |t: f64| [a * t, 0.0, 0.0];
    for bandwidth_hz in [f64::INFINITY, 20_000.0] {
        let g = Gyro3 {
            bandwidth_hz,
            clock_offset_s: 0.0,
            clock_ppm: 0.0,
            integrating: true,
            ..noiseless()
        };
        let tau = if bandwidth_hz.is_finite() {
            1.0 / (std::f64::consts::TAU * bandwidth_hz)
        } else {
            0.0
        };
        let out = run(g, 5_000, rate, 1);
        assert!(out.len() > 30);
        let k = g.scale_v_per_rad_s[0];
        for w in out.windows(2) {
            let (t1, t2) = (w[0].time_s, w[1].time_s);
            let h = t2 - t1;
            let mut want = k * a * (0.5 * (t1 + t2) - tau);
            if tau > 0.0 {
                want += k * a * tau * tau * ((-t1 / tau).exp() - (-t2 / tau).exp()) / h;
            }
            let got = w[1].vout_v[0] - g.bias_v[0];
            assert!(
                (got - want).abs() < 1e-12 * (1.0 + want.abs()),
                "B = {bandwidth_hz}: {got} vs {want}"
            );
        }
    }
    // Its noise is the window mean of white noise of density N: N √(f_s/2),
    // whatever the bandwidth.
    let g = Gyro3 {
        integrating: true,
        bandwidth_hz: 1.0e6,
        ..Gyro3::default()
    };
    let s = GyroSampler::new(g).expect("valid");
    let want = g.noise_density_v_per_sqrt_hz[0] * (g.sample_rate_hz / 2.0).sqrt();
    assert!((s.noise_std_v()[0] - want).abs() < 1e-15);
}
