//! The hysteresis-offset filter (`hysteresis`) on a simulated axis whose
//! input carries eq. 2's offset `s δu` and a constant bias `b`, with the sign
//! rule written out here (not the crate's): its filtered and smoothed
//! estimates of `[θ, θ̇, b, z]` are consistent (NEES) where its model is the
//! truth, the smoother is consistent only through the sign change `A J`, the
//! amplitude is recovered, and late events give the nodes of on-time ones.
#![allow(clippy::unwrap_used)]

mod common;

use common::{LEVELS, Period, R_ANALOG, TS, drive_v, model, normal};
use nalgebra::{SMatrix, SVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use twin_estimation::ContinuousModel;
use twin_estimation::hysteresis::{HysteresisKalman, NH};
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::late::{LateEventFilter, PeriodFilter};
use twin_estimation::smoother::rts_smooth;
use twin_estimation::threshold::{AxisFilterConfig, Node, NodeKind, ThresholdUpdate};

const N: u32 = 20;
const Q: f64 = 1e-4;
/// Table I's input noise: 2 % of the peak input per sample (0.17 V RMS), a
/// PSD of 1.4e-6 V² s.
const Q_TABLE: f64 = 1.4e-6;
type V4 = SVector<f64, NH>;
type M4 = SMatrix<f64, NH, NH>;

/// Prior standard deviations of `b` and `z` [V].
const SIGMA_B: f64 = 0.3;
const SIGMA_Z: f64 = 0.2;

fn prior() -> Gaussian<NH> {
    Gaussian {
        x: V4::new(8e-3, 0.0, 0.0, 0.0),
        p: M4::from_diagonal(&V4::new(4e-6, 400.0, SIGMA_B * SIGMA_B, SIGMA_Z * SIGMA_Z)),
    }
}

fn config(q: f64, update: ThresholdUpdate) -> AxisFilterConfig<NH, 1> {
    AxisFilterConfig {
        model: ContinuousModel::with_input_bias_and_hysteresis(&model(q), 0.0, 0.0).unwrap(),
        tick_s: TS / f64::from(N),
        ticks_per_sample: N,
        c_analog: Row::<NH>::new(1.0, 0.0, 0.0, 0.0),
        r_analog: R_ANALOG,
        c_threshold: Row::<NH>::new(1.0, 0.0, 0.0, 0.0),
        update,
    }
}

/// The sign of `z` in each period, written out from eq. 2: +1 while the
/// drive rises, −1 while it falls, held when it holds; +1 before its first
/// change (the filter's convention).
fn signs(periods: usize) -> Vec<f64> {
    let mut s = 1.0;
    (0..periods)
        .map(|p| {
            if p > 0 {
                let (a, b) = (drive_v(p - 1), drive_v(p));
                if b > a {
                    s = 1.0;
                } else if b < a {
                    s = -1.0;
                }
            }
            s
        })
        .collect()
}

/// A run of `periods` with bias `b` and amplitude `delta`: the simulated
/// periods and the truth `[θ, θ̇, b, z]` at every node, in node order.
fn simulate(
    rng: &mut ChaCha8Rng,
    q: f64,
    periods: usize,
    x0: [f64; 2],
    b: f64,
    delta: f64,
) -> (Vec<Period>, Vec<V4>) {
    let s = signs(periods);
    let sim = common::simulate(
        rng,
        &model(q),
        N,
        &Row::<2>::new(1.0, 0.0),
        &LEVELS,
        periods,
        common::V2::new(x0[0], x0[1]),
        |p| drive_v(p) + b + s[p] * delta,
    );
    let mut truth = Vec::new();
    for (p, period) in sim.iter().enumerate() {
        for x in period.truth_events.iter().chain([&period.truth_sample]) {
            truth.push(V4::new(x[0], x[1], b, s[p] * delta));
        }
    }
    (sim, truth)
}

/// The truth at the nodes of a run without threshold updates: its samples.
fn sample_truth(periods: &[Period], truth: &[V4]) -> Vec<V4> {
    let mut k = 0;
    periods
        .iter()
        .map(|p| {
            k += p.events.len() + 1;
            truth[k - 1]
        })
        .collect()
}

fn run(q: f64, periods: &[Period], update: ThresholdUpdate) -> (HysteresisKalman, Vec<Node<NH>>) {
    let mut kf = HysteresisKalman::new(config(q, update), prior(), 0).unwrap();
    let mut nodes = Vec::new();
    for (p, period) in periods.iter().enumerate() {
        kf.step(
            &SVector::<f64, 1>::new(drive_v(p)),
            &period.events,
            period.y,
            &mut nodes,
        )
        .unwrap();
    }
    (kf, nodes)
}

fn nees(e: &V4, p: &M4) -> f64 {
    let c = p
        .cholesky()
        .unwrap_or_else(|| panic!("not PD: {p}, eig {}", p.symmetric_eigenvalues()));
    (e.transpose() * c.solve(e))[(0, 0)]
}

/// A draw of the truth from the prior: the NEES of a right model is then
/// χ²(4) at every node, from the first.
fn draw(rng: &mut ChaCha8Rng) -> ([f64; 2], f64, f64) {
    let g = prior();
    let x0 = [
        g.x[0] + g.p[(0, 0)].sqrt() * normal(rng),
        g.p[(1, 1)].sqrt() * normal(rng),
    ];
    (x0, SIGMA_B * normal(rng), SIGMA_Z * normal(rng))
}

#[test]
fn filter_and_smoother_are_consistent_where_the_model_is_the_truth() {
    const SEEDS: u64 = 40;
    const PERIODS: usize = 120;
    for update in [ThresholdUpdate::None, ThresholdUpdate::TimingAware] {
        let (mut f_sum, mut s_sum, mut unmapped_sum, mut n) = (0.0, 0.0, 0.0, 0usize);
        let mut per_seed = Vec::new();
        let mut flips = 0usize;
        for seed in 0..SEEDS {
            let mut rng = ChaCha8Rng::seed_from_u64(900 + seed);
            let (x0, b, z) = draw(&mut rng);
            let (f0, n0) = (f_sum, n);
            let (periods, truth) = simulate(&mut rng, Q_TABLE, PERIODS, x0, b, z);
            let truth = if update == ThresholdUpdate::None {
                sample_truth(&periods, &truth)
            } else {
                truth
            };
            let (kf, nodes) = run(Q_TABLE, &periods, update);
            assert_eq!(truth.len(), nodes.len(), "one truth per node");
            flips += kf.flips().len();
            let smoothed = kf.smooth(&nodes).unwrap();
            // The plain smoother ignores the sign changes.
            // (It can fail outright: a covariance that is not PSD.)
            let unmapped = rts_smooth(&nodes, kf.cache()).ok();
            for (k, node) in nodes.iter().enumerate() {
                // Sample nodes only (an event pins one combination exactly),
                // and not those at an event's tick (the perfect update left
                // the angle's variance 0 there).
                if node.kind != NodeKind::Sample || (k > 0 && nodes[k - 1].tick == node.tick) {
                    continue;
                }
                f_sum += nees(&(truth[k] - node.posterior.x), &node.posterior.p);
                s_sum += nees(&(truth[k] - smoothed[k].x), &smoothed[k].p);
                unmapped_sum += unmapped.as_ref().map_or(f64::INFINITY, |u| {
                    let e = truth[k] - u[k].x;
                    u[k].p
                        .cholesky()
                        .map_or(f64::INFINITY, |c| (e.transpose() * c.solve(&e))[(0, 0)])
                });
                n += 1;
            }
            per_seed.push((f_sum - f0) / (n - n0) as f64);
        }
        let pm = per_seed.iter().sum::<f64>() / per_seed.len() as f64;
        let se = (per_seed.iter().map(|v| (v - pm).powi(2)).sum::<f64>()
            / (per_seed.len() as f64 - 1.0))
            .sqrt()
            / (per_seed.len() as f64).sqrt();
        eprintln!("{update:?}: per-run filter NEES mean {pm:.3}, standard error {se:.3}");
        // Two sign changes per drive cycle (≈ 18 periods).
        assert!(
            flips as u64 >= SEEDS * 10,
            "{update:?}: {flips} sign changes"
        );
        // The mean NEES is 4 for a right model. The nodes of one run are
        // correlated, so its spread is that of the 40 per-run means: a
        // standard error of 0.25–0.27 measured here (means 4.3–4.4); ±25 %
        // is 4 of them.
        let (lo, hi) = (4.0 * 0.75, 4.0 * 1.25);
        let (mf, ms, mu) = (f_sum / n as f64, s_sum / n as f64, unmapped_sum / n as f64);
        eprintln!(
            "{update:?}: mean NEES filter {mf:.3} smoother {ms:.3} unmapped {mu:.3}, {flips} flips"
        );
        assert!(mf > lo && mf < hi, "{update:?}: filter mean NEES {mf:.3}");
        assert!(ms > lo && ms < hi, "{update:?}: smoother mean NEES {ms:.3}");
        assert!(
            mu > 2.0 * hi,
            "{update:?}: the smoother without the sign change should be inconsistent: {mu:.3}"
        );
    }
}

/// The Table I amplitude (1 % of an 8.3 V peak input) and a bias are
/// recovered within their stated σ, the amplitude to a small fraction of
/// itself, from 55 drive cycles.
#[test]
fn the_hysteresis_amplitude_is_recovered() {
    const DELTA: f64 = 0.083;
    const B: f64 = -0.12;
    for seed in 0..5u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(70 + seed);
        let (periods, truth) = simulate(&mut rng, Q_TABLE, 1000, [8e-3, 0.0], B, DELTA);
        let (_, nodes) = run(Q_TABLE, &periods, ThresholdUpdate::TimingAware);
        let last = nodes.last().unwrap();
        let t = truth.last().unwrap();
        for (i, name) in [(2, "b"), (3, "z")] {
            let sd = last.posterior.p[(i, i)].sqrt();
            let z = (last.posterior.x[i] - t[i]) / sd;
            assert!(
                z.abs() < 4.0,
                "seed {seed}: {name} {} vs {} (σ {sd})",
                last.posterior.x[i],
                t[i]
            );
        }
        let sd_z = last.posterior.p[(3, 3)].sqrt();
        assert!(sd_z < 0.1 * DELTA, "seed {seed}: σ_z {sd_z} vs δu {DELTA}");
    }
}

