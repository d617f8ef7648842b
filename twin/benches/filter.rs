//! Filter, smoother and whole-scene benchmarks.
//!
//! Run with `cargo bench --bench filter -- --warm-up-time 1 --measurement-time 3`.
//!
//! Every per-step benchmark feeds a rolling, precomputed sequence of inputs and
//! measurements (from a simulated driven axis with analog noise), indexed
//! cyclically, and passes everything through `black_box`, so nothing can be
//! constant-folded.
//!
//! The side-by-side with adskalman's filter step is its own package,
//! twin/benches/adskalman (kept out of this workspace: adskalman turns on
//! glam's `libm`, which would change rapier's bits in `cargo test` builds).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    missing_debug_implementations
)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::{Criterion, SamplingMode, Throughput, criterion_group, criterion_main};
use nalgebra::{SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use twin::study::experiment::run_scene;
use twin::study::runner::RunOptions;
use twin_estimation::augmented::{AugmentedConfig, AugmentedKalman, NA};
use twin_estimation::discretise::{ContinuousModel, Discrete, discretise};
use twin_estimation::kalman::{self, Gaussian, Row};
use twin_estimation::late::PeriodFilter;
use twin_estimation::smoother::{rts_smooth, smoother_gain};
use twin_estimation::threshold::{
    AxisFilterConfig, Node, ThresholdEvent, ThresholdKalman, ThresholdUpdate,
};

/// `(i + 1) mod n` for `i < n`, without the integer division `%` would cost:
/// a loop-carried division is ~15–40 cycles on this CPU, longer than the
/// filter step being measured (it made the 8-filter batch look throughput
/// bound on the divisions, not the filter).
#[inline]
fn wrap_next(i: usize, n: usize) -> usize {
    if i + 1 == n { 0 } else { i + 1 }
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
/// Periods in the rolling sequence (and nodes in the stored smoother run).
const PERIODS: usize = 2000;

/// One precomputed slow period: input held over it, the true `θ` at mid-period
/// (a perfect threshold level consistent with the state) and the noisy analog
/// sample at its end.
#[derive(Clone, Copy)]
struct Period {
    u: SVector<f64, 1>,
    theta_mid: f64,
    y: f64,
}

fn model() -> ContinuousModel<2, 1> {
    ContinuousModel::second_order(FN_HZ, ZETA, GAIN_RAD_PER_V, PSD_V2_S).expect("plant model")
}

/// Simulate the true axis tick by tick (ZOH input per period) and record each
/// period's input, mid-period `θ` and noisy end-of-period sample.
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
            let mut theta_mid = 0.0;
            for n in 1..=N_TICKS {
                x = tick.a * x + tick.b * u;
                if n == N_TICKS / 2 {
                    theta_mid = x[0];
                }
            }
            Period {
                u,
                theta_mid,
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

fn axis_filter() -> ThresholdKalman<2, 1> {
    let cfg = AxisFilterConfig {
        model: model(),
        tick_s: TS / f64::from(N_TICKS),
        ticks_per_sample: N_TICKS,
        c_analog: c_row(),
        r_analog: r_analog(),
        c_threshold: c_row(),
        update: ThresholdUpdate::Perfect,
    };
    ThresholdKalman::new(cfg, initial(), 0).expect("threshold filter")
}

/// One slow period per iteration of any [`PeriodFilter`], without or with a
/// mid-period perfect threshold event whose level is the true `θ` there. The
/// sequence restarts (posterior restored) when it wraps, so the filter never
/// drifts from the states the levels belong to.
fn bench_periods<const NX: usize, F: PeriodFilter<NX, 1>>(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    mut f: F,
    start: Gaussian<NX>,
    seq: &[Period],
    with_event: bool,
) {
    let mut out: Vec<Node<NX>> = Vec::with_capacity(8);
    let mut i = 0usize;
    g.bench_function(name, |b| {
        b.iter(|| {
            if i == 0 {
                f.restore(start, 0);
            }
            let p = &seq[i];
            i = wrap_next(i, seq.len());
            out.clear();
            let (_, tick) = f.posterior();
            let ev = [ThresholdEvent {
                tick: tick + u64::from(N_TICKS / 2),
                sensor: 0,
                level: p.theta_mid,
                direction: 1,
            }];
            let events: &[ThresholdEvent] = if with_event { &ev } else { &[] };
            f.step(
                black_box(&p.u),
                black_box(events),
                black_box(p.y),
                black_box(&mut out),
            )
            .expect("period step");
            black_box(out.last().map(|n| n.posterior.x[0]))
        });
    });
}

/// Run the threshold filter over the whole sequence without events: the stored
/// run the smoother benchmarks use (one sample node per period).
fn stored_run(seq: &[Period]) -> (ThresholdKalman<2, 1>, Vec<Node<2>>) {
    let mut f = axis_filter();
    let mut nodes = Vec::with_capacity(seq.len());
    for p in seq {
        f.step(&p.u, &[], p.y, &mut nodes).expect("filter run");
    }
    (f, nodes)
}

fn benches(c: &mut Criterion) {
    let seq = periods();
    let d: Discrete<2, 1> = discretise(&model(), TS).expect("slow-period model");
    let cr = c_row();
    let r = r_analog();

    // Warm start: the posterior after a full run, so the timed steps are at
    // the filter's steady state.
    let (warm_filter, nodes) = stored_run(&seq);
    let warm = *warm_filter.posterior().0;

    let mut g = c.benchmark_group("filter_step");
    g.throughput(Throughput::Elements(1));

    // 1. One slow step of the plain filter: predict over T_s, analog update.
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

    // 2. One period of the threshold filter (N = 50 ticks), without and with a
    // mid-period perfect threshold event whose level is the true θ there. The
    // sequence restarts (posterior restored) when it wraps, so the filter
    // never drifts from the states the levels belong to.
    for (name, with_event) in [
        ("threshold_kalman_no_event", false),
        ("threshold_kalman_with_event", true),
    ] {
        bench_periods(&mut g, name, axis_filter(), initial(), &seq, with_event);
    }

    // 2b. The same periods through the gain-augmented 4-state filter
    // (`filter.estimate_analog_gain`): EKF analog update, perfect event.
    for (name, with_event) in [
        ("augmented_no_event", false),
        ("augmented_with_event", true),
    ] {
        let cfg = AugmentedConfig {
            axis: model(),
            gain_walk_psd_per_s: 0.0,
            offset_walk_psd_rad2_per_s: 0.0,
            tick_s: TS / f64::from(N_TICKS),
            ticks_per_sample: N_TICKS,
            r_analog: r_analog(),
            update: ThresholdUpdate::Perfect,
        };
        let two = initial();
        let mut x = SVector::<f64, NA>::zeros();
        x.fixed_rows_mut::<2>(0).copy_from(&two.x);
        x[2] = 1.0;
        let mut p0 = SMatrix::<f64, NA, NA>::zeros();
        p0.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.p);
        p0[(2, 2)] = 0.05 * 0.05;
        p0[(3, 3)] = 1e-6;
        let start = Gaussian { x, p: p0 };
        let f = AugmentedKalman::new(cfg, start, 0).expect("augmented filter");
        bench_periods(&mut g, name, f, start, &seq, with_event);
    }
    g.finish();

    // 3. The RTS smoother over a stored run, per node, and its gain alone.
    let mut g = c.benchmark_group("smoother_step");
    g.throughput(Throughput::Elements(nodes.len() as u64));
    g.bench_function(format!("rts_{}_nodes", nodes.len()), |b| {
        b.iter(|| rts_smooth(black_box(&nodes), black_box(warm_filter.cache())).expect("smoother"));
    });
    g.throughput(Throughput::Elements(1));
    {
        let a = warm_filter
            .cache()
            .get(u64::from(N_TICKS))
            .expect("cached A")
            .a;
        let mut k = 0usize;
        g.bench_function("gain", |b| {
            b.iter(|| {
                let z = &nodes[k].posterior.p;
                let p_next = &nodes[k + 1].prior.p;
                k = wrap_next(k, nodes.len() - 1);
                smoother_gain(black_box(z), black_box(&a), black_box(p_next)).expect("gain")
            });
        });
    }
    g.finish();

    // 4. The whole Table I scene.
    let scene = twin::scene::load(Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/paper/table1.toml"
    )))
    .expect("table1 scene");
    let mut g = c.benchmark_group("scene");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(1));
    let mut augmented = scene.clone();
    augmented.filter.estimate_analog_gain = true;
    for (name, threads, sc) in [
        ("table1", 2, &scene),
        ("table1_1thread", 1, &scene),
        ("table1_augmented_1thread", 1, &augmented),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                run_scene(
                    black_box(sc),
                    &RunOptions {
                        threads,
                        seeds: None,
                        record_seed: None,
                    },
                )
                .expect("table1 run")
            });
        });
    }
    g.finish();
}

criterion_group!(filter, benches);
criterion_main!(filter);
