//! Non-finite inputs (issue 16): every public estimation API answers a NaN or
//! an infinity in its input with a typed error (or, for the `Option`-valued
//! calibration helpers, `None`): no panic, no NaN passed on. A filter step
//! that rejects an input leaves the filter as it was, so the next good period
//! gives bit for bit what it gives on a filter that never saw the bad one.
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::f64::consts::PI;

use common::{LEVELS, R_ANALOG, TS, model, row};
use nalgebra::{Complex, SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use twin_estimation::augmented::{AugmentedConfig, AugmentedKalman, NA};
use twin_estimation::calibration::{least_squares_hac, two_point, weighted_line_fit};
use twin_estimation::control::Ilc;
use twin_estimation::discretise::{ContinuousModel, TickCache, discretise};
use twin_estimation::identify::{FrfPoint, circle_fit, free_decay, least_squares_frf, receptance};
use twin_estimation::interval::recursive::{RecursiveConfig, calibrate_recursive};
use twin_estimation::interval::{
    Crossing, Direction, GyroRecord, IntervalConfig, Lag, SamplingModel, calibrate_intervals,
};
use twin_estimation::kalman::Gaussian;
use twin_estimation::late::LateEventFilter;
use twin_estimation::multi::{AnalogRow, MultiRowConfig, MultiRowKalman, MultiRun, RowEvent};
use twin_estimation::smoother::{rts_smooth, rts_step, smoother_gain};
use twin_estimation::threshold::{Node, ThresholdEvent, ThresholdKalman, ThresholdUpdate};
use twin_estimation::{EstimationError, Result};

const N: u32 = 20;
const Q: f64 = 1e-4;
const BAD: [f64; 3] = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];

/// The error must be `NonFinite` naming `what`.
fn non_finite<T: std::fmt::Debug>(r: Result<T>, what: &str) {
    match r {
        Err(EstimationError::NonFinite { what: w }) => {
            assert!(w.contains(what), "error names `{w}`, expected `{what}`")
        }
        other => panic!("expected NonFinite({what}), got {other:?}"),
    }
}

/// The error must be a typed rejection of the input (`NonFinite` or
/// `InvalidParameter`), not a numerical failure further down.
fn rejected<T: std::fmt::Debug>(r: Result<T>, case: &str) {
    match r {
        Err(EstimationError::NonFinite { .. } | EstimationError::InvalidParameter { .. }) => {}
        other => panic!("{case}: expected a typed rejection, got {other:?}"),
    }
}

fn init2() -> Gaussian<2> {
    Gaussian {
        x: SVector::<f64, 2>::new(8e-3, 0.0),
        p: nalgebra::Matrix2::new(4e-6, 0.0, 0.0, 400.0),
    }
}

fn periods(seed: u64, count: usize) -> Vec<common::Period> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    common::simulate(
        &mut rng,
        &model(Q),
        N,
        &row(1.0, 0.0),
        &LEVELS,
        count,
        SVector::<f64, 2>::new(8e-3, 0.0),
        common::drive_v,
    )
}

fn threshold_filter(update: ThresholdUpdate) -> ThresholdKalman<2, 1> {
    ThresholdKalman::new(common::config(Q, N, row(1.0, 0.0), update), init2(), 0).unwrap()
}

/// The first period with an event, and its index.
fn with_event(ps: &[common::Period]) -> usize {
    ps.iter().position(|p| !p.events.is_empty()).unwrap()
}

#[test]
fn threshold_filter_rejects_non_finite_inputs_and_stays_unchanged() {
    let ps = periods(1, 200);
    let k = with_event(&ps);
    for update in ThresholdUpdate::ALL {
        for bad in BAD {
            let mut kf = threshold_filter(update);
            let mut reference = threshold_filter(update);
            let (mut nodes, mut ref_nodes) = (Vec::new(), Vec::new());
            for p in &ps[..k] {
                let u = SVector::<f64, 1>::new(p.u);
                kf.step(&u, &p.events, p.y, &mut nodes).unwrap();
                reference.step(&u, &p.events, p.y, &mut ref_nodes).unwrap();
            }
            let p = &ps[k];
            let u = SVector::<f64, 1>::new(p.u);
            non_finite(
                kf.step(&SVector::<f64, 1>::new(bad), &p.events, p.y, &mut nodes),
                "input u",
            );
            non_finite(kf.step(&u, &p.events, bad, &mut nodes), "analog sample");
            let mut events = p.events.clone();
            events[0].level = bad;
            non_finite(
                kf.step(&u, &events, p.y, &mut nodes),
                "threshold event level",
            );
            non_finite(
                kf.step_interval(&u, &p.events, bad, kf.posterior().1 + 7, &mut nodes),
                "analog sample",
            );
            assert_eq!(
                nodes.len(),
                ref_nodes.len(),
                "a rejected period adds no node"
            );
            for p in &ps[k..k + 20] {
                let u = SVector::<f64, 1>::new(p.u);
                kf.step(&u, &p.events, p.y, &mut nodes).unwrap();
                reference.step(&u, &p.events, p.y, &mut ref_nodes).unwrap();
            }
            assert_eq!(
                nodes, ref_nodes,
                "{update:?}, {bad}: the rejected inputs left a trace"
            );
        }
    }
}

