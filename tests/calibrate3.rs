//! Three-axis gyro calibration on the six-axis stage
//! (`scenes/twin/calibrate3.toml`, `six_axis.calibration3`): the regression
//! `v = b + K ω` on the rx, ry rates, checked against the gyro's TRUE matrix
//! composed here independently (Rodrigues), the rz column reported not
//! identifiable, rz's coupled motion leaking into the fit exactly as
//! predicted, the estimated-rate errors against the regression's standard
//! errors, determinism across thread counts, and the scene check that
//! refuses collinear rotation drives.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use std::path::Path;

use twin::model::derived::Derived;
use twin::scene::{load_with_overrides, parse};
use twin::study::estimator::Estimator;
use twin::study::sixaxis::calibrate3::{Calibration3, Calibration3Row};
use twin::study::sixaxis::metrics::SixAxisFilter;
use twin::study::sixaxis::run;
use twin::study::sixaxis::summary::SixAxisSummary;

const SCENE: &str = "scenes/twin/calibrate3.toml";
/// A noiseless gyro on a noiseless stage (the analog sensors keep their
/// noise: the filters need it).
const QUIET: [&str; 3] = [
    "gyro.noise_density_v_per_sqrt_hz=0.0",
    "disturbance.random_fraction=0.0",
    "disturbance.periodic_fraction=0.0",
];
const SHORT: [&str; 2] = ["metrics.cycles=40", "metrics.averaged_cycles=10"];

fn study(extra: &[&str], seeds: u32, threads: usize) -> SixAxisSummary {
    let o: Vec<String> = extra.iter().map(|s| (*s).to_owned()).collect();
    let s = load_with_overrides(Path::new(SCENE), &o).unwrap();
    let d = Derived::new(&s).unwrap();
    run(&s, d.stage.as_ref().unwrap(), seeds, threads).unwrap()
}

fn row<'a>(c: &'a Calibration3, filter: &str) -> &'a Calibration3Row {
    c.rows.iter().find(|r| r.filter == filter).unwrap()
}

/// `diag(k) (I + S) Rᵀ` with `R = exp([m]×)` by Rodrigues' formula.
fn k_true(k: f64, s: [[f64; 3]; 3], m: [f64; 3]) -> [[f64; 3]; 3] {
    let th = (m[0] * m[0] + m[1] * m[1] + m[2] * m[2]).sqrt();
    let w = [[0.0, -m[2], m[1]], [m[2], 0.0, -m[0]], [-m[1], m[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let w2: f64 = (0..3).map(|l| w[i][l] * w[l][j]).sum();
            r[i][j] = f64::from(u8::from(i == j))
                + th.sin() / th * w[i][j]
                + (1.0 - th.cos()) / (th * th) * w2;
        }
    }
    let mut out = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            // (I + S) Rᵀ: Σ_l (δ_il + S_il) R_jl.
            out[i][j] = k
                * (0..3)
                    .map(|l| (f64::from(u8::from(i == l)) + s[i][l]) * r[j][l])
                    .sum::<f64>();
        }
    }
    out
}

