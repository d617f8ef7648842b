//! The recursive form of interval calibration: a linear Kalman filter whose
//! input is the gyro and whose measurements are the threshold crossings.
//!
//! State `x = [θ, κ, β] = [θ, 1/K, b/K]` (rad, rad/(V·s)·s, rad/s). With the gyro
//! output `V` as a known input, `θ̇ = κ V − β` is linear in the state, so over
//! the interval `j` between crossings `j` and `j+1`
//!
//! `x⁻_{j+1} = A_j x_j`, `A_j = [[1, I_j, −Δt_j], [0, 1, 0], [0, 0, 1]]`,
//!
//! with `I_j = ∫V dt + τ ΔV` the quadrature of [`GyroRecord`] (lag- and
//! clock-corrected as in [`super::calibrate_intervals`]), and
//! `Q_j = diag(κ̂² g_j², 0, σ_b² κ̂² Δt_j)`: the gyro's sample noise `g_j²`
//! ([`GyroRecord::noise_variance_v2_s2`]) through `κ`, and the bias drift as a
//! random walk of `b` with intensity `σ_b²` [V²/s] (`β = b κ`).
//!
//! Each crossing is a timing-aware angle update (eq. 9 corrected, Joseph
//! form, [`crate::kalman::update`]): `θ = level` with `R = (ω̂ σ_t)²`,
//! `ω̂ = κ̂ V(t_j) − β̂` the predicted rate, since a time error `δt` is an angle
//! error `ω δt`. The first crossing sets `θ` (variance `R`); `κ` and `β` start
//! from a prior on `K` and `b`. With no drift and a broad prior this is the
//! recursive form of the batch fit and agrees with it (tests/interval.rs).

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::{Crossing, GyroRecord, evaluate, stage_integral_v_s, validate_crossings};
use crate::calibration::LinearGyro;
use crate::kalman::{Gaussian, Innovation, Row, congruence, update};
use crate::{EstimationError, Result};

/// Options of [`calibrate_recursive`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecursiveConfig {
    /// Prior gain [V/(rad/s)]. Default 0.091: the paper's ISZ-505.
    pub prior_gain_v_per_rad_s: f64,
    /// Prior gain standard deviation [V/(rad/s)]. Default 0.0091 (10 %): a
    /// datasheet tolerance, broad against what a second of data gives.
    pub prior_gain_std_v_per_rad_s: f64,
    /// Prior bias \[V\]. Default 1.35: the ISZ-505.
    pub prior_bias_v: f64,
    /// Prior bias standard deviation \[V\]. Default 0.1: broad.
    pub prior_bias_std_v: f64,
    /// Bias random-walk intensity `σ_b` [V/√s]. Default 0: a constant bias,
    /// which makes the filter the recursive form of the batch fit.
    pub bias_walk_v_per_sqrt_s: f64,
    /// Known gyro lag `τ` [s]. Default 0.
    pub lag_s: f64,
    /// Known clock error `ε` [ppm]. Default 0.
    pub clock_error_ppm: f64,
}

impl Default for RecursiveConfig {
    fn default() -> Self {
        let gyro = LinearGyro::ISZ_505;
        Self {
            prior_gain_v_per_rad_s: gyro.gain_v_per_rad_s,
            prior_gain_std_v_per_rad_s: 0.1 * gyro.gain_v_per_rad_s,
            prior_bias_v: gyro.bias_v,
            prior_bias_std_v: 0.1,
            bias_walk_v_per_sqrt_s: 0.0,
            lag_s: 0.0,
            clock_error_ppm: 0.0,
        }
    }
}

/// The estimate after one crossing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecursiveStep {
    /// Time of the crossing [s].
    pub time_s: f64,
    /// Gain `K = 1/κ` [V/(rad/s)].
    pub gain_v_per_rad_s: f64,
    /// Bias `b = β/κ` \[V\].
    pub bias_v: f64,
    /// Standard deviation of `K` [V/(rad/s)], to first order.
    pub gain_std_v_per_rad_s: f64,
    /// Standard deviation of `b` \[V\], to first order.
    pub bias_std_v: f64,
    /// The angle innovation [rad] and its variance [rad²].
    pub innovation: Innovation,
}

/// The result of [`calibrate_recursive`].
#[derive(Debug, Clone, PartialEq)]
pub struct RecursiveFit {
    /// The estimate after the last crossing.
    pub last: RecursiveStep,
    /// Covariance of `(K, b)` after the last crossing, to first order.
    pub covariance: Matrix2<f64>,
    /// The filter state `[θ, κ, β]` after the last crossing.
    pub state: Gaussian<3>,
    /// One step per crossing after the first.
    pub steps: Vec<RecursiveStep>,
}