#[test]
fn threshold_filter_rejects_a_non_finite_configuration_or_state() {
    for bad in BAD {
        let mut cfg = common::config(Q, N, row(1.0, 0.0), ThresholdUpdate::Perfect);
        cfg.c_analog[1] = bad;
        non_finite(ThresholdKalman::new(cfg, init2(), 0), "output rows");
        let mut cfg = common::config(Q, N, row(1.0, 0.0), ThresholdUpdate::Perfect);
        cfg.c_threshold[0] = bad;
        non_finite(ThresholdKalman::new(cfg, init2(), 0), "output rows");
        let mut cfg = common::config(Q, N, row(1.0, 0.0), ThresholdUpdate::Perfect);
        cfg.r_analog = bad;
        rejected(ThresholdKalman::new(cfg, init2(), 0), "r_analog");
        let mut cfg = common::config(Q, N, row(1.0, 0.0), ThresholdUpdate::Perfect);
        cfg.tick_s = bad;
        rejected(ThresholdKalman::new(cfg, init2(), 0), "tick_s");
        let mut cfg = common::config(Q, N, row(1.0, 0.0), ThresholdUpdate::Perfect);
        cfg.model.a[(1, 0)] = bad;
        non_finite(ThresholdKalman::new(cfg, init2(), 0), "continuous model");
        let mut g = init2();
        g.x[1] = bad;
        non_finite(
            ThresholdKalman::new(
                common::config(Q, N, row(1.0, 0.0), ThresholdUpdate::Perfect),
                g,
                0,
            ),
            "initial state",
        );
        // A non-finite state restored from outside is caught at the next step.
        let mut kf = threshold_filter(ThresholdUpdate::TimingAware);
        kf.restore(g, 0);
        let r = kf.step(&SVector::<f64, 1>::new(1.0), &[], 0.0, &mut Vec::new());
        assert!(
            matches!(
                r,
                Err(EstimationError::NonFinite { .. } | EstimationError::SingularInnovation { .. })
            ),
            "{r:?}"
        );
    }
}

fn augmented_cfg(update: ThresholdUpdate) -> AugmentedConfig {
    AugmentedConfig {
        axis: model(Q),
        gain_walk_psd_per_s: 1e-6,
        offset_walk_psd_rad2_per_s: 1e-12,
        tick_s: TS / f64::from(N),
        ticks_per_sample: N,
        r_analog: R_ANALOG,
        update,
    }
}

fn augmented_init() -> Gaussian<NA> {
    let mut p0 = SMatrix::<f64, NA, NA>::zeros();
    p0[(0, 0)] = 4e-6;
    p0[(1, 1)] = 400.0;
    p0[(2, 2)] = 0.05 * 0.05;
    p0[(3, 3)] = 1e-3 * 1e-3;
    Gaussian {
        x: SVector::<f64, NA>::new(8e-3, 0.0, 1.0, 0.0),
        p: p0,
    }
}

