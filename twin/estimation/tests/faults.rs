//! A faulty threshold sensor (issue 16): pulses dropped, doubled (the same
//! event twice at its tick) and spurious (a level "crossed" at a random tick).
//! Without the event gate a doubled pulse under the perfect update is a
//! singular innovation (an abort); with the gate
//! ([`ThresholdKalman::set_event_gate`]) every fault is survived, and the
//! rate estimate stays better than the analog-only filter's (strategy 1, the
//! independent reference: thresholds that are mostly right must still help),
//! while without the gate spurious pulses abort the run or cost more.
//! The table it prints: `cargo test --release -p twin-estimation --test
//! faults -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{LEVELS, Period, model, row};
use nalgebra::SVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use twin_estimation::EstimationError;
use twin_estimation::kalman::Gaussian;
use twin_estimation::threshold::{ThresholdEvent, ThresholdKalman, ThresholdUpdate};

const N: u32 = 20;
const Q: f64 = 1e-4;
const PERIODS: usize = 3000;
/// χ²(1) at 1 − 6e-5 (4σ): a consistent event is gated once in ~16 000.
const GATE_NIS: f64 = 16.0;

#[derive(Debug, Clone, Copy)]
struct Faults {
    drop: f64,
    double: f64,
    /// Spurious pulses per period.
    spurious: f64,
}

/// The periods' events through a faulty sensor (seeded).
fn faulty(periods: &[Period], f: Faults, seed: u64) -> Vec<Vec<ThresholdEvent>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    periods
        .iter()
        .enumerate()
        .map(|(p, per)| {
            let mut out = Vec::new();
            for e in &per.events {
                let u: f64 = rng.random();
                let copies = if u < f.drop {
                    0
                } else if u < f.drop + f.double {
                    2
                } else {
                    1
                };
                out.extend(std::iter::repeat_n(*e, copies));
            }
            if rng.random_bool(f.spurious) {
                let tick = p as u64 * u64::from(N) + rng.random_range(1..=u64::from(N));
                let sensor = rng.random_range(0..LEVELS.len());
                out.push(ThresholdEvent {
                    tick,
                    sensor: sensor as u32,
                    level: LEVELS[sensor],
                    direction: if rng.random_bool(0.5) { 1 } else { -1 },
                });
                out.sort_by_key(|e| e.tick);
            }
            out
        })
        .collect()
}

/// RMS rate error of the posterior at the samples of the second half.
fn run(
    periods: &[Period],
    events: &[Vec<ThresholdEvent>],
    update: ThresholdUpdate,
    gate: Option<f64>,
) -> Result<f64, EstimationError> {
    let init = Gaussian {
        x: SVector::<f64, 2>::new(8e-3, 0.0),
        p: nalgebra::Matrix2::new(4e-6, 0.0, 0.0, 400.0),
    };
    let mut kf = ThresholdKalman::new(common::config(Q, N, row(1.0, 0.0), update), init, 0)?;
    if let Some(g) = gate {
        kf.set_event_gate(g)?;
    }
    let mut nodes = Vec::new();
    let (mut sum, mut n) = (0.0, 0u32);
    for (i, (p, ev)) in periods.iter().zip(events).enumerate() {
        kf.step(&SVector::<f64, 1>::new(p.u), ev, p.y, &mut nodes)?;
        if i >= periods.len() / 2 {
            let e = kf.posterior().0.x[1] - p.truth_sample[1];
            sum += e * e;
            n += 1;
        }
    }
    Ok((sum / f64::from(n)).sqrt())
}

fn periods(seed: u64) -> Vec<Period> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    common::simulate(
        &mut rng,
        &model(Q),
        N,
        &row(1.0, 0.0),
        &LEVELS,
        PERIODS,
        SVector::<f64, 2>::new(8e-3, 0.0),
        common::drive_v,
    )
}

#[test]
fn a_doubled_pulse_aborts_the_perfect_update_without_the_gate() {
    let ps = periods(160);
    let doubled = faulty(
        &ps,
        Faults {
            drop: 0.0,
            double: 0.2,
            spurious: 0.0,
        },
        1,
    );
    let r = run(&ps, &doubled, ThresholdUpdate::Perfect, None);
    assert!(
        matches!(r, Err(EstimationError::SingularInnovation { .. })),
        "{r:?}"
    );
    assert!(run(&ps, &doubled, ThresholdUpdate::Perfect, Some(GATE_NIS)).is_ok());
}

#[test]
fn with_the_gate_every_fault_is_survived_and_thresholds_still_help() {
    let ps = periods(161);
    let clean: Vec<Vec<ThresholdEvent>> = ps.iter().map(|p| p.events.clone()).collect();
    let analog_only = run(&ps, &clean, ThresholdUpdate::None, None).unwrap();
    eprintln!(
        "rate RMS error [rad/s], second half of {PERIODS} periods; analog only: {analog_only:.4}"
    );
    eprintln!("| update | drop | double | spurious/period | no gate | gate NIS {GATE_NIS} |");
    for update in [ThresholdUpdate::Perfect, ThresholdUpdate::TimingAware] {
        let base = run(&ps, &clean, update, Some(GATE_NIS)).unwrap();
        for (k, f) in [
            Faults {
                drop: 0.0,
                double: 0.0,
                spurious: 0.0,
            },
            Faults {
                drop: 0.1,
                double: 0.0,
                spurious: 0.0,
            },
            Faults {
                drop: 0.5,
                double: 0.0,
                spurious: 0.0,
            },
            Faults {
                drop: 0.0,
                double: 0.1,
                spurious: 0.0,
            },
            Faults {
                drop: 0.0,
                double: 0.0,
                spurious: 0.01,
            },
            Faults {
                drop: 0.0,
                double: 0.0,
                spurious: 0.05,
            },
            Faults {
                drop: 0.1,
                double: 0.1,
                spurious: 0.01,
            },
        ]
        .into_iter()
        .enumerate()
        {
            let ev = faulty(&ps, f, 100 + k as u64);
            let gated = run(&ps, &ev, update, Some(GATE_NIS)).unwrap();
            let open = run(&ps, &ev, update, None);
            eprintln!(
                "| {} | {} | {} | {} | {} | {gated:.4} |",
                update.name(),
                f.drop,
                f.double,
                f.spurious,
                open.as_ref()
                    .map_or_else(|e| format!("abort: {e}"), |v| format!("{v:.4}"))
            );
            assert!(
                gated < analog_only,
                "{update:?} {f:?}: gated {gated} vs analog only {analog_only}"
            );
            if f.spurious > 0.0 {
                // Without the gate, spurious pulses abort the run (one at the
                // tick of a true event) or cost more than the gated ones.
                assert!(
                    open.as_ref().map_or(true, |&o| o > gated),
                    "{update:?} {f:?}: no gate {open:?} vs gate {gated}"
                );
            }
        }
        assert!(base < analog_only);
    }
}
