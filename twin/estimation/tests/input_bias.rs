//! The input-bias state (`ContinuousModel::second_order_with_input_bias`,
//! docs/design.md "An input-bias state"): statistical consistency (NEES and
//! NIS inside χ² bounds) where its model is right, with threshold events, and
//! the rate bias of a constant input offset removed where the 2-state model is
//! wrong. The truth is simulated tick by tick with the exact one-tick
//! discretisation of the 3-state model; crossings are detected on the tick
//! grid (eq. 6). Nothing here reuses the filter's arithmetic.
#![allow(clippy::unwrap_used)]

use nalgebra::{SMatrix, SVector, SymmetricEigen};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use statrs::distribution::{ChiSquared, ContinuousCDF};
use twin_estimation::discretise::{ContinuousModel, TickCache};
use twin_estimation::kalman::{Gaussian, Row};
use twin_estimation::smoother::rts_smooth;
use twin_estimation::threshold::{
    AxisFilterConfig, Node, NodeKind, ThresholdEvent, ThresholdKalman, ThresholdUpdate,
};

type V3 = SVector<f64, 3>;
type M3 = SMatrix<f64, 3, 3>;

const FN_HZ: f64 = 1200.0;
const ZETA: f64 = 0.05;
const GAIN_RAD_PER_V: f64 = 1.379e-3;
const TS: f64 = 50e-6;
const N: u32 = 50;
/// Analog noise σ: 17 % of a 8.7 mrad amplitude [rad].
const SIGMA_ANALOG: f64 = 0.17 * 8.7e-3;
/// Random input disturbance: 1 % of a 6.3 V peak input, held per sample.
const Q_W: f64 = (0.01 * 6.3) * (0.01 * 6.3) * TS;
const LEVELS: [f64; 2] = [
    0.2 * std::f64::consts::PI / 180.0,
    0.65 * std::f64::consts::PI / 180.0,
];