#[test]
fn augmented_filter_rejects_non_finite_inputs_and_stays_unchanged() {
    let ps = periods(2, 200);
    let k = with_event(&ps);
    for update in ThresholdUpdate::ALL {
        for bad in BAD {
            let mut kf = AugmentedKalman::new(augmented_cfg(update), augmented_init(), 0).unwrap();
            let mut nodes = Vec::new();
            for p in &ps[..k] {
                kf.step(p.u, &p.events, p.y, &mut nodes).unwrap();
            }
            let before = (*kf.posterior().0, kf.posterior().1, nodes.len());
            let p = &ps[k];
            non_finite(kf.step(bad, &p.events, p.y, &mut nodes), "input u");
            non_finite(kf.step(p.u, &p.events, bad, &mut nodes), "analog sample");
            let mut events = p.events.clone();
            events[0].level = bad;
            non_finite(
                kf.step(p.u, &events, p.y, &mut nodes),
                "threshold event level",
            );
            assert_eq!(before, (*kf.posterior().0, kf.posterior().1, nodes.len()));
            kf.step(p.u, &p.events, p.y, &mut nodes).unwrap();
            assert!(kf.posterior().0.x.iter().all(|v| v.is_finite()));
        }
        let mut cfg = augmented_cfg(update);
        cfg.gain_walk_psd_per_s = f64::NAN;
        rejected(AugmentedKalman::new(cfg, augmented_init(), 0), "gain walk");
        let mut cfg = augmented_cfg(update);
        cfg.offset_walk_psd_rad2_per_s = f64::INFINITY;
        rejected(
            AugmentedKalman::new(cfg, augmented_init(), 0),
            "offset walk",
        );
        let mut cfg = augmented_cfg(update);
        cfg.axis.b[1] = f64::NAN;
        non_finite(
            AugmentedKalman::new(cfg, augmented_init(), 0),
            "continuous model",
        );
        let mut g = augmented_init();
        g.p[(2, 2)] = f64::INFINITY;
        non_finite(
            AugmentedKalman::new(augmented_cfg(update), g, 0),
            "initial augmented state",
        );
    }
}

#[test]
fn late_event_filter_rejects_a_non_finite_event_without_storing_it() {
    let ps = periods(3, 200);
    let k = with_event(&ps);
    for bad in BAD {
        let mut late = LateEventFilter::new(threshold_filter(ThresholdUpdate::Perfect), 4).unwrap();
        let mut reference =
            LateEventFilter::new(threshold_filter(ThresholdUpdate::Perfect), 4).unwrap();
        for p in &ps[..=k] {
            let u = SVector::<f64, 1>::new(p.u);
            late.step(&u, &p.events, p.y).unwrap();
            reference.step(&u, &p.events, p.y).unwrap();
        }
        let e = ThresholdEvent {
            level: bad,
            ..ps[k].events[0]
        };
        non_finite(late.late_event(e), "threshold event level");
        let p = &ps[k + 1];
        non_finite(
            late.step(&SVector::<f64, 1>::new(bad), &p.events, p.y),
            "input u",
        );
        non_finite(
            late.step(&SVector::<f64, 1>::new(p.u), &p.events, bad),
            "analog sample",
        );
        // A later roll-back re-runs the stored periods: the rejected event
        // must not be among them.
        for p in &ps[k + 1..k + 4] {
            let u = SVector::<f64, 1>::new(p.u);
            late.step(&u, &p.events, p.y).unwrap();
            reference.step(&u, &p.events, p.y).unwrap();
        }
        let on_time = ps[k + 2].events.first().copied().unwrap_or(ThresholdEvent {
            tick: u64::from(N) * (k as u64 + 3) - 1,
            sensor: 0,
            level: LEVELS[0],
            direction: 1,
        });
        let moved = ThresholdEvent {
            tick: on_time.tick + 1,
            ..on_time
        };
        let a = late.late_event(moved);
        let b = reference.late_event(moved);
        assert_eq!(a.is_ok(), b.is_ok(), "{a:?} vs {b:?}");
        assert_eq!(late.nodes(), reference.nodes());
    }
}

fn multi_cfg(update: ThresholdUpdate) -> MultiRowConfig<2, 1> {
    let cfg = common::config(Q, N, row(1.0, 0.0), update);
    MultiRowConfig {
        model: cfg.model,
        tick_s: cfg.tick_s,
        ticks_per_sample: N,
        analog: vec![
            AnalogRow {
                c_analog: cfg.c_analog,
                r_analog: cfg.r_analog,
            },
            AnalogRow {
                c_analog: row(1.0, 0.0),
                r_analog: 4.0 * cfg.r_analog,
            },
        ],
        c_threshold: vec![cfg.c_threshold],
        update,
    }
}

