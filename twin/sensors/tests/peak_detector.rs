//! Peak detector: noiseless crossings within one tick, late events,
//! turnaround rejection, direction from a neighbouring array, and the
//! timing-error study.

use std::f64::consts::{PI, TAU};

use rand::SeedableRng;
use twin_sensors::{
    Direction, ElectrodeArray, PeakDetector, PeakDetectorConfig, PeakOutcome, RejectReason,
};

/// The `peak_timing` example's study (the sinusoidal sweep, its closed-form
/// crossings and the timing table), shared rather than copied.
#[path = "../examples/peak_timing/study.rs"]
#[allow(dead_code, reason = "the tests read only some of the table's columns")]
mod study;
use study::{SweepScenario, sweep_crossings, timing_error_vs_snr};

/// Runs a detector over `θ(n)` for `n in 0..ticks` with aux = `aux(n)`.
fn run(
    array: &ElectrodeArray,
    config: PeakDetectorConfig,
    ticks: u64,
    angle: impl Fn(u64) -> f64,
    aux: impl Fn(u64) -> f64,
) -> Vec<PeakOutcome> {
    let mut det = PeakDetector::new(0, array.peak_angle_rad, config).expect("valid");
    let mut out = Vec::new();
    for n in 0..ticks {
        let c = array
            .capacitance_f(&array.nominal_pose(angle(n)))
            .expect("valid");
        det.observe(n, c, aux(n), &mut out);
    }
    out
}

fn events(out: &[PeakOutcome]) -> Vec<twin_sensors::PeakEvent> {
    out.iter()
        .filter_map(|o| match o {
            PeakOutcome::Event(e) => Some(*e),
            PeakOutcome::Rejected { .. } => None,
        })
        .collect()
}

#[test]
fn noiseless_sweep_crossings_are_found_within_one_tick_and_arrive_late() {
    let sc = SweepScenario {
        cycles: 5,
        ..SweepScenario::default()
    };
    let ticks = 5000;
    let w = TAU * sc.frequency_hz;
    let angle = |n: u64| {
        sc.centre_rad + sc.amplitude_rad * (w * n as f64 * sc.tick_s + sc.start_phase_rad).sin()
    };
    let config = PeakDetectorConfig::default();
    for array in ElectrodeArray::paper_pair() {
        let out = run(&array, config, ticks, angle, angle);
        let truth = sweep_crossings(&sc, array.peak_angle_rad, (ticks - 1) as f64 * sc.tick_s);
        // The last crossing may be too close to the end to be declared.
        let ev = events(&out);
        assert_eq!(ev.len(), out.len(), "no rejections: {out:?}");
        assert!(
            ev.len() + 1 >= truth.len() && ev.len() <= truth.len(),
            "{} vs {}",
            ev.len(),
            truth.len()
        );
        for (e, (t_s, dir)) in ev.iter().zip(&truth) {
            let t_ticks = t_s / sc.tick_s;
            assert!(
                (e.peak_tick as f64 - t_ticks).abs() <= 1.0,
                "peak tick {} vs {t_ticks}",
                e.peak_tick
            );
            assert!(
                (e.peak_time_ticks - t_ticks).abs() <= 1.0,
                "sub-tick {} vs {t_ticks}",
                e.peak_time_ticks
            );
            assert_eq!(e.direction, *dir);
            assert_eq!(e.level_rad, array.peak_angle_rad);
            // Late: at least the fit window's right half after the peak.
            assert!(e.detected_tick >= e.peak_tick + config.fit_half_width_ticks as u64);
        }
    }
}

/// One hump `θ = θ_turn − A (1 − cos(2π f (t − t₀)))` for `|t − t₀| ≤ 1/(2f)`
/// (held at `θ_turn − 2A` outside): rises to `θ_turn` at tick 2000 and
/// comes back (1 kHz, 0.5° amplitude, as the sweep).
fn arc(turn_rad: f64) -> impl Fn(u64) -> f64 {
    move |n: u64| {
        let a = 0.5_f64.to_radians();
        let n = n.clamp(1500, 2500);
        turn_rad - a + a * (TAU * 1000.0 * (n as f64 - 2000.0) * 1e-6).cos()
    }
}

