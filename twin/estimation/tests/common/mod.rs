//! Helpers shared by the integration tests: the paper's single-axis model, a
//! seeded Gaussian sampler and a tick-by-tick truth simulator that detects
//! threshold crossings on the tick grid (eq. 6). Nothing here calls the filter.
#![allow(dead_code, clippy::unwrap_used)]

use nalgebra::{SMatrix, SVector};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use twin_estimation::discretise::{ContinuousModel, Discrete, TickCache};
use twin_estimation::kalman::Row;
use twin_estimation::threshold::{AxisFilterConfig, ThresholdEvent, ThresholdUpdate};

pub(crate) type V2 = SVector<f64, 2>;
pub(crate) type M2 = SMatrix<f64, 2, 2>;

/// Section IV: f_n ≈ 1.2 kHz, ζ = 0.05; gain 1.379e-3 rad/V (79 mdeg/V).
pub(crate) const FN_HZ: f64 = 1200.0;
pub(crate) const ZETA: f64 = 0.05;
pub(crate) const GAIN_RAD_PER_V: f64 = 1.379e-3;
/// Slow sample period T_s [s].
pub(crate) const TS: f64 = 50e-6;
/// Analog noise: 17 % of an 8.7 mrad (0.5°) amplitude, as a variance [rad²].
pub(crate) const R_ANALOG: f64 = (0.17 * 8.7e-3) * (0.17 * 8.7e-3);
/// Threshold levels 0.2° and 0.65° [rad].
pub(crate) const LEVELS: [f64; 2] = [
    0.2 * std::f64::consts::PI / 180.0,
    0.65 * std::f64::consts::PI / 180.0,
];

pub(crate) fn omega_n() -> f64 {
    2.0 * std::f64::consts::PI * FN_HZ
}

pub(crate) fn model(q_v2_s: f64) -> ContinuousModel<2, 1> {
    ContinuousModel::second_order(FN_HZ, ZETA, GAIN_RAD_PER_V, q_v2_s).unwrap()
}

pub(crate) fn row(a: f64, b: f64) -> Row<2> {
    Row::<2>::new(a, b)
}

/// `diag(1, 1/ω_n)`: maps `[θ, θ̇]` to `[θ, θ̇/ω_n]`, both in rad, so that
/// matrix norms weigh both states alike.
pub(crate) fn scaling() -> M2 {
    M2::new(1.0, 0.0, 0.0, 1.0 / omega_n())
}

/// `‖S X S‖_F` with `S` of [`scaling`].
pub(crate) fn scaled_norm(x: &M2) -> f64 {
    let s = scaling();
    (s * x * s).norm()
}

pub(crate) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// Lower Cholesky factor of a 2×2 symmetric PSD matrix (works at rank 1).
pub(crate) fn chol2(c: &M2) -> M2 {
    let l11 = c[(0, 0)].max(0.0).sqrt();
    let l21 = if l11 > 0.0 { c[(1, 0)] / l11 } else { 0.0 };
    let l22 = (c[(1, 1)] - l21 * l21).max(0.0).sqrt();
    M2::new(l11, 0.0, l21, l22)
}

/// A draw from `N(mean, cov)`.
pub(crate) fn gaussian(rng: &mut ChaCha8Rng, mean: &V2, cov: &M2) -> V2 {
    let z = V2::new(normal(rng), normal(rng));
    mean + chol2(cov) * z
}

pub(crate) fn config(
    q_v2_s: f64,
    ticks_per_sample: u32,
    c_threshold: Row<2>,
    update: ThresholdUpdate,
) -> AxisFilterConfig<2, 1> {
    AxisFilterConfig {
        model: model(q_v2_s),
        tick_s: TS / f64::from(ticks_per_sample),
        ticks_per_sample,
        c_analog: row(1.0, 0.0),
        r_analog: R_ANALOG,
        c_threshold,
        update,
    }
}

/// A sinusoidal drive near resonance with an offset, so that the angle swings
/// roughly between 0 and 1° and crosses both [`LEVELS`].
pub(crate) fn drive_v(period: usize) -> f64 {
    let t = period as f64 * TS;
    6.3 + 1.1 * (2.0 * std::f64::consts::PI * 1100.0 * t).sin()
}

/// One simulated slow period.
#[derive(Debug, Clone)]
pub(crate) struct Period {
    /// Input held over the period [V].
    pub u: f64,
    /// Threshold events detected on the tick grid, in time order.
    pub events: Vec<ThresholdEvent>,
    /// True state at each event tick.
    pub truth_events: Vec<V2>,
    /// Analog sample at the period's end.
    pub y: f64,
    /// True state at the period's end.
    pub truth_sample: V2,
}

/// Simulate the truth tick by tick with the exact one-tick discretisation
/// (noise `N(0, Q(1))` per tick, the semigroup of the `N`-tick model), detect
/// crossings of `levels` by `c_t x` per eq. 6 (rising `y(n−1) ≤ y₀ < y(n)`,
/// falling `y(n−1) ≥ y₀ > y(n)`) and sample `c_p x + v` every `n` ticks.
#[allow(clippy::too_many_arguments)]
pub(crate) fn simulate(
    rng: &mut ChaCha8Rng,
    m: &ContinuousModel<2, 1>,
    n: u32,
    c_t: &Row<2>,
    levels: &[f64],
    periods: usize,
    x0: V2,
    u_of: impl Fn(usize) -> f64,
) -> Vec<Period> {
    let cache = TickCache::new(m, TS / f64::from(n), 1).unwrap();
    let d1: Discrete<2, 1> = *cache.get(1).unwrap();
    let l1 = chol2(&d1.q);
    let mut x = x0;
    let mut out = Vec::with_capacity(periods);
    let mut tick = 0u64;
    for p in 0..periods {
        let u = u_of(p);
        let mut events = Vec::new();
        let mut truth_events = Vec::new();
        for _ in 0..n {
            let w = l1 * V2::new(normal(rng), normal(rng));
            let xn = d1.a * x + d1.b * u + w;
            tick += 1;
            let (y0, y1) = ((c_t * x)[(0, 0)], (c_t * xn)[(0, 0)]);
            for (s, &lv) in levels.iter().enumerate() {
                let dir = if y0 <= lv && lv < y1 {
                    1
                } else if y0 >= lv && lv > y1 {
                    -1
                } else {
                    0
                };
                if dir != 0 {
                    events.push(ThresholdEvent {
                        tick,
                        sensor: s as u32,
                        level: lv,
                        direction: dir,
                    });
                    truth_events.push(xn);
                }
            }
            x = xn;
        }
        let y = x[0] + R_ANALOG.sqrt() * normal(rng);
        out.push(Period {
            u,
            events,
            truth_events,
            y,
            truth_sample: x,
        });
    }
    out
}
