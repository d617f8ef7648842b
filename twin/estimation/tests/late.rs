//! Late threshold events: delivering an event after its period was processed
//! (roll back, re-run) must give exactly the estimates of delivering it on
//! time — the same arithmetic in the same order, so bit for bit.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{LEVELS, model, row};
use nalgebra::SVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use twin_estimation::kalman::Gaussian;
use twin_estimation::late::LateEventFilter;
use twin_estimation::threshold::{NodeKind, ThresholdKalman, ThresholdUpdate};

const N: u32 = 20;
const Q: f64 = 1e-4;

fn initial() -> Gaussian<2> {
    Gaussian {
        x: SVector::<f64, 2>::new(0.0, 0.0),
        p: nalgebra::Matrix2::new(1e-5, 0.0, 0.0, 1.0),
    }
}

fn filter(update: ThresholdUpdate) -> ThresholdKalman<2, 1> {
    ThresholdKalman::new(common::config(Q, N, row(1.0, 0.0), update), initial(), 0).unwrap()
}

#[test]
fn late_event_equals_on_time_event_bit_for_bit() {
    for (seed, update, delay) in [
        (41, ThresholdUpdate::Perfect, 1usize),
        (42, ThresholdUpdate::TimingAware, 3),
        (43, ThresholdUpdate::Perfect, 7),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let periods = common::simulate(
            &mut rng,
            &model(Q),
            N,
            &row(1.0, 0.0),
            &LEVELS,
            200,
            initial().x,
            common::drive_v,
        );
        let total_events: usize = periods.iter().map(|p| p.events.len()).sum();
        assert!(
            total_events >= 10,
            "the run must contain events: {total_events}"
        );

        let mut on_time = LateEventFilter::new(filter(update), 16).unwrap();
        let mut late = LateEventFilter::new(filter(update), 16).unwrap();
        let mut pending = Vec::new();
        for (k, p) in periods.iter().enumerate() {
            let u = SVector::<f64, 1>::new(p.u);
            on_time.step(&u, &p.events, p.y).unwrap();
            late.step(&u, &[], p.y).unwrap();
            pending.extend(p.events.iter().map(|e| (k + delay, *e)));
            // Deliver every event `delay` periods after its own period.
            while let Some(&(due, e)) = pending.first() {
                if due > k {
                    break;
                }
                late.late_event(e).unwrap();
                pending.remove(0);
            }
        }
        for (due, e) in pending.drain(..) {
            assert!(due >= periods.len(), "undelivered event {e:?}");
            late.late_event(e).unwrap();
        }
        assert!(
            late.rollbacks() as usize >= total_events,
            "every late event rolls back"
        );
        let (a, b) = (on_time.nodes(), late.nodes());
        assert_eq!(a.len(), b.len(), "{update:?}: node counts differ");
        assert_eq!(
            a.iter().filter(|n| n.kind != NodeKind::Sample).count(),
            total_events,
            "no event dropped"
        );
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert_eq!(
                x, y,
                "{update:?}, delay {delay}: node {i} differs between on-time and late delivery"
            );
        }
    }
}

#[test]
fn events_older_than_the_horizon_or_in_the_future_are_errors() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let periods = common::simulate(
        &mut rng,
        &model(Q),
        N,
        &row(1.0, 0.0),
        &LEVELS,
        60,
        initial().x,
        common::drive_v,
    );
    let mut f = LateEventFilter::new(filter(ThresholdUpdate::Perfect), 4).unwrap();
    for p in &periods {
        f.step(&SVector::<f64, 1>::new(p.u), &[], p.y).unwrap();
    }
    let e = periods
        .iter()
        .flat_map(|p| p.events.iter())
        .next()
        .copied()
        .expect("an event");
    // 60 periods have passed; the horizon keeps 4: the first event is too old.
    assert!(
        f.late_event(e).is_err(),
        "an event older than the horizon must be an error, not dropped silently"
    );
    let mut future = e;
    future.tick = 60 * u64::from(N) + 1;
    assert!(
        f.late_event(future).is_err(),
        "an event after the last processed period is an error"
    );
    assert!(LateEventFilter::new(filter(ThresholdUpdate::Perfect), 0).is_err());
}

/// A late event inserted among the events its period already has: before,
/// between and after them in time, it takes its place in time order, and the
/// nodes are those of delivering all of them on time.
#[test]
fn a_late_event_takes_its_place_among_on_time_ones() {
    let ev = |tick: u64, level: f64| twin_estimation::ThresholdEvent {
        tick,
        sensor: 0,
        level,
        direction: 1,
    };
    // Period 2 spans ticks (40, 60]; the on-time events at 45 and 55.
    let on_time_events = [ev(45, 1e-4), ev(55, 2e-4)];
    for late_tick in [42, 50, 58] {
        let late_event = ev(late_tick, 1.5e-4);
        let mut all: Vec<_> = on_time_events.iter().copied().chain([late_event]).collect();
        all.sort_by_key(|e| e.tick);
        let mut a = LateEventFilter::new(filter(ThresholdUpdate::TimingAware), 4).unwrap();
        let mut b = LateEventFilter::new(filter(ThresholdUpdate::TimingAware), 4).unwrap();
        for k in 0..4 {
            let u = SVector::<f64, 1>::new(6.3);
            let (ea, eb): (&[_], &[_]) = if k == 2 {
                (&all, &on_time_events)
            } else {
                (&[], &[])
            };
            a.step(&u, ea, 1e-4).unwrap();
            b.step(&u, eb, 1e-4).unwrap();
        }
        b.late_event(late_event).unwrap();
        assert_eq!(a.nodes(), b.nodes(), "late event at tick {late_tick}");
        let ticks: Vec<u64> = b.nodes().iter().map(|n| n.tick).collect();
        assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ticks:?}");
    }
}