/// Events delivered one period late (the capacitive detector's case): the
/// roll-back re-runs the sign changes, and the nodes are those of the
/// on-time run, bit for bit.
#[test]
fn late_events_give_the_on_time_nodes() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (periods, _) = simulate(&mut rng, Q, 90, [8e-3, 0.0], 0.1, 0.083);
    let (on_time, nodes) = run(Q, &periods, ThresholdUpdate::TimingAware);
    let kf = HysteresisKalman::new(config(Q, ThresholdUpdate::TimingAware), prior(), 0).unwrap();
    let mut late = LateEventFilter::new(kf, 3).unwrap();
    let mut pending = Vec::new();
    for (p, period) in periods.iter().enumerate() {
        late.step(&SVector::<f64, 1>::new(drive_v(p)), &[], period.y)
            .unwrap();
        // The previous period's events arrive now.
        for e in pending.drain(..) {
            late.late_event(e).unwrap();
        }
        pending.extend_from_slice(&period.events);
    }
    for e in pending {
        late.late_event(e).unwrap();
    }
    assert!(late.rollbacks() > 10);
    assert_eq!(late.filter().flips(), on_time.flips());
    assert_eq!(late.nodes(), &nodes[..]);
    let (a, b) = (on_time.posterior(), late.filter().posterior());
    assert_eq!(a, b);
}