fn drive_v(period: usize) -> f64 {
    let t = period as f64 * TS;
    6.3 + 1.1 * (2.0 * std::f64::consts::PI * 1100.0 * t).sin()
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// A symmetric square root (eigen-decomposition; exact at rank deficiency).
fn sqrt_psd(c: &M3) -> M3 {
    let e = SymmetricEigen::new(*c);
    let d = M3::from_diagonal(&e.eigenvalues.map(|l| l.max(0.0).sqrt()));
    e.eigenvectors * d * e.eigenvectors.transpose()
}

fn chi2(dof: f64, p: f64) -> f64 {
    ChiSquared::new(dof).unwrap().inverse_cdf(p)
}

/// One simulated slow period.
struct Period {
    u: f64,
    events: Vec<ThresholdEvent>,
    y: f64,
    truth: V3,
}

/// Simulate `periods` slow periods of the 3-state truth from `x0`.
fn simulate(
    rng: &mut ChaCha8Rng,
    m: &ContinuousModel<3, 1>,
    periods: usize,
    x0: V3,
) -> Vec<Period> {
    let cache = TickCache::new(m, TS / f64::from(N), 1).unwrap();
    let d1 = *cache.get(1).unwrap();
    let l1 = sqrt_psd(&d1.q);
    let mut x = x0;
    let mut tick = 0u64;
    let mut out = Vec::with_capacity(periods);
    for p in 0..periods {
        let u = drive_v(p);
        let mut events = Vec::new();
        for _ in 0..N {
            let w = l1 * V3::new(normal(rng), normal(rng), normal(rng));
            let xn = d1.a * x + d1.b * u + w;
            tick += 1;
            for (s, &level) in LEVELS.iter().enumerate() {
                let direction = if x[0] <= level && level < xn[0] {
                    1
                } else if x[0] >= level && level > xn[0] {
                    -1
                } else {
                    0
                };
                if direction != 0 {
                    events.push(ThresholdEvent {
                        tick,
                        sensor: s as u32,
                        level,
                        direction,
                    });
                }
            }
            x = xn;
        }
        let y = x[0] + SIGMA_ANALOG * normal(rng);
        out.push(Period {
            u,
            events,
            y,
            truth: x,
        });
    }
    out
}

fn config(m: ContinuousModel<3, 1>) -> AxisFilterConfig<3, 1> {
    AxisFilterConfig {
        model: m,
        tick_s: TS / f64::from(N),
        ticks_per_sample: N,
        c_analog: Row::<3>::new(1.0, 0.0, 0.0),
        r_analog: SIGMA_ANALOG * SIGMA_ANALOG,
        c_threshold: Row::<3>::new(1.0, 0.0, 0.0),
        update: ThresholdUpdate::TimingAware,
    }
}

/// Run the 3-state filter over `periods`, returning its nodes.
fn filter3(m: ContinuousModel<3, 1>, init: Gaussian<3>, periods: &[Period]) -> Vec<Node<3>> {
    let mut kf = ThresholdKalman::new(config(m), init, 0).unwrap();
    let mut nodes = Vec::new();
    for p in periods {
        kf.step(&SVector::<f64, 1>::new(p.u), &p.events, p.y, &mut nodes)
            .unwrap();
    }
    nodes
}

fn sample_nodes<const NX: usize>(nodes: &[Node<NX>]) -> impl Iterator<Item = &Node<NX>> {
    nodes.iter().filter(|n| n.kind == NodeKind::Sample)
}

fn nees(e: &V3, p: &M3) -> f64 {
    (e.transpose() * p.cholesky().unwrap().solve(e))[(0, 0)]
}

#[test]
fn input_bias_filter_and_smoother_are_consistent_where_the_model_is_right() {
    const SEEDS: u64 = 60;
    const PERIODS: usize = 400;
    // The bias wanders by ≈ 0.3 V over the 20 ms run; it starts at N(0, 0.5²).
    let q_b = 0.3 * 0.3 / (PERIODS as f64 * TS);
    let m = ContinuousModel::second_order_with_input_bias(FN_HZ, ZETA, GAIN_RAD_PER_V, Q_W, q_b)
        .unwrap();
    let p0 = M3::from_diagonal(&V3::new(1e-6, 25.0, 0.25));
    let mut nees_f = vec![0.0; PERIODS];
    let mut nees_s = vec![0.0; PERIODS];
    let mut nis_sum = 0.0;
    let mut nis_n = 0usize;
    let mut events = 0usize;
    for seed in 0..SEEDS {
        let mut rng = ChaCha8Rng::seed_from_u64(7000 + seed);
        let mean0 = V3::new(drive_v(0) * GAIN_RAD_PER_V, 0.0, 0.0);
        let x0 =
            mean0 + sqrt_psd(&p0) * V3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng));
        let periods = simulate(&mut rng, &m, PERIODS, x0);
        events += periods.iter().map(|p| p.events.len()).sum::<usize>();
        let nodes = filter3(m, Gaussian { x: mean0, p: p0 }, &periods);
        let cache = TickCache::new(&m, TS / f64::from(N), N as usize).unwrap();
        let smoothed = rts_smooth(&nodes, &cache).unwrap();
        let samples: Vec<usize> = nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| n.kind == NodeKind::Sample)
            .map(|(i, _)| i)
            .collect();
        assert_eq!(samples.len(), PERIODS);
        for (k, &i) in samples.iter().enumerate() {
            let e = periods[k].truth - nodes[i].posterior.x;
            nees_f[k] += nees(&e, &nodes[i].posterior.p);
            let es = periods[k].truth - smoothed[i].x;
            nees_s[k] += nees(&es, &smoothed[i].p);
            nis_sum += nodes[i].innovation.nis();
            nis_n += 1;
        }
    }
    assert!(
        events > 1000 * SEEDS as usize / 100,
        "the run must cross the levels: {events}"
    );
    let m_ = SEEDS as f64;
    let (lo, hi) = (chi2(3.0 * m_, 0.025) / m_, chi2(3.0 * m_, 0.975) / m_);
    for (name, v) in [("filter", &nees_f), ("smoother", &nees_s)] {
        // Skip the first 40 periods (2 ms, ~5 time constants of the prior).
        let v: Vec<f64> = v[40..].iter().map(|s| s / m_).collect();
        let inside = v.iter().filter(|x| (lo..=hi).contains(*x)).count() as f64 / v.len() as f64;
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        assert!(
            inside >= 0.90,
            "{name}: MC-average NEES must lie in the 95 % χ²(3·{SEEDS})/{SEEDS} interval \
             [{lo:.3}, {hi:.3}] for ≥ 90 % of periods: {inside:.3} (mean {mean:.3})"
        );
    }
    // Analog-sample NIS over every seed and period: mean 1 (χ² bounds, 99 %).
    let n = nis_n as f64;
    let nis = nis_sum / n;
    let (lo, hi) = (chi2(n, 0.005) / n, chi2(n, 0.995) / n);
    assert!(
        (lo..=hi).contains(&nis),
        "NIS {nis:.4} outside [{lo:.4}, {hi:.4}]"
    );
}

