//! twin-estimation's plain 2-state filter step side by side with adskalman's,
//! on the same problem and measurement sequence.
//!
//! Run with `cargo bench --manifest-path twin/benches/adskalman/Cargo.toml --
//! --warm-up-time 1 --measurement-time 3`.
//!
//! This is the adskalman part of twin/benches/filter.rs moved to its own
//! package (see Cargo.toml for why). `filter_step/no_event` is the same
//! benchmark as there, so the two numbers here compare directly; note that in
//! this package nalgebra is built with `libm` (adskalman needs it).
//!
//! Both feed a rolling, precomputed sequence of measurements (from a simulated
//! driven axis with analog noise), indexed cyclically, and pass everything
//! through `black_box`, so nothing can be constant-folded.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    missing_debug_implementations
)]

use std::hint::black_box;

use adskalman::{
    KalmanFilterNoControl, ObservationModel, StateAndCovariance, TransitionModelLinearNoControl,
};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Matrix1, Matrix1x2, Matrix2, Matrix2x1, SMatrix, SVector, U1, U2, Vector1};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use twin_estimation::discretise::{ContinuousModel, Discrete, discretise};
use twin_estimation::kalman::{self, Gaussian, Row};
use twin_estimation::threshold::{AxisFilterConfig, Node, ThresholdKalman, ThresholdUpdate};
use twin_estimation::two_state;

/// `(i + 1) mod n` for `i < n`, without the integer division `%` would cost:
/// a loop-carried division is ~15–40 cycles on this CPU, longer than the
/// filter step being measured (it made the 8-filter batch look throughput
/// bound on the divisions, not the filter).
#[inline]
fn wrap_next(i: usize, n: usize) -> usize {
    if i + 1 == n { 0 } else { i + 1 }
}

/// `(i + o) mod n` for `i, o < n`, without a division.
#[inline]
fn wrap_add(i: usize, o: usize, n: usize) -> usize {
    let s = i + o;
    if s >= n { s - n } else { s }
}

/// Plant of the paper's Table I (section IV).
const FN_HZ: f64 = 1200.0;
const ZETA: f64 = 0.05;
const GAIN_RAD_PER_V: f64 = 1.3788e-3;
/// Slow sample period `T_s` and ticks per sample `N`.
const TS: f64 = 50e-6;
const N_TICKS: u32 = 50;
/// Drive: 1 kHz sine around an offset, so `θ` spans about 0..1 degree.
const DRIVE_HZ: f64 = 1000.0;
const U_OFFSET_V: f64 = 6.33;
const U_AMP_V: f64 = 2.0;
/// Filter's input-noise PSD [V²·s]: 2 % of the peak input, RMS per sample.
const PSD_V2_S: f64 = (0.02 * (U_OFFSET_V + U_AMP_V)) * (0.02 * (U_OFFSET_V + U_AMP_V)) * TS;
/// Analog noise: 17 % of the 0.5 degree amplitude.
const SIGMA_Y_RAD: f64 = 0.17 * 0.5 * std::f64::consts::PI / 180.0;
/// Periods in the rolling sequence.
const PERIODS: usize = 2000;

/// One precomputed slow period: input held over it and the noisy analog
/// sample at its end.
#[derive(Clone, Copy)]
struct Period {
    u: SVector<f64, 1>,
    y: f64,
}

fn model() -> ContinuousModel<2, 1> {
    ContinuousModel::second_order(FN_HZ, ZETA, GAIN_RAD_PER_V, PSD_V2_S).expect("plant model")
}

/// Simulate the true axis tick by tick (ZOH input per period) and record each
/// period's input and noisy end-of-period sample.
fn periods() -> Vec<Period> {
    let m = model();
    let tick: Discrete<2, 1> = discretise(&m, TS / f64::from(N_TICKS)).expect("tick model");
    let mut rng = ChaCha8Rng::seed_from_u64(2015);
    let noise = Normal::new(0.0, SIGMA_Y_RAD).expect("noise");
    let mut x = SVector::<f64, 2>::new(U_OFFSET_V * GAIN_RAD_PER_V, 0.0);
    (0..PERIODS)
        .map(|k| {
            let t = k as f64 * TS;
            let u = SVector::<f64, 1>::new(
                U_OFFSET_V + U_AMP_V * (2.0 * std::f64::consts::PI * DRIVE_HZ * t).sin(),
            );
            for _ in 0..N_TICKS {
                x = tick.a * x + tick.b * u;
            }
            Period {
                u,
                y: x[0] + noise.sample(&mut rng),
            }
        })
        .collect()
}