#[test]
fn true_rates_recover_k_and_biases_and_the_rz_column_is_not_identifiable() {
    let mut o: Vec<&str> = QUIET.to_vec();
    o.extend(SHORT);
    let x = study(&o, 1, 2);
    let c = x.calibration3.as_ref().expect("calibration3");
    let s = load_with_overrides(Path::new(SCENE), &[]).unwrap();
    let want = k_true(0.091, s.gyro.cross_axis, s.gyro.misalignment_rad);
    for i in 0..3 {
        for j in 0..3 {
            assert!(
                (c.k_true[i][j] - want[i][j]).abs() < 1e-15,
                "K_true[{i}][{j}] {} vs Rodrigues {}",
                c.k_true[i][j],
                want[i][j]
            );
        }
    }
    assert_eq!(c.regressors, ["rx", "ry"]);
    let t = row(c, "truth");
    for i in 0..3 {
        assert_eq!(t.identifiable[i], [true, true, false]);
        for r in &c.rows {
            assert!(r.k_est[i][2].is_nan(), "{} rz column estimated", r.filter);
        }
        for j in 0..2 {
            assert!(
                t.k_error_ppm[i][j].abs() < 1.0,
                "true rates: K[{i}][{j}] error {} ppm",
                t.k_error_ppm[i][j]
            );
        }
        // 1 ppm of scale at 1 rad/s.
        assert!(
            t.bias_error_v[i].abs() < 0.091e-6,
            "bias {i}: {} V",
            t.bias_error_v[i]
        );
    }
    // On the symmetric stage rz does not move: nothing leaks.
    assert!(c.rate_rms_rad_s[2] < 1e-12, "{:?}", c.rate_rms_rad_s);
}

#[test]
fn rz_motion_leaks_into_the_fit_exactly_as_its_regression_on_the_design_predicts() {
    // A centre of mass off the axis couples rx, ry into rz.
    let mut o: Vec<&str> = QUIET.to_vec();
    o.extend(SHORT);
    o.push("stage.com_offset_m=[20.0e-6,30.0e-6,50.0e-6]");
    let x = study(&o, 1, 2);
    let c = x.calibration3.as_ref().unwrap();
    assert!(
        c.rate_rms_rad_s[2] > 1e-4 * c.rate_rms_rad_s[0],
        "{:?}",
        c.rate_rms_rad_s
    );
    let t = row(c, "truth");
    let mut biggest: f64 = 0.0;
    for i in 0..3 {
        for j in 0..2 {
            biggest = biggest.max(c.leak_k_ppm[i][j].abs());
            assert!(
                (t.k_error_ppm[i][j] - c.leak_k_ppm[i][j]).abs() < 0.5,
                "K[{i}][{j}]: true-rate error {} ppm, predicted leak {} ppm",
                t.k_error_ppm[i][j],
                c.leak_k_ppm[i][j]
            );
        }
        assert!((t.bias_error_v[i] - c.leak_bias_v[i]).abs() < 0.091e-6);
    }
    assert!(biggest > 10.0, "the leak must be visible: {biggest} ppm");
}

#[test]
fn estimated_rate_errors_are_bounded_by_the_rate_error_and_the_standard_errors() {
    // Noiseless stage: every estimator's error is deterministic; the slope
    // error of K_ii is the projection of the rate error on the rate, so by
    // Cauchy–Schwarz at most its relative RMS (the phase metrics' RMS over
    // the same axis's averaged cycles; 10 % slack for the different sample
    // sets).
    let mut o: Vec<&str> = QUIET.to_vec();
    o.extend(SHORT);
    let x = study(&o, 1, 2);
    let c = x.calibration3.as_ref().unwrap();
    for (name, filter, update) in [
        ("analog", SixAxisFilter::PerAxis, "None"),
        ("per_axis", SixAxisFilter::PerAxis, "TimingAware"),
        ("coupled", SixAxisFilter::Coupled, "TimingAware"),
    ] {
        let r = row(c, name);
        for (i, axis) in [(0, "rx"), (1, "ry")] {
            let a = x.axes.iter().find(|a| a.axis == axis).unwrap();
            let m = a
                .results
                .iter()
                .find(|m| {
                    m.filter == filter
                        && format!("{:?}", m.update) == update
                        && m.estimator == Estimator::Smoother
                })
                .unwrap();
            let bound = 1.1 * m.rms_error_rad_s / m.rms_rate_rad_s * 1e6;
            assert!(
                r.k_error_ppm[i][i].abs() <= bound,
                "{name} K[{i}][{i}]: {} ppm > {bound} ppm",
                r.k_error_ppm[i][i]
            );
        }
    }
}