#[test]
fn input_bias_state_removes_the_rate_bias_of_a_constant_input_offset() {
    // Truth: a constant 0.3 V input offset (a slow tone, frozen over 20 ms).
    // The 2-state filter believes none; the 3-state one estimates it.
    const SEEDS: u64 = 20;
    const PERIODS: usize = 400;
    const OFFSET_V: f64 = 0.3;
    let truth_m =
        ContinuousModel::second_order_with_input_bias(FN_HZ, ZETA, GAIN_RAD_PER_V, Q_W, 0.0)
            .unwrap();
    let m3 = ContinuousModel::second_order_with_input_bias(FN_HZ, ZETA, GAIN_RAD_PER_V, Q_W, 1.0)
        .unwrap();
    let m2 = ContinuousModel::second_order(FN_HZ, ZETA, GAIN_RAD_PER_V, Q_W).unwrap();
    let (mut sum2, mut sum3) = (0.0, 0.0);
    let mut count = 0usize;
    for seed in 0..SEEDS {
        let mut rng = ChaCha8Rng::seed_from_u64(9100 + seed);
        let x0 = V3::new(drive_v(0) * GAIN_RAD_PER_V, 0.0, OFFSET_V);
        let periods = simulate(&mut rng, &truth_m, PERIODS, x0);
        let p0 = M3::from_diagonal(&V3::new(1e-6, 25.0, 1.0));
        let nodes3 = filter3(
            m3,
            Gaussian {
                x: V3::new(x0[0], 0.0, 0.0),
                p: p0,
            },
            &periods,
        );
        let cfg2 = AxisFilterConfig {
            model: m2,
            tick_s: TS / f64::from(N),
            ticks_per_sample: N,
            c_analog: Row::<2>::new(1.0, 0.0),
            r_analog: SIGMA_ANALOG * SIGMA_ANALOG,
            c_threshold: Row::<2>::new(1.0, 0.0),
            update: ThresholdUpdate::TimingAware,
        };
        let init2 = Gaussian {
            x: SVector::<f64, 2>::new(x0[0], 0.0),
            p: p0.fixed_view::<2, 2>(0, 0).into_owned(),
        };
        let mut kf2 = ThresholdKalman::new(cfg2, init2, 0).unwrap();
        let mut nodes2 = Vec::new();
        for p in &periods {
            kf2.step(&SVector::<f64, 1>::new(p.u), &p.events, p.y, &mut nodes2)
                .unwrap();
        }
        // The offset is recovered within 3σ at the end of the run.
        let end = sample_nodes(&nodes3).last().unwrap().posterior;
        let sd = end.p[(2, 2)].sqrt();
        assert!(
            (end.x[2] - OFFSET_V).abs() < 3.0 * sd && sd < 0.1,
            "seed {seed}: offset {:.4} ± {sd:.4} V against {OFFSET_V} V",
            end.x[2]
        );
        // Mean angle error over the second half: the 2-state filter carries
        // the offset's static deflection g·b, the 3-state filter does not.
        for (k, (n2, n3)) in sample_nodes(&nodes2).zip(sample_nodes(&nodes3)).enumerate() {
            if k >= PERIODS / 2 {
                sum2 += n2.posterior.x[0] - periods[k].truth[0];
                sum3 += n3.posterior.x[0] - periods[k].truth[0];
                count += 1;
            }
        }
    }
    let (bias2, bias3) = (sum2 / count as f64, sum3 / count as f64);
    let deflection = GAIN_RAD_PER_V * OFFSET_V;
    assert!(
        bias2.abs() > 0.2 * deflection,
        "the 2-state filter must show a bias from the offset: {bias2:e} rad (g·b = {deflection:e})"
    );
    assert!(
        bias3.abs() < 0.2 * bias2.abs(),
        "the input-bias state must remove ≥ 80 % of it: {bias3:e} against {bias2:e} rad"
    );
}
