//! The gain-augmented filter: with two thresholds the analog sensor's gain
//! and offset are estimated online (to 0.2 % where the analog sensor is off
//! by 1 %), and thresholds make the gain better determined than the model
//! alone does.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{LEVELS, R_ANALOG, model, row};
use nalgebra::{SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use twin_estimation::augmented::{AugmentedConfig, AugmentedKalman, NA};
use twin_estimation::kalman::Gaussian;
use twin_estimation::threshold::{ThresholdEvent, ThresholdKalman, ThresholdUpdate};

const N: u32 = 20;
const Q: f64 = 1e-4;
const GAMMA: f64 = 1.01;
const BETA_RAD: f64 = 2e-4;

/// A simulated record of `periods` slow periods (seed `seed`) and the two
/// filters on it: the gain-augmented one (its gain and offset prior std
/// `gain_prior`, zero walks) and the 2-state `ThresholdKalman`, started
/// alike.
fn setup(
    update: ThresholdUpdate,
    seed: u64,
    periods: usize,
    gain_prior: (f64, f64),
) -> (Vec<common::Period>, AugmentedKalman, ThresholdKalman<2, 1>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x0 = SVector::<f64, 2>::new(8e-3, 0.0);
    let record = common::simulate(
        &mut rng,
        &model(Q),
        N,
        &row(1.0, 0.0),
        &LEVELS,
        periods,
        x0,
        common::drive_v,
    );
    let cfg = AugmentedConfig {
        axis: model(Q),
        gain_walk_psd_per_s: 0.0,
        offset_walk_psd_rad2_per_s: 0.0,
        tick_s: common::TS / f64::from(N),
        ticks_per_sample: N,
        r_analog: R_ANALOG,
        update,
    };
    let mut p0 = SMatrix::<f64, NA, NA>::zeros();
    p0[(0, 0)] = 4e-6;
    p0[(1, 1)] = 400.0;
    p0[(2, 2)] = gain_prior.0 * gain_prior.0;
    p0[(3, 3)] = gain_prior.1 * gain_prior.1;
    let init = Gaussian {
        x: SVector::<f64, NA>::new(8e-3, 0.0, 1.0, 0.0),
        p: p0,
    };
    let aug = AugmentedKalman::new(cfg, init, 0).unwrap();
    let plain = ThresholdKalman::new(
        common::config(Q, N, row(1.0, 0.0), update),
        Gaussian {
            x: x0,
            p: nalgebra::Matrix2::new(4e-6, 0.0, 0.0, 400.0),
        },
        0,
    )
    .unwrap();
    (record, aug, plain)
}

fn run(update: ThresholdUpdate, seed: u64) -> (Gaussian<NA>, f64, f64) {
    let (periods, mut aug, mut plain) = setup(update, seed, 1200, (0.05, 1e-3));
    let (mut na, mut np) = (Vec::new(), Vec::new());
    let (mut ea, mut ep, mut n) = (0.0, 0.0, 0.0);
    for (k, p) in periods.iter().enumerate() {
        // The real sensor: gain GAMMA and offset BETA_RAD, the same noise.
        let y = GAMMA * p.truth_sample[0] + BETA_RAD + (p.y - p.truth_sample[0]);
        aug.step(p.u, &p.events, y, &mut na).unwrap();
        plain
            .step(&SVector::<f64, 1>::new(p.u), &p.events, y, &mut np)
            .unwrap();
        if k >= periods.len() / 2 {
            let v = p.truth_sample[1];
            ea += (aug.posterior().0.x[1] - v).powi(2);
            ep += (plain.posterior().0.x[1] - v).powi(2);
            n += 1.0;
        }
    }
    (*aug.posterior().0, ea / n, ep / n)
}

#[test]
fn two_thresholds_make_the_analog_gain_observable() {
    let (g, mse_aug, mse_plain) = run(ThresholdUpdate::Perfect, 77);
    let (gamma, s_gamma) = (g.x[2], g.p[(2, 2)].sqrt());
    let (beta, s_beta) = (g.x[3], g.p[(3, 3)].sqrt());
    assert!(
        (gamma - GAMMA).abs() < 4.0 * s_gamma && (gamma - GAMMA).abs() < 2e-3,
        "gain {gamma} ± {s_gamma} should recover {GAMMA} (the 1 % error) to better than 0.2 %"
    );
    assert!(
        (beta - BETA_RAD).abs() < 4.0 * s_beta.max(1e-6),
        "offset {beta} ± {s_beta} should recover {BETA_RAD}"
    );
    // The rate MSE here is dominated by the process noise (Q = 1e-4 V²·s); the
    // gain correction must at least not make it worse.
    assert!(
        mse_aug < 1.05 * mse_plain,
        "augmented rate MSE {mse_aug:e} vs the nominal-gain filter's {mse_plain:e}"
    );
    // Thresholds shrink the gain's uncertainty beyond what the model alone gives.
    let (g_none, _, _) = run(ThresholdUpdate::None, 77);
    assert!(
        g.p[(2, 2)] < g_none.p[(2, 2)],
        "σ_γ with thresholds {} should be below σ_γ without {}",
        g.p[(2, 2)].sqrt(),
        g_none.p[(2, 2)].sqrt()
    );
}

/// Late events (capacitive peak detection) through the generic
/// `LateEventFilter`: delivering every event 5 periods late must give the
/// on-time augmented estimates bit for bit, with no event dropped.
#[test]
fn augmented_late_events_equal_on_time_bit_for_bit() {
    use twin_estimation::late::LateEventFilter;
    use twin_estimation::threshold::NodeKind;
    let mut rng = ChaCha8Rng::seed_from_u64(91);
    let x0 = SVector::<f64, 2>::new(8e-3, 0.0);
    let periods = common::simulate(
        &mut rng,
        &model(Q),
        N,
        &row(1.0, 0.0),
        &LEVELS,
        300,
        x0,
        common::drive_v,
    );
    let total: usize = periods.iter().map(|p| p.events.len()).sum();
    assert!(total >= 10, "the run must contain events: {total}");
    for update in [ThresholdUpdate::Perfect, ThresholdUpdate::TimingAware] {
        let make = || {
            let cfg = AugmentedConfig {
                axis: model(Q),
                gain_walk_psd_per_s: 1e-6,
                offset_walk_psd_rad2_per_s: 1e-12,
                tick_s: common::TS / f64::from(N),
                ticks_per_sample: N,
                r_analog: R_ANALOG,
                update,
            };
            let mut p0 = SMatrix::<f64, NA, NA>::zeros();
            p0[(0, 0)] = 4e-6;
            p0[(1, 1)] = 400.0;
            p0[(2, 2)] = 0.05 * 0.05;
            p0[(3, 3)] = 1e-3 * 1e-3;
            let init = Gaussian {
                x: SVector::<f64, NA>::new(8e-3, 0.0, 1.0, 0.0),
                p: p0,
            };
            LateEventFilter::new(AugmentedKalman::new(cfg, init, 0).unwrap(), 16).unwrap()
        };
        let (mut on_time, mut late) = (make(), make());
        let mut pending = Vec::new();
        for (k, p) in periods.iter().enumerate() {
            let u = SVector::<f64, 1>::new(p.u);
            let y = GAMMA * p.truth_sample[0] + BETA_RAD + (p.y - p.truth_sample[0]);
            on_time.step(&u, &p.events, y).unwrap();
            late.step(&u, &[], y).unwrap();
            pending.extend(p.events.iter().map(|e| (k + 5, *e)));
            while let Some(&(due, e)) = pending.first() {
                if due > k {
                    break;
                }
                late.late_event(e).unwrap();
                pending.remove(0);
            }
        }
        for (_, e) in pending.drain(..) {
            late.late_event(e).unwrap();
        }
        let (a, b) = (on_time.nodes(), late.nodes());
        assert_eq!(a.len(), b.len(), "{update:?}: node counts differ");
        assert_eq!(
            b.iter().filter(|n| n.kind != NodeKind::Sample).count(),
            total,
            "no event dropped"
        );
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert_eq!(x, y, "{update:?}: node {i} differs (late vs on time)");
        }
        assert_eq!(on_time.filter().posterior(), late.filter().posterior());
    }
}