fn initial() -> Gaussian<2> {
    let sd_theta = 0.01;
    let sd_rate = 60.0;
    Gaussian {
        x: SVector::<f64, 2>::new(U_OFFSET_V * GAIN_RAD_PER_V, 0.0),
        p: SMatrix::<f64, 2, 2>::new(sd_theta * sd_theta, 0.0, 0.0, sd_rate * sd_rate),
    }
}

fn c_row() -> Row<2> {
    Row::<2>::new(1.0, 0.0)
}

fn r_analog() -> f64 {
    SIGMA_Y_RAD * SIGMA_Y_RAD
}

/// Run the threshold filter over the whole sequence without events; its final
/// posterior is the warm start of both timed filters (as in filter.rs).
fn warm_start(seq: &[Period]) -> Gaussian<2> {
    let cfg = AxisFilterConfig {
        model: model(),
        tick_s: TS / f64::from(N_TICKS),
        ticks_per_sample: N_TICKS,
        c_analog: c_row(),
        r_analog: r_analog(),
        c_threshold: c_row(),
        update: ThresholdUpdate::Perfect,
    };
    let mut f = ThresholdKalman::new(cfg, initial(), 0).expect("threshold filter");
    let mut nodes: Vec<Node<2>> = Vec::with_capacity(seq.len());
    for p in seq {
        f.step(&p.u, &[], p.y, &mut nodes).expect("filter run");
    }
    *f.posterior().0
}

// adskalman: the same 2-state problem (same A, Q, C, R). adskalman has no
// control input, so its prediction is `x⁺ = A x` where ours is `A x + B u`:
// ours does a 2×1 multiply-add more per step.

struct Transition {
    a: Matrix2<f64>,
    at: Matrix2<f64>,
    q: Matrix2<f64>,
}

impl TransitionModelLinearNoControl<f64, U2> for Transition {
    fn F(&self) -> &Matrix2<f64> {
        &self.a
    }
    fn FT(&self) -> &Matrix2<f64> {
        &self.at
    }
    fn Q(&self) -> &Matrix2<f64> {
        &self.q
    }
}

struct Observation {
    h: Matrix1x2<f64>,
    ht: Matrix2x1<f64>,
    r: Matrix1<f64>,
}

impl ObservationModel<f64, U2, U1> for Observation {
    fn H(&self) -> &Matrix1x2<f64> {
        &self.h
    }
    fn HT(&self) -> &Matrix2x1<f64> {
        &self.ht
    }
    fn R(&self) -> &Matrix1<f64> {
        &self.r
    }
}

fn benches(c: &mut Criterion) {
    let seq = periods();
    let d: Discrete<2, 1> = discretise(&model(), TS).expect("slow-period model");
    let cr = c_row();
    let r = r_analog();

    // Warm start: the posterior after a full run, so the timed steps are at
    // the filter's steady state.
    let warm = warm_start(&seq);

    // Ours: one slow step of the plain filter, predict over T_s and analog
    // update (filter.rs's `filter_step/no_event`).
    let mut g = c.benchmark_group("filter_step");
    g.throughput(Throughput::Elements(1));
    {
        let mut state = warm;
        let mut i = 0usize;
        g.bench_function("no_event", |b| {
            b.iter(|| {
                let p = &seq[i];
                i = wrap_next(i, seq.len());
                let prior = kalman::predict(black_box(&state), black_box(&d), black_box(&p.u));
                let (post, innov) = kalman::update(
                    &prior,
                    black_box(&cr),
                    black_box(p.y),
                    black_box(r),
                    "bench",
                )
                .expect("update");
                state = post;
                black_box(innov)
            });
        });
    }
    // The hand-written 2-state step (`two_state`, issue 14): the same
    // predict over T_s and analog update, on plain fields.
    {
        let m2 = two_state::Model2::new(&d).expect("model");
        let c2 = two_state::Measurement2::new(&cr, r).expect("measurement");
        let mut state = two_state::State2::from_gaussian(&warm);
        let mut i = 0usize;
        g.bench_function("two_state", |b| {
            b.iter(|| {
                let p = &seq[i];
                i = wrap_next(i, seq.len());
                let innov = two_state::step(
                    black_box(&mut state),
                    black_box(&m2),
                    black_box(p.u[0]),
                    black_box(&c2),
                    black_box(p.y),
                )
                .expect("step");
                black_box(innov)
            });
        });
    }
    g.finish();

    // adskalman on the same problem and measurement sequence.
    let mut g = c.benchmark_group("adskalman");
    g.throughput(Throughput::Elements(1));
    {
        let tm = Transition {
            a: d.a,
            at: d.a.transpose(),
            q: d.q,
        };
        let om = Observation {
            h: cr,
            ht: cr.transpose(),
            r: Matrix1::new(r),
        };
        let kf = KalmanFilterNoControl::new(&tm, &om);
        let ys: Vec<Vector1<f64>> = seq.iter().map(|p| Vector1::new(p.y)).collect();
        let mut state = StateAndCovariance::new(warm.x, warm.p);
        let mut i = 0usize;
        g.bench_function("step", |b| {
            b.iter(|| {
                let y = &ys[i];
                i = wrap_next(i, ys.len());
                state = kf
                    .step(black_box(&state), black_box(y))
                    .expect("adskalman step");
                black_box(state.state()[0])
            });
        });
    }
    g.finish();
}