#[test]
fn turnarounds_near_the_peak_are_rejected() {
    let array = ElectrodeArray::default();
    let config = PeakDetectorConfig::default();
    let p = array.peak_angle_rad;
    // Stops short by 0.005°, 0.05°, 0.2°; and overshoots by 0.03° (the pass
    // and the pass back merge inside the hysteresis window → dropped).
    for short_deg in [0.005, 0.05, 0.2, -0.03] {
        let angle = arc(p - f64::to_radians(short_deg));
        let out = run(&array, config, 3000, &angle, &angle);
        assert!(events(&out).is_empty(), "stop {short_deg}° short: {out:?}");
        let turnarounds = out
            .iter()
            .filter(|o| {
                matches!(
                    o,
                    PeakOutcome::Rejected {
                        reason: RejectReason::Turnaround { .. },
                        ..
                    }
                )
            })
            .count();
        assert_eq!(turnarounds, 1, "stop {short_deg}° short: {out:?}");
    }
    // Overshoot by 0.4° (beyond the window): two genuine crossings.
    let angle = arc(p + f64::to_radians(0.4));
    let out = run(&array, config, 4000, &angle, &angle);
    let dirs: Vec<Direction> = events(&out).iter().map(|e| e.direction).collect();
    assert_eq!(dirs, vec![Direction::Rising, Direction::Falling], "{out:?}");
}

#[test]
fn direction_from_the_neighbouring_array() {
    // Aux for the 0.2° array = capacitance of the 0.65° array, which rises
    // monotonically with θ over [−0.35°, 0.65°] ∋ 0.2° ± window. A pass moves
    // it by ≈ 40 fF; require 10 fF.
    let [a, b] = ElectrodeArray::paper_pair();
    let config = PeakDetectorConfig {
        min_aux_change: 10e-15,
        ..PeakDetectorConfig::default()
    };
    let sc = SweepScenario {
        cycles: 3,
        ..SweepScenario::default()
    };
    let w = TAU * sc.frequency_hz;
    let angle = |n: u64| sc.centre_rad + sc.amplitude_rad * (w * n as f64 * 1e-6 - 0.5 * PI).sin();
    let aux = |n: u64| b.capacitance_f(&b.nominal_pose(angle(n))).expect("valid");
    let out = run(&a, config, 3000, angle, aux);
    let dirs: Vec<Direction> = events(&out).iter().map(|e| e.direction).collect();
    let want: Vec<Direction> = [Direction::Rising, Direction::Falling]
        .into_iter()
        .cycle()
        .take(6)
        .collect();
    assert_eq!(dirs, want);
    let turn = arc(a.peak_angle_rad - f64::to_radians(0.02));
    let out = run(&a, config, 3000, &turn, |n| {
        b.capacitance_f(&b.nominal_pose(turn(n))).expect("valid")
    });
    assert!(events(&out).is_empty(), "{out:?}");
}

#[test]
fn timing_error_shrinks_with_snr_and_is_deterministic() {
    let array = ElectrodeArray::default();
    let config = PeakDetectorConfig::default();
    let sc = SweepScenario {
        cycles: 10,
        ..SweepScenario::default()
    };
    let snrs = [f64::INFINITY, 1000.0, 100.0];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let rows = timing_error_vs_snr(&array, &config, &sc, &snrs, 2, &mut rng).expect("valid");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let again = timing_error_vs_snr(&array, &config, &sc, &snrs, 2, &mut rng).expect("valid");
    assert_eq!(rows, again, "same seed, same table");
    for r in &rows {
        assert_eq!(
            r.matched, r.true_crossings,
            "SNR {}: all crossings found",
            r.snr
        );
        assert_eq!(r.wrong_direction, 0);
    }
    // Noiseless: sub-tick fit error from the residual asymmetry (≈ 0.1 tick
    // measured); SNR 1000: LS vertex noise ≈ 0.3 tick measured over 400
    // crossings. Bounds at ~3×, and the error must grow as SNR falls.
    assert!(rows[0].max_abs_error_ticks < 0.5, "{:?}", rows[0]);
    assert!(rows[1].rms_error_ticks < 1.0, "{:?}", rows[1]);
    assert!(rows[2].rms_error_ticks > rows[1].rms_error_ticks);
}

/// The cubic vertex fit leaves a deterministic timing error from the `τ⁵`
/// part of `c(τ)` (module docs of `peak`, step 3), of opposite sign rising
/// and falling: a level bias. The quintic absorbs it. Noiseless sweeps at
/// both arrays of the paper's pair (0.2° and 0.65°): the quintic's RMS error must be
/// below 0.03 ticks and at most a fifth of the cubic's (0.166 → 0.006 and
/// 0.065 → 0.005 ticks measured by the `peak_timing` example).
#[test]
fn quintic_fit_removes_the_cubic_level_bias() {
    let sc = SweepScenario {
        cycles: 10,
        ..SweepScenario::default()
    };
    for array in ElectrodeArray::paper_pair() {
        let peak_deg = array.peak_angle_rad.to_degrees();
        let rms = |degree: usize| {
            let config = PeakDetectorConfig {
                fit_degree: degree,
                ..PeakDetectorConfig::default()
            };
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let rows = timing_error_vs_snr(&array, &config, &sc, &[f64::INFINITY], 1, &mut rng)
                .expect("valid");
            assert_eq!(rows[0].matched, rows[0].true_crossings, "{:?}", rows[0]);
            rows[0].rms_error_ticks
        };
        let (cubic, quintic) = (rms(3), rms(5));
        assert!(
            quintic < 0.03 && quintic * 5.0 < cubic,
            "peak at {peak_deg}°: cubic {cubic} ticks, quintic {quintic} ticks"
        );
    }
}