/// With the gain and offset known exactly (their variance and walks zero, the
/// sensor exactly `y = θ + v`), the augmented filter is the 2-state filter:
/// its angle and rate posterior equal `ThresholdKalman`'s (a separate
/// implementation) at every period, for every update model, the
/// timing-aware one's `R = (θ̇ T_t)²/12` included.
#[test]
fn with_the_gain_known_it_is_the_two_state_filter() {
    for update in [
        ThresholdUpdate::None,
        ThresholdUpdate::Perfect,
        ThresholdUpdate::TimingAware,
    ] {
        let (periods, mut aug, mut plain) = setup(update, 5, 1200, (0.0, 0.0));
        let (mut na, mut np) = (Vec::new(), Vec::new());
        let mut events = 0;
        for p in &periods {
            events += p.events.len();
            aug.step(p.u, &p.events, p.y, &mut na).unwrap();
            plain
                .step(&SVector::<f64, 1>::new(p.u), &p.events, p.y, &mut np)
                .unwrap();
            let (a, b) = (aug.posterior().0, plain.posterior().0);
            for i in 0..2 {
                let scale = b.x[i].abs().max(if i == 0 { 1e-6 } else { 1e-3 });
                assert!(
                    (a.x[i] - b.x[i]).abs() < 1e-9 * scale,
                    "{update:?} x[{i}]: {} vs {}",
                    a.x[i],
                    b.x[i]
                );
                assert!(
                    (a.p[(i, i)] - b.p[(i, i)]).abs() <= 1e-9 * b.p[(i, i)],
                    "{update:?} P[{i}][{i}]: {} vs {}",
                    a.p[(i, i)],
                    b.p[(i, i)]
                );
            }
        }
        assert!(events > 100, "{update:?}: {events} events");
    }
}

/// The event gate of the gain-augmented filter: a spurious pulse (a level
/// "crossed" far from the estimate) is skipped with the gate, taken without
/// it; a consistent event passes the gate; a bad gate is an error.
#[test]
fn the_augmented_filter_gates_a_spurious_pulse() {
    let (record, aug, _) = setup(ThresholdUpdate::TimingAware, 17, 40, (0.05, 1e-3));
    let mut gated = aug.clone();
    gated.set_event_gate(16.0).unwrap();
    assert!(gated.set_event_gate(f64::NAN).is_err());
    assert!(gated.set_event_gate(0.0).is_err());
    let (mut a, mut b) = (aug, gated);
    let (mut na, mut nb) = (Vec::new(), Vec::new());
    for p in &record[..20] {
        a.step(p.u, &p.events, p.y, &mut na).unwrap();
        b.step(p.u, &p.events, p.y, &mut nb).unwrap();
    }
    // The consistent events of the record passed the gate.
    assert_eq!(na.len(), nb.len());
    let (_, tick) = a.posterior();
    let spurious = ThresholdEvent {
        tick: tick + 5,
        sensor: 1,
        level: 0.5,
        direction: 1,
    };
    let p = &record[20];
    a.step(p.u, &[spurious], p.y, &mut na).unwrap();
    b.step(p.u, &[spurious], p.y, &mut nb).unwrap();
    assert_eq!(na.len(), nb.len() + 1, "the gate skips the spurious pulse");
}