/// Filters stepped side by side in the batch benchmarks.
const BATCH: usize = 8;

/// `BATCH` independent filters (each on its own stretch of the sequence),
/// stepped one after the other per iteration: the throughput a batched
/// engine sees, where the steps of different seeds overlap in the core,
/// against the latency of one dependent chain above.
fn batch_benches(c: &mut Criterion) {
    let seq = periods();
    let d: Discrete<2, 1> = discretise(&model(), TS).expect("slow-period model");
    let cr = c_row();
    let r = r_analog();
    let warm = warm_start(&seq);
    let offset = |k: usize| k * seq.len() / BATCH;
    let mut g = c.benchmark_group("batch8");
    g.throughput(Throughput::Elements(BATCH as u64));
    {
        let mut states = [warm; BATCH];
        let mut i = 0usize;
        g.bench_function("no_event", |b| {
            b.iter(|| {
                i = wrap_next(i, seq.len());
                for (k, state) in states.iter_mut().enumerate() {
                    let p = &seq[wrap_add(i, offset(k), seq.len())];
                    let prior = kalman::predict(state, black_box(&d), black_box(&p.u));
                    let (post, innov) = kalman::update(
                        &prior,
                        black_box(&cr),
                        black_box(p.y),
                        black_box(r),
                        "bench",
                    )
                    .expect("update");
                    *state = post;
                    black_box(innov);
                }
            });
        });
    }
    {
        let m2 = two_state::Model2::new(&d).expect("model");
        let c2 = two_state::Measurement2::new(&cr, r).expect("measurement");
        let mut states = [two_state::State2::from_gaussian(&warm); BATCH];
        let mut i = 0usize;
        g.bench_function("two_state", |b| {
            b.iter(|| {
                i = wrap_next(i, seq.len());
                for (k, state) in states.iter_mut().enumerate() {
                    let p = &seq[wrap_add(i, offset(k), seq.len())];
                    let innov = two_state::step(
                        state,
                        black_box(&m2),
                        black_box(p.u[0]),
                        black_box(&c2),
                        black_box(p.y),
                    )
                    .expect("step");
                    black_box(innov);
                }
            });
        });
    }
    {
        let tm = Transition {
            a: d.a,
            at: d.a.transpose(),
            q: d.q,
        };
        let om = Observation {
            h: cr,
            ht: cr.transpose(),
            r: Matrix1::new(r),
        };
        let kf = KalmanFilterNoControl::new(&tm, &om);
        let ys: Vec<Vector1<f64>> = seq.iter().map(|p| Vector1::new(p.y)).collect();
        let mut states: Vec<StateAndCovariance<f64, U2>> = (0..BATCH)
            .map(|_| StateAndCovariance::new(warm.x, warm.p))
            .collect();
        let mut i = 0usize;
        g.bench_function("adskalman", |b| {
            b.iter(|| {
                i = wrap_next(i, ys.len());
                for (k, state) in states.iter_mut().enumerate() {
                    let y = &ys[wrap_add(i, offset(k), ys.len())];
                    *state = kf.step(state, black_box(y)).expect("adskalman step");
                    black_box(state.state()[0]);
                }
            });
        });
    }
    g.finish();
}

criterion_group!(adskalman_side_by_side, benches, batch_benches);
criterion_main!(adskalman_side_by_side);
