//! The hand-written 2-state step (`two_state`) against the generic
//! `kalman::predict` + `kalman::update` (Joseph form) on the same simulated
//! axis: the two are the same filter in exact arithmetic, so over a long run
//! their states must agree to rounding, and the short-form covariance must
//! stay positive semi-definite. Also its input checks.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::{R_ANALOG, TS, V2, drive_v, model, row, simulate};
use nalgebra::Matrix2;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use twin_estimation::EstimationError;
use twin_estimation::discretise::discretise;
use twin_estimation::kalman::{self, Gaussian};
use twin_estimation::two_state::{Measurement2, Model2, State2, predict, step, update};

const Q: f64 = 1e-4;

fn initial() -> Gaussian<2> {
    Gaussian {
        x: V2::new(6.3 * common::GAIN_RAD_PER_V, 0.0),
        p: Matrix2::new(1e-4, 0.0, 0.0, 3600.0),
    }
}

/// Largest relative difference of the five numbers, each relative to the
/// scale of its own quantity over the run (`scale`).
fn rel(a: &State2, b: &State2, scale: &[f64; 5]) -> f64 {
    let d = [
        a.x0 - b.x0,
        a.x1 - b.x1,
        a.p00 - b.p00,
        a.p01 - b.p01,
        a.p11 - b.p11,
    ];
    d.iter()
        .zip(scale)
        .map(|(d, s)| d.abs() / s)
        .fold(0.0, f64::max)
}

#[test]
fn the_hand_written_step_is_the_generic_filter_to_rounding() {
    let m = model(Q);
    let d = discretise(&m, TS).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    let x0 = V2::new(6.3 * common::GAIN_RAD_PER_V, 0.0);
    let periods = simulate(&mut rng, &m, 20, &row(1.0, 0.0), &[], 20_000, x0, drive_v);
    for (c, r) in [(row(1.0, 0.0), R_ANALOG), (row(1.0, 2e-6), 4.0 * R_ANALOG)] {
        let (m2, c2) = (Model2::new(&d).unwrap(), Measurement2::new(&c, r).unwrap());
        let mut generic = initial();
        let mut fast = State2::from_gaussian(&generic);
        // The scale of each quantity: its largest magnitude in the run.
        let mut scale = [0.0f64; 5];
        let mut worst = 0.0f64;
        for (i, p) in periods.iter().enumerate() {
            let prior = kalman::predict(&generic, &d, &[p.u].into());
            let (post, innov) = kalman::update(&prior, &c, p.y, r, "test").unwrap();
            generic = post;
            let fi = step(&mut fast, &m2, p.u, &c2, p.y).unwrap();
            let g = State2::from_gaussian(&generic);
            for (s, v) in scale.iter_mut().zip([g.x0, g.x1, g.p00, g.p01, g.p11]) {
                *s = s.max(v.abs());
            }
            // After the initial transient (the covariance falls by ~10 orders
            // in the first steps), compare every step.
            if i >= 10 {
                worst = worst.max(rel(&fast, &g, &scale));
            }
            let (ri, vi) = (fi.residual - innov.residual, fi.variance - innov.variance);
            assert!(
                ri.abs() <= 1e-9 * innov.variance.sqrt(),
                "step {i}: residual {ri}"
            );
            assert!(
                vi.abs() <= 1e-12 * innov.variance,
                "step {i}: variance {vi}"
            );
            // The short form stays a covariance.
            assert!(fast.p00 >= 0.0 && fast.p11 >= 0.0, "step {i}: {fast:?}");
            assert!(
                fast.p01 * fast.p01 <= fast.p00 * fast.p11 * (1.0 + 1e-9),
                "step {i}"
            );
        }
        eprintln!(
            "C = [{}, {}]: worst relative difference {worst:e} over 20,000 steps",
            c[(0, 0)],
            c[(0, 1)]
        );
        assert!(worst < 1e-10, "{worst:e}");
    }
}

#[test]
fn the_perfect_update_pins_the_measured_combination() {
    // R = 0: after the update C x = y exactly and C P C' = 0 (eqs. 13–14).
    let d = discretise(&model(Q), TS).unwrap();
    let m2 = Model2::new(&d).unwrap();
    let c = Measurement2::new(&row(1.0, 0.0), 0.0).unwrap();
    let mut s = State2::from_gaussian(&initial());
    predict(&mut s, &m2, 6.0);
    let y = s.x0 + 1e-4;
    let prior = s;
    update(&mut s, &c, y).unwrap();
    assert_eq!(s.x0, y);
    assert_eq!(s.p00, 0.0);
    assert!(s.p01.abs() <= 1e-12 * (prior.p01.abs() + prior.p00.sqrt()));
    // A second perfect update of the same combination has no variance left.
    let before = s;
    match update(&mut s, &c, y) {
        Err(EstimationError::SingularInnovation { .. }) => {}
        other => panic!("expected a singular innovation, got {other:?}"),
    }
    assert_eq!(s, before, "a rejected update changed the state");
}

#[test]
fn non_finite_inputs_are_typed_errors_and_leave_the_state() {
    let d = discretise(&model(Q), TS).unwrap();
    let m2 = Model2::new(&d).unwrap();
    let c = Measurement2::new(&row(1.0, 0.0), R_ANALOG).unwrap();
    let s0 = State2::from_gaussian(&initial());
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut s = s0;
        assert!(matches!(
            step(&mut s, &m2, bad, &c, 0.0),
            Err(EstimationError::NonFinite { .. })
        ));
        assert!(matches!(
            step(&mut s, &m2, 6.0, &c, bad),
            Err(EstimationError::NonFinite { .. })
        ));
        assert_eq!(s, s0);
        assert!(matches!(
            update(&mut s, &c, bad),
            Err(EstimationError::NonFinite { .. })
        ));
        assert_eq!(s, s0);
        assert!(Measurement2::new(&row(bad, 0.0), R_ANALOG).is_err());
        assert!(Measurement2::new(&row(1.0, 0.0), bad).is_err());
        let mut bad_d = d;
        bad_d.q[(1, 1)] = bad;
        assert!(Model2::new(&bad_d).is_err());
    }
    assert!(matches!(
        Measurement2::new(&row(1.0, 0.0), -1.0),
        Err(EstimationError::InvalidParameter { .. })
    ));
    // The round trip through a Gaussian is exact.
    assert_eq!(State2::from_gaussian(&s0.to_gaussian()), s0);
}