/// `step_interval` over `N` ticks is `step` bit for bit, its sign changes
/// included (the lab path, `twin estimate`, runs `step_interval`).
#[test]
fn step_interval_is_step_over_a_period() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let (periods, _) = simulate(&mut rng, Q, 90, [8e-3, 0.0], 0.1, 0.083);
    let (stepped, nodes) = run(Q, &periods, ThresholdUpdate::TimingAware);
    let mut kf =
        HysteresisKalman::new(config(Q, ThresholdUpdate::TimingAware), prior(), 0).unwrap();
    let mut by_interval = Vec::new();
    for (p, period) in periods.iter().enumerate() {
        let end = (p as u64 + 1) * u64::from(N);
        kf.step_interval(
            &SVector::<f64, 1>::new(drive_v(p)),
            &period.events,
            period.y,
            end,
            &mut by_interval,
        )
        .unwrap();
    }
    assert!(
        stepped.flips().len() >= 8,
        "the drive must change direction: {:?}",
        stepped.flips()
    );
    assert_eq!(kf.flips(), stepped.flips());
    assert_eq!(by_interval, nodes);
    assert_eq!(kf.posterior(), stepped.posterior());
    assert_eq!(kf.model_sign(), stepped.model_sign());
    // The amplitude is `s z`: positive for the simulated δu > 0.
    let (g, _) = kf.posterior();
    assert!(kf.model_sign() * g.x[3] > 0.0);
}