/// Runs the filter of the module doc over `crossings` and `gyro`. Errors are
/// those of [`super::calibrate_intervals`] for the inputs (`NonFinite`,
/// `NotSorted`, `InconsistentCrossing`, `TooFewLevels`, `TooFewIntervals`
/// below 3 intervals, `NotCovered`), `InvalidParameter` for a bad prior, and
/// the filter's own numerical errors.
pub fn calibrate_recursive(
    crossings: &[Crossing],
    gyro: &GyroRecord,
    config: &RecursiveConfig,
) -> Result<RecursiveFit> {
    validate_crossings(crossings)?;
    let n = crossings.len() - 1;
    if n < 3 {
        return Err(EstimationError::TooFewIntervals {
            intervals: n,
            needed: 3,
        });
    }
    let c = config;
    let positive = [
        ("prior_gain_v_per_rad_s", c.prior_gain_v_per_rad_s.abs()),
        ("prior_gain_std_v_per_rad_s", c.prior_gain_std_v_per_rad_s),
        ("prior_bias_std_v", c.prior_bias_std_v),
    ];
    for (name, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(EstimationError::InvalidParameter {
                name,
                reason: format!("{v} must be finite and > 0"),
            });
        }
    }
    for (name, v) in [
        ("prior_bias_v", c.prior_bias_v),
        ("bias_walk_v_per_sqrt_s", c.bias_walk_v_per_sqrt_s),
        ("lag_s", c.lag_s),
        ("clock_error_ppm", c.clock_error_ppm),
    ] {
        if !v.is_finite() {
            return Err(EstimationError::InvalidParameter {
                name,
                reason: format!("{v} is not finite"),
            });
        }
    }
    let eps = c.clock_error_ppm * 1e-6;
    let ends = evaluate(crossings, gyro, eps)?;

    // Prior on (κ, β) = (1/K, b/K) by first-order propagation of (K, b).
    let (k0, b0) = (c.prior_gain_v_per_rad_s, c.prior_bias_v);
    let j0 = Matrix2::new(-1.0 / (k0 * k0), 0.0, -b0 / (k0 * k0), 1.0 / k0);
    let p_kb = Matrix2::from_diagonal(&Vector2::new(
        c.prior_gain_std_v_per_rad_s.powi(2),
        c.prior_bias_std_v.powi(2),
    ));
    let p_kappa_beta = congruence(&j0, &p_kb);
    let (kappa0, beta0) = (1.0 / k0, b0 / k0);
    let rate0 = kappa0 * ends[0].value_v - beta0;
    let mut p = Matrix3::zeros();
    p[(0, 0)] = (rate0 * crossings[0].time_std_s).powi(2);
    p.fixed_view_mut::<2, 2>(1, 1).copy_from(&p_kappa_beta);
    let mut g = Gaussian {
        x: Vector3::new(crossings[0].level_rad, kappa0, beta0),
        p,
    };
    let c_theta = Row::<3>::new(1.0, 0.0, 0.0);
    let walk_v2_per_s = c.bias_walk_v_per_sqrt_s.powi(2);
    let mut steps = Vec::with_capacity(n);
    for j in 0..n {
        let (ca, cb) = (&crossings[j], &crossings[j + 1]);
        let (ea, eb) = (&ends[j], &ends[j + 1]);
        let dt = cb.time_s - ca.time_s;
        let integral = stage_integral_v_s(ea, eb, eps) + c.lag_s * (eb.value_v - ea.value_v);
        let a = Matrix3::new(1.0, integral, -dt, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let kappa = g.x[1];
        let mut q = Matrix3::zeros();
        q[(0, 0)] = kappa * kappa * gyro.noise_variance_v2_s2(dt);
        q[(2, 2)] = walk_v2_per_s * kappa * kappa * dt;
        let predicted = Gaussian {
            x: a * g.x,
            p: congruence(&a, &g.p) + q,
        };
        let rate = predicted.x[1] * eb.value_v - predicted.x[2];
        let r = (rate * cb.time_std_s).powi(2);
        let (next, innovation) = update(&predicted, &c_theta, cb.level_rad, r, "interval filter")?;
        g = next;
        let (gain, bias, cov) = gain_bias(&g)?;
        steps.push(RecursiveStep {
            time_s: cb.time_s,
            gain_v_per_rad_s: gain,
            bias_v: bias,
            gain_std_v_per_rad_s: cov[(0, 0)].max(0.0).sqrt(),
            bias_std_v: cov[(1, 1)].max(0.0).sqrt(),
            innovation,
        });
    }
    let (_, _, covariance) = gain_bias(&g)?;
    let last = *steps.last().ok_or(EstimationError::TooFewIntervals {
        intervals: 0,
        needed: 3,
    })?;
    Ok(RecursiveFit {
        last,
        covariance,
        state: g,
        steps,
    })
}

/// `(K, b) = (1/κ, β/κ)` and their covariance `J P J'` to first order.
fn gain_bias(g: &Gaussian<3>) -> Result<(f64, f64, Matrix2<f64>)> {
    let (kappa, beta) = (g.x[1], g.x[2]);
    if !(kappa.is_finite() && kappa != 0.0) {
        return Err(EstimationError::NonFinite {
            what: "interval filter 1/K",
        });
    }
    let j = Matrix2::new(
        -1.0 / (kappa * kappa),
        0.0,
        -beta / (kappa * kappa),
        1.0 / kappa,
    );
    let p: Matrix2<f64> = g.p.fixed_view::<2, 2>(1, 1).into_owned();
    Ok((1.0 / kappa, beta / kappa, congruence(&j, &p)))
}