#[test]
fn multi_row_filter_rejects_non_finite_inputs_and_stays_unchanged() {
    let ps = periods(4, 200);
    let k = with_event(&ps);
    let events_of = |p: &common::Period| -> Vec<RowEvent> {
        p.events
            .iter()
            .map(|&event| RowEvent { row: 0, event })
            .collect()
    };
    for update in ThresholdUpdate::ALL {
        for bad in BAD {
            let mut kf = MultiRowKalman::new(multi_cfg(update), init2(), 0).unwrap();
            let mut run = MultiRun::default();
            for p in &ps[..k] {
                kf.step(
                    &SVector::<f64, 1>::new(p.u),
                    &events_of(p),
                    &[p.y, p.y],
                    &mut run,
                )
                .unwrap();
            }
            let before = (*kf.posterior().0, kf.posterior().1, run.nodes().len());
            let p = &ps[k];
            let u = SVector::<f64, 1>::new(p.u);
            let ev = events_of(p);
            non_finite(
                kf.step(&SVector::<f64, 1>::new(bad), &ev, &[p.y, p.y], &mut run),
                "input u",
            );
            non_finite(kf.step(&u, &ev, &[p.y, bad], &mut run), "analog sample");
            let mut ev_bad = ev.clone();
            ev_bad[0].event.level = bad;
            non_finite(
                kf.step(&u, &ev_bad, &[p.y, p.y], &mut run),
                "threshold event level",
            );
            assert_eq!(
                before,
                (*kf.posterior().0, kf.posterior().1, run.nodes().len())
            );
        }
        let mut cfg = multi_cfg(update);
        cfg.analog[1].c_analog[0] = f64::NAN;
        non_finite(MultiRowKalman::new(cfg, init2(), 0), "output rows");
        let mut cfg = multi_cfg(update);
        cfg.c_threshold[0][1] = f64::INFINITY;
        non_finite(MultiRowKalman::new(cfg, init2(), 0), "output rows");
        let mut cfg = multi_cfg(update);
        cfg.analog[0].r_analog = f64::NAN;
        rejected(MultiRowKalman::new(cfg, init2(), 0), "r_analog");
    }
}

fn filtered_nodes() -> (Vec<Node<2>>, TickCache<2, 1>) {
    let mut kf = threshold_filter(ThresholdUpdate::Perfect);
    let mut nodes = Vec::new();
    for p in &periods(5, 60) {
        kf.step(&SVector::<f64, 1>::new(p.u), &p.events, p.y, &mut nodes)
            .unwrap();
    }
    (nodes, kf.cache().clone())
}

#[test]
fn smoother_rejects_non_finite_nodes() {
    let (nodes, cache) = filtered_nodes();
    assert!(rts_smooth(&nodes, &cache).is_ok());
    for bad in BAD {
        for (field, k) in [("posterior x", 10), ("prior p", 30), ("posterior p", 59)] {
            let mut n = nodes.clone();
            match field {
                "posterior x" => n[k].posterior.x[1] = bad,
                "prior p" => n[k].prior.p[(0, 1)] = bad,
                _ => n[k].posterior.p[(1, 1)] = bad,
            }
            non_finite(rts_smooth(&n, &cache), "");
        }
        let (z, a, p) = (
            nodes[3].posterior.p,
            cache.get(5).unwrap().a,
            nodes[4].prior.p,
        );
        let mut a_bad = a;
        a_bad[(0, 1)] = bad;
        non_finite(smoother_gain(&z, &a_bad, &p), "smoother gain inputs");
        let mut p_bad = p;
        p_bad[(1, 1)] = bad;
        non_finite(smoother_gain(&z, &a, &p_bad), "smoother gain inputs");
        let mut next = nodes[4].posterior;
        next.x[0] = bad;
        non_finite(
            rts_step(&nodes[3].posterior, &a, &nodes[4].prior, &next),
            "",
        );
    }
}

#[test]
fn discretisation_rejects_non_finite_models_and_intervals() {
    for bad in BAD {
        rejected(
            ContinuousModel::second_order(bad, 0.05, 1e-3, 1e-4),
            "natural_freq_hz",
        );
        rejected(
            ContinuousModel::second_order(1200.0, bad, 1e-3, 1e-4),
            "damping_ratio",
        );
        rejected(
            ContinuousModel::second_order(1200.0, 0.05, bad, 1e-4),
            "gain",
        );
        rejected(
            ContinuousModel::second_order(1200.0, 0.05, 1e-3, bad),
            "noise psd",
        );
        rejected(discretise(&model(Q), bad), "dt_s");
        rejected(TickCache::new(&model(Q), bad, 4), "tick_s");
        for dt_s in [0.0, 1e-6] {
            let mut m = model(Q);
            m.q_psd[(1, 1)] = bad;
            non_finite(discretise(&m, dt_s), "continuous model");
        }
    }
}