/// The stated vertex std (`peak_time_std_ticks`, the fit's linearised
/// covariance with the residual noise) matches the Monte-Carlo spread of the
/// vertex times: at SNR 3000 and 1000, both arrays, the (default) quintic
/// fit, the RMS stated std is within 0.8–1.25× the RMS timing error over 400
/// events (the RMS's own relative standard error is ≈ 3.5 %; the example
/// `peak_timing` prints both columns from SNR 10 000 to 10). It states the
/// noise only: the cubic's deterministic level shift (0.166 ticks at 0.2°,
/// above) is not in it (at SNR 3000 the cubic states 0.108 against an RMS
/// of 0.191 ticks).
#[test]
fn the_stated_vertex_std_matches_the_timing_spread() {
    let sc = SweepScenario::default();
    let config = PeakDetectorConfig::default();
    assert_eq!(config.fit_degree, 5, "the default is the quintic");
    for array in ElectrodeArray::paper_pair() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let rows = timing_error_vs_snr(&array, &config, &sc, &[3000.0, 1000.0], 10, &mut rng)
            .expect("valid");
        for r in rows {
            assert!(r.matched >= 390, "{r:?}");
            let ratio = r.rms_stated_std_ticks / r.rms_error_ticks;
            assert!(
                (0.8..=1.25).contains(&ratio),
                "θp {}°, SNR {}: stated {} vs RMS {} ticks",
                array.peak_angle_rad.to_degrees(),
                r.snr,
                r.rms_stated_std_ticks,
                r.rms_error_ticks
            );
        }
    }
}

#[test]
fn config_validation_and_reset() {
    let ok = PeakDetectorConfig::default();
    assert!(ok.validate().is_ok());
    for bad in [
        PeakDetectorConfig {
            smoothing_ticks: 4,
            ..ok
        },
        PeakDetectorConfig {
            smoothing_ticks: 0,
            ..ok
        },
        PeakDetectorConfig {
            hysteresis_f: 0.0,
            ..ok
        },
        PeakDetectorConfig {
            fit_half_width_ticks: 0,
            ..ok
        },
        PeakDetectorConfig {
            fit_degree: 4,
            ..ok
        },
        PeakDetectorConfig {
            min_aux_change: f64::NAN,
            ..ok
        },
        PeakDetectorConfig {
            history_capacity_ticks: 10,
            ..ok
        },
    ] {
        assert!(bad.validate().is_err(), "{bad:?}");
    }
    assert!(PeakDetector::new(0, f64::NAN, ok).is_err());
    // A gap in the tick sequence re-arms the detector: a peak straddling it
    // yields nothing.
    let array = ElectrodeArray::default();
    let sc = SweepScenario::default();
    let w = TAU * sc.frequency_hz;
    let angle = |n: u64| sc.centre_rad + sc.amplitude_rad * (w * n as f64 * 1e-6 - 0.5 * PI).sin();
    let t_cross = sweep_crossings(&sc, array.peak_angle_rad, 1e-3)[0].0 / 1e-6;
    // The control: the same sweep without the gap reports that crossing
    // (so the check below cannot pass on a detector that reports nothing).
    let mut det = PeakDetector::new(0, array.peak_angle_rad, ok).expect("valid");
    let mut out = Vec::new();
    for n in 0..1000_u64 {
        let c = array
            .capacitance_f(&array.nominal_pose(angle(n)))
            .expect("valid");
        det.observe(n, c, angle(n), &mut out);
    }
    assert!(
        events(&out)
            .iter()
            .any(|e| (e.peak_time_ticks - t_cross).abs() < 1.0),
        "without the gap the crossing at {t_cross} is reported: {out:?}"
    );
    let mut det = PeakDetector::new(0, array.peak_angle_rad, ok).expect("valid");
    let mut out = Vec::new();
    for n in 0..1000_u64 {
        if (n as f64 - t_cross).abs() < 3.0 {
            continue;
        }
        let c = array
            .capacitance_f(&array.nominal_pose(angle(n)))
            .expect("valid");
        det.observe(n, c, angle(n), &mut out);
    }
    assert!(
        events(&out)
            .iter()
            .all(|e| (e.peak_time_ticks - t_cross).abs() > 100.0),
        "the straddled crossing at {t_cross} must not be reported: {out:?}"
    );
}