#[test]
fn with_noise_the_errors_match_the_regressions_standard_errors() {
    // The scene as is (stage disturbance, gyro noise), 4 + 4 seeds, short.
    let x = study(&SHORT, 4, 2);
    let c = x.calibration3.as_ref().unwrap();
    for name in ["truth", "per_axis", "coupled"] {
        let r = row(c, name);
        for i in 0..3 {
            for j in 0..2 {
                let ratio = r.k_rms_error_ppm[i][j] / r.k_std_ppm[i][j];
                assert!(
                    (0.5..2.0).contains(&ratio),
                    "{name} K[{i}][{j}]: RMS error {} ppm vs HAC std {} ppm",
                    r.k_rms_error_ppm[i][j],
                    r.k_std_ppm[i][j]
                );
            }
        }
    }
}

#[test]
fn calibration3_is_the_same_for_one_and_two_threads() {
    let a = study(&SHORT, 2, 1);
    let b = study(&SHORT, 2, 2);
    assert_eq!(
        serde_json::to_string(&a.calibration3).unwrap(),
        serde_json::to_string(&b.calibration3).unwrap()
    );
}

#[test]
fn rotation_drives_at_one_frequency_are_refused_with_the_gyro_on() {
    let src = std::fs::read_to_string(SCENE).unwrap();
    let bad = src.replacen("samples_per_cycle = 16", "samples_per_cycle = 20", 1);
    let e = parse(Path::new("bad.toml"), &bad).unwrap_err().to_string();
    assert!(
        e.contains("six_axis.drive[1].samples_per_cycle") && e.contains("collinear"),
        "{e}"
    );
    // Without the gyro the same drives are fine.
    let ok = bad.replacen(
        "enabled = true\nscale_v_per_rad_s",
        "enabled = false\nscale_v_per_rad_s",
        1,
    );
    assert!(parse(Path::new("ok.toml"), &ok).is_ok());
    // An ideal (infinite) bandwidth is allowed, zero is not.
    assert!(parse(Path::new("ok.toml"), &src).is_ok());
    let e = parse(
        Path::new("bad.toml"),
        &src.replacen("bandwidth_hz = inf", "bandwidth_hz = 0.0", 1),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("gyro.bandwidth_hz"), "{e}");
}

/// The per-seed values `seeds.json` carries for each rate source are the
/// values its means summarise: the mean of `k_<i><j>_error_ppm` is the row's
/// `k_error_ppm[i][j]` for every identifiable entry, and the bias series the
/// row's `bias_error_v`.
#[test]
fn per_seed_series_are_what_the_row_averages() {
    let x = study(&SHORT, 3, 2);
    let c = x.calibration3.as_ref().unwrap();
    let xyz = ["x", "y", "z"];
    for r in &c.rows {
        let get = |name: &str| {
            let s = r
                .per_seed
                .iter()
                .find(|s| s.metric == name)
                .unwrap_or_else(|| panic!("{}: no {name}", r.filter));
            let v: Vec<f64> = s.values.iter().flatten().copied().collect();
            assert_eq!(v.len(), r.seeds, "{} {name}", r.filter);
            v.iter().sum::<f64>() / v.len() as f64
        };
        for i in 0..3 {
            for j in 0..3 {
                let name = format!("k_{}{}_error_ppm", xyz[i], xyz[j]);
                if r.identifiable[i][j] {
                    let m = get(&name);
                    assert!(
                        (m - r.k_error_ppm[i][j]).abs() <= 1e-9 * r.k_error_ppm[i][j].abs(),
                        "{} {name}: {m} vs {}",
                        r.filter,
                        r.k_error_ppm[i][j]
                    );
                } else {
                    assert!(r.per_seed.iter().all(|s| s.metric != name), "{name}");
                }
            }
            let m = get(&format!("bias_{}_error_v", xyz[i]));
            assert!((m - r.bias_error_v[i]).abs() <= 1e-9 * r.bias_error_v[i].abs() + 1e-18);
        }
    }
}