#[test]
fn calibration_helpers_give_a_typed_error_for_non_finite_values() {
    let nf = |r: Result<()>| matches!(r, Err(EstimationError::NonFinite { .. }));
    assert!(two_point(1.5, 1.2, 2.0, -1.0).is_ok());
    let good: Vec<(f64, f64, f64)> = (0..8)
        .map(|i| {
            let w = f64::from(i) - 3.5;
            (w, 1.35 + 0.091 * w, 1.0)
        })
        .collect();
    assert!(weighted_line_fit(&good).is_ok());
    let one = vec![1.0; 8];
    let xs: Vec<f64> = good.iter().map(|p| p.0).collect();
    let ys: Vec<f64> = good.iter().map(|p| p.1 + 1e-3 * p.0 * p.0).collect();
    assert!(least_squares_hac(&[&one, &xs], &ys, 2).is_ok());
    for bad in BAD {
        for i in 0..4 {
            let mut a = [1.5, 1.2, 2.0, -1.0];
            a[i] = bad;
            assert!(
                nf(two_point(a[0], a[1], a[2], a[3]).map(drop)),
                "argument {i} = {bad}"
            );
        }
        for field in 0..3 {
            let mut pts = good.clone();
            match field {
                0 => pts[3].0 = bad,
                1 => pts[3].1 = bad,
                _ => pts[3].2 = bad,
            }
            assert!(
                nf(weighted_line_fit(&pts).map(drop)),
                "field {field} = {bad}"
            );
        }
        let mut y_bad = ys.clone();
        y_bad[2] = bad;
        assert!(nf(least_squares_hac(&[&one, &xs], &y_bad, 2).map(drop)));
        let mut x_bad = xs.clone();
        x_bad[5] = bad;
        assert!(nf(least_squares_hac(&[&one, &x_bad], &ys, 2).map(drop)));
    }
}

#[test]
fn ilc_rejects_non_finite_gains_and_errors() {
    for bad in BAD {
        assert_eq!(Ilc::new(3, bad, vec![0.0; 3]), None);
        assert_eq!(Ilc::new(3, 1.0, vec![0.0, bad, 0.0]), None);
        let mut ilc = Ilc::new(3, 2.0, vec![0.0; 3]).unwrap();
        ilc.record(0, 1.0, 0.5).unwrap();
        non_finite(ilc.record(1, bad, 0.5), "ILC tracking error");
        non_finite(ilc.record(2, 0.1, bad), "ILC tracking error");
        ilc.end_iteration();
        // Only the good record moved the input: u = 0 + 2 × 0.5.
        assert_eq!(ilc.inputs_v(), &[1.0, 0.0, 0.0]);
    }
}

fn frf() -> Vec<FrfPoint> {
    let (fn_hz, zeta, gain) = (678.0, 0.018, 1.4e-3);
    (0..80)
        .map(|i| {
            let f = fn_hz * (0.6 + 0.01 * f64::from(i));
            FrfPoint {
                freq_hz: f,
                h_rad_per_v: receptance(2.0 * PI * fn_hz, zeta, gain, 2.0 * PI * f),
            }
        })
        .collect()
}

fn decay() -> Vec<f64> {
    let (wn, zeta, dt): (f64, f64, f64) = (2.0 * PI * 678.0, 0.018, 1e-4);
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    (0..600)
        .map(|k| {
            let t = f64::from(k) * dt;
            (-zeta * wn * t).exp() * (wd * t).cos()
        })
        .collect()
}

#[test]
fn identification_rejects_non_finite_points() {
    assert!(circle_fit(&frf()).is_ok());
    assert!(least_squares_frf(&frf()).is_ok());
    assert!(free_decay(&decay(), 1e-4).is_ok());
    for bad in BAD {
        for field in 0..3 {
            let mut pts = frf();
            match field {
                0 => pts[40].freq_hz = bad,
                1 => pts[40].h_rad_per_v = Complex::new(bad, 0.0),
                _ => pts[40].h_rad_per_v = Complex::new(0.0, bad),
            }
            rejected(circle_fit(&pts), "circle fit");
            rejected(least_squares_frf(&pts), "least-squares FRF");
        }
        let mut y = decay();
        y[100] = bad;
        rejected(free_decay(&y, 1e-4), "free decay sample");
        rejected(free_decay(&decay(), bad), "free decay dt");
    }
}

const K_V_PER_RAD_S: f64 = 0.091;
const B_V: f64 = 1.35;

/// A sine `θ = a sin(ωt)` between the levels `±a/2`: the gyro record
/// `V = K θ̇ + b` and the crossings, both in closed form.
fn sine_record() -> (Vec<Crossing>, GyroRecord) {
    let (a, f) = (0.01, 50.0);
    let w = 2.0 * PI * f;
    let mut crossings = Vec::new();
    for cycle in 0..20 {
        let t0 = f64::from(cycle) / f;
        for (phase, level, direction) in [
            (PI / 6.0, 0.5 * a, Direction::Rising),
            (5.0 * PI / 6.0, 0.5 * a, Direction::Falling),
            (7.0 * PI / 6.0, -0.5 * a, Direction::Falling),
            (11.0 * PI / 6.0, -0.5 * a, Direction::Rising),
        ] {
            crossings.push(Crossing {
                time_s: t0 + phase / w,
                level_rad: level,
                direction,
                time_std_s: 1e-7,
            });
        }
    }
    let t: Vec<f64> = (0..=21 * 200).map(|i| f64::from(i) / (200.0 * f)).collect();
    let v = t
        .iter()
        .map(|&t| K_V_PER_RAD_S * a * w * (w * t).cos() + B_V)
        .collect();
    (
        crossings,
        GyroRecord::new(t, v, SamplingModel::PointCubic, 1e-4).unwrap(),
    )
}

#[test]
fn interval_calibration_rejects_non_finite_crossings_records_and_options() {
    let (c, g) = sine_record();
    let fit = calibrate_intervals(&c, &g, &IntervalConfig::default()).unwrap();
    assert!((fit.gain_v_per_rad_s / K_V_PER_RAD_S - 1.0).abs() < 1e-3);
    assert!(calibrate_recursive(&c, &g, &RecursiveConfig::default()).is_ok());
    for bad in BAD {
        for field in 0..3 {
            let mut cb = c.clone();
            match field {
                0 => cb[7].time_s = bad,
                1 => cb[7].level_rad = bad,
                _ => cb[7].time_std_s = bad,
            }
            rejected(
                calibrate_intervals(&cb, &g, &IntervalConfig::default()),
                "crossing",
            );
            rejected(
                calibrate_recursive(&cb, &g, &RecursiveConfig::default()),
                "crossing (recursive)",
            );
        }
        let config = IntervalConfig {
            lag: Lag::Known(bad),
            ..IntervalConfig::default()
        };
        rejected(calibrate_intervals(&c, &g, &config), "lag");
        let (mut t, mut v): (Vec<f64>, Vec<f64>) = (0..40).map(|i| (f64::from(i), 1.0)).unzip();
        v[9] = bad;
        non_finite(
            GyroRecord::new(t.clone(), v.clone(), SamplingModel::PointLinear, 0.0),
            "gyro samples",
        );
        v[9] = 1.0;
        t[20] = bad;
        non_finite(
            GyroRecord::new(t, v, SamplingModel::IntegratingAdc, 0.0),
            "gyro samples",
        );
        assert!(g.value_v(bad).is_err(), "value at {bad}");
        assert!(g.integral_v_s(0.0, bad).is_err(), "integral to {bad}");
    }
}

#[test]
fn phase_accumulator_rejects_non_finite_rates_and_stays_unchanged() {
    use twin_estimation::metrics::{PhaseAccumulator, PhaseKey};
    let key = PhaseKey::Sample { index: 2 };
    let mut acc = PhaseAccumulator::default();
    acc.add(key, 1.01, 1.0).unwrap();
    let before = acc.finish();
    for bad in BAD {
        non_finite(acc.add(key, bad, 1.0), "estimated rate");
        non_finite(acc.add(key, 1.0, bad), "true rate");
        // A bad truth must not count even when the estimate is good.
        non_finite(
            acc.add(PhaseKey::Sample { index: 3 }, 1.0, bad),
            "true rate",
        );
    }
    assert_eq!(acc.finish(), before);
    acc.add(key, 0.99, 1.0).unwrap();
    let st = acc.finish();
    assert_eq!(st.len(), 1);
    assert_eq!(st[0].cycles, 2);
    assert_eq!(st[0].mean_error_rad_s, ((1.01 - 1.0) + (0.99 - 1.0)) / 2.0);
}
