//! Gyro calibration from threshold intervals, with no plant model (docs/design.md,
//! "Beyond the paper: calibration from threshold intervals").
//!
//! Between two threshold crossings at `t_a`, `t_b` of known levels `θ_a`, `θ_b`
//! a linear gyro `V = K ω + b` obeys, whatever the stage did in between,
//!
//! `∫_{t_a}^{t_b} (V − b) dt = K (θ_b − θ_a)`.
//!
//! Two refinements are exact to first order:
//! * a first-order gyro lag `τ` (`τ ẏ + y = u`, `u = K ω + b` the unlagged
//!   output) gives `∫u = ∫y + τ (y_b − y_a)`; `τ` is known or fitted (a
//!   constant clock offset between gyro and stage is the same column and is
//!   absorbed by a fitted `τ`);
//! * a gyro clock running fast by `ε` (gyro time `t_g = (1 + ε) t`, both clocks
//!   agreeing at `t = 0`) maps each interval to `[(1+ε)t_a, (1+ε)t_b]` on the
//!   gyro's time stamps and divides the integral by `1 + ε`; `ε` is given
//!   (exactly) or fitted by Gauss–Newton. To first order `ε` scales every
//!   integral by `1 − ε`, which is collinear with `K` and `b`, and adds the
//!   terms `ε (t_b V_b − t_a V_a)` of a time offset `ε t` that grows along the
//!   record; only these identify a fitted `ε`, so its σ falls with the record
//!   length and is large for short ones. Ignored, `ε` is a gain error of its
//!   own order (its exact share depends on the trajectory).
//!
//! Two methods share the quadrature of [`GyroRecord`]:
//! * [`calibrate_intervals`]: generalised least squares over consecutive
//!   intervals (this module);
//! * [`recursive::calibrate_recursive`]: a linear Kalman filter on
//!   `[θ, 1/K, b/K]` with the gyro as its input.
//!
//! ## Noise model and weights
//! A crossing recorded at `t_j` with a time error of standard deviation
//! `σ_t,j` (a clock of period `T_t` gives `T_t/√12`) moves each integral that
//! ends there by `(V(t_j) − b) δt_j`; the gyro's white sample noise adds
//! [`GyroRecord::noise_variance_v2_s2`] to each interval. The intervals are the
//! consecutive ones, `j → j+1`, so the gyro noise of different intervals is
//! independent while each crossing is shared by two intervals: the covariance
//! of the interval integrals is tridiagonal,
//!
//! `Σ_jj = s_j² + s_{j+1}² + g_j²`, `Σ_{j,j+1} = −s_{j+1}²`, `s_j = (V(t_j) − b̂) σ_t,j`,
//!
//! and the fit whitens by its banded Cholesky factor (generalised least
//! squares, `O(n)`). Crossing-time errors are assumed independent of each
//! other and of the gyro noise. `b̂` in the weights is iterated from the fit.

mod gyro;
pub mod recursive;

pub use gyro::{GyroRecord, MIN_SAMPLES, SamplingModel};

use nalgebra::{DMatrix, DVector};

use crate::{EstimationError, Result};

/// The sign of `θ̇` at a crossing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// `θ` crosses the level upwards.
    Rising,
    /// `θ` crosses the level downwards.
    Falling,
}

/// One threshold crossing, in the stage's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Crossing {
    /// Time of the crossing [s].
    pub time_s: f64,
    /// The threshold level crossed [rad]. Crossings of one level must carry
    /// the same value bit for bit: levels are told apart by equality.
    pub level_rad: f64,
    /// Which way the angle crossed.
    pub direction: Direction,
    /// Standard deviation of the time error [s]; `T_t/√12` for a crossing
    /// located on a clock of period `T_t`.
    pub time_std_s: f64,
}

/// The gyro's first-order lag `τ`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lag {
    /// Known lag [s] (0 for none); corrected as `∫u = ∫y + τ Δy`.
    Known(f64),
    /// Fitted with `K` and `b` (the column `−ΔV`).
    Fitted,
}

/// The gyro-vs-stage clock rate error `ε` [ppm]: gyro time `(1 + ε) t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// Given [ppm] (0 for synchronous clocks); applied exactly.
    Given(f64),
    /// Fitted by Gauss–Newton, starting from 0.
    Fitted,
}

/// Options of [`calibrate_intervals`] and of the recursive form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalConfig {
    /// The gyro lag. Default `Known(0.0)`: the gyro output is taken as the
    /// unlagged `K ω + b`, right for an anti-aliased output far above the
    /// motion; a 20 kHz gyro must have its `τ` given or fitted.
    pub lag: Lag,
    /// The clock error. Default `Given(0.0)`: gyro and stage share a clock,
    /// as in the twin.
    pub clock: Clock,
}

impl Default for IntervalConfig {
    fn default() -> Self {
        Self {
            lag: Lag::Known(0.0),
            clock: Clock::Given(0.0),
        }
    }
}

/// The residual of one interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalResidual {
    /// Start of the interval [s].
    pub start_s: f64,
    /// End of the interval [s].
    pub end_s: f64,
    /// `∫(V − b̂) dt + τ̂ ΔV − K̂ Δθ` [V·s].
    pub residual_v_s: f64,
    /// Its modelled standard deviation `√Σ_jj` [V·s] (neighbouring residuals
    /// are correlated through their shared crossing).
    pub std_v_s: f64,
}

/// The result of [`calibrate_intervals`].
#[derive(Debug, Clone, PartialEq)]
pub struct IntervalFit {
    /// Gain `K` [V/(rad/s)].
    pub gain_v_per_rad_s: f64,
    /// Bias `b` \[V\].
    pub bias_v: f64,
    /// Lag `τ` [s]: the given one, or the fitted one.
    pub lag_s: f64,
    /// Clock error `ε` [ppm]: the given one, or the fitted one.
    pub clock_error_ppm: f64,
    /// Standard deviation of `K` [V/(rad/s)].
    pub gain_std_v_per_rad_s: f64,
    /// Standard deviation of `b` \[V\].
    pub bias_std_v: f64,
    /// Standard deviation of a fitted `τ` [s]; `None` when given.
    pub lag_std_s: Option<f64>,
    /// Standard deviation of a fitted `ε` [ppm]; `None` when given.
    pub clock_std_ppm: Option<f64>,
    /// Covariance of the fitted parameters in the order `K` [V/(rad/s)],
    /// `b` \[V\], then `τ` [s] if fitted, then `ε` [ppm] if fitted.
    pub covariance: DMatrix<f64>,
    /// One residual per consecutive interval.
    pub residuals: Vec<IntervalResidual>,
    /// `χ²` of the whitened residuals; about `dof` when the noise model holds.
    pub chi2: f64,
    /// Degrees of freedom: intervals minus fitted parameters.
    pub dof: usize,
    /// Gauss–Newton / reweighting iterations used.
    pub iterations: usize,
}

/// Reweighting and Gauss–Newton iterations at most.
const MAX_ITERATIONS: usize = 30;

/// Calibrates `V = K ω + b` from the consecutive intervals between
/// `crossings` (in time order, stage clock) and the `gyro` record, by the
/// generalised least squares of the module doc:
///
/// `∫_{t_j}^{t_{j+1}} V dt + τ ΔV_j = K Δθ_j + b Δt_j`, weighted by `Σ⁻¹`.
///
/// Every crossing is used, transients included; intervals between two
/// crossings of one level (`Δθ = 0`) carry the bias.
///
/// Errors: a non-finite input (`NonFinite`); a negative `time_std_s`
/// (`InvalidParameter`); crossing times not strictly increasing
/// (`NotSorted`); one level crossed twice in one direction in a row
/// (`InconsistentCrossing`); fewer than two levels (`TooFewLevels`); fewer
/// intervals than unknowns plus one (`TooFewIntervals`); a crossing outside
/// the gyro record (`NotCovered`); a singular covariance, with no time error
/// and no gyro noise (`NotPositiveSemiDefinite`); a design that cannot
/// separate the unknowns (`SingularDesign`).
pub fn calibrate_intervals(
    crossings: &[Crossing],
    gyro: &GyroRecord,
    config: &IntervalConfig,
) -> Result<IntervalFit> {
    validate_crossings(crossings)?;
    let (lag_known_s, lag_fitted) = match config.lag {
        Lag::Known(tau) => (finite(tau, "lag_s")?, false),
        Lag::Fitted => (0.0, true),
    };
    let (eps, clock_fitted) = match config.clock {
        Clock::Given(ppm) => (finite(ppm, "clock_error_ppm")? * 1e-6, false),
        Clock::Fitted => (0.0, true),
    };
    let mut terms = Terms {
        lag_known_s,
        lag_fitted,
        clock_fitted,
        eps,
    };
    let p = terms.unknowns();
    let n = crossings.len() - 1;
    if n < p + 1 {
        return Err(EstimationError::TooFewIntervals {
            intervals: n,
            needed: p + 1,
        });
    }
    // First weights: the bias as the record's mean output (right for motion
    // that returns), refined by the fit.
    let mut bias_v = gyro.antiderivative_v_s(gyro.last_s())? / (gyro.last_s() - gyro.first_s());
    let mut iterations = 0;
    loop {
        iterations += 1;
        let ends = evaluate(crossings, gyro, terms.eps)?;
        let sys = System::build(crossings, gyro, &ends, bias_v, &terms)?;
        let sol = sys.solve()?;
        let new_bias_v = sol.beta[1];
        // The clock column is per ppm.
        let d_eps = if terms.clock_fitted {
            sol.beta[p - 1] * 1e-6
        } else {
            0.0
        };
        let converged =
            (new_bias_v - bias_v).abs() <= 1e-12 * (1.0 + bias_v.abs()) && d_eps.abs() <= 1e-14;
        bias_v = new_bias_v;
        terms.eps += d_eps;
        if (converged && iterations >= 2) || iterations >= MAX_ITERATIONS {
            return Ok(sol.into_fit(&sys, crossings, &terms, iterations));
        }
    }
}

/// The gyro at one crossing, on the gyro's clock.
#[derive(Debug, Clone, Copy)]
pub(crate) struct End {
    /// `F((1+ε) t)` [V·s].
    pub(crate) antiderivative_v_s: f64,
    /// `V((1+ε) t)` \[V\].
    pub(crate) value_v: f64,
}

/// The gyro's antiderivative and output at every crossing for a clock error `eps`.
pub(crate) fn evaluate(crossings: &[Crossing], gyro: &GyroRecord, eps: f64) -> Result<Vec<End>> {
    crossings
        .iter()
        .map(|c| {
            let tg = (1.0 + eps) * c.time_s;
            Ok(End {
                antiderivative_v_s: gyro.antiderivative_v_s(tg)?,
                value_v: gyro.value_v(tg)?,
            })
        })
        .collect()
}

/// `∫ V dt` over stage time between two crossings, from their [`End`]s.
pub(crate) fn stage_integral_v_s(a: &End, b: &End, eps: f64) -> f64 {
    (b.antiderivative_v_s - a.antiderivative_v_s) / (1.0 + eps)
}

fn finite(v: f64, name: &'static str) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(EstimationError::InvalidParameter {
            name,
            reason: format!("{v} is not finite"),
        })
    }
}

/// The checks both methods make on the crossings; returns nothing but errors.
pub(crate) fn validate_crossings(crossings: &[Crossing]) -> Result<()> {
    if crossings
        .iter()
        .any(|c| !(c.time_s.is_finite() && c.level_rad.is_finite() && c.time_std_s.is_finite()))
    {
        return Err(EstimationError::NonFinite { what: "crossings" });
    }
    if let Some(c) = crossings.iter().find(|c| c.time_std_s < 0.0) {
        return Err(EstimationError::InvalidParameter {
            name: "time_std_s",
            reason: format!("{} must be ≥ 0", c.time_std_s),
        });
    }
    if let Some(index) =
        (1..crossings.len()).find(|&i| crossings[i].time_s <= crossings[i - 1].time_s)
    {
        return Err(EstimationError::NotSorted {
            what: "crossing",
            index,
        });
    }
    // A continuous angle crosses each level alternately up and down.
    let mut last: Vec<(f64, Direction)> = Vec::new();
    for (index, c) in crossings.iter().enumerate() {
        match last.iter_mut().find(|(level, _)| *level == c.level_rad) {
            Some((_, dir)) if *dir == c.direction => {
                return Err(EstimationError::InconsistentCrossing {
                    index,
                    reason: "the level was last crossed in the same direction",
                });
            }
            Some((_, dir)) => *dir = c.direction,
            None => last.push((c.level_rad, c.direction)),
        }
    }
    if last.len() < 2 {
        return Err(EstimationError::TooFewLevels { levels: last.len() });
    }
    Ok(())
}

/// The whitened least-squares problem of one iteration.
#[derive(Debug)]
struct System {
    /// Interval observations `∫V + τ_known ΔV` [V·s].
    y: DVector<f64>,
    /// Design, one row per interval: `Δθ, Δt, [−ΔV], [−∂y/∂ε · 1e-6]`.
    x: DMatrix<f64>,
    /// Tridiagonal covariance: diagonal and first off-diagonal.
    diag: Vec<f64>,
    off: Vec<f64>,
}

/// The lag and clock terms of the model at one iteration of the fit.
#[derive(Debug, Clone, Copy)]
struct Terms {
    /// Known lag `τ` [s] (0 when fitted).
    lag_known_s: f64,
    /// `τ` is a column of the design.
    lag_fitted: bool,
    /// `ε` is a column of the design.
    clock_fitted: bool,
    /// The clock error of this iteration (given, or the current estimate).
    eps: f64,
}

impl Terms {
    /// Number of unknowns: `K, b`, then `τ` and `ε` where fitted.
    fn unknowns(&self) -> usize {
        2 + usize::from(self.lag_fitted) + usize::from(self.clock_fitted)
    }
}

impl System {
    fn build(
        crossings: &[Crossing],
        gyro: &GyroRecord,
        ends: &[End],
        bias_v: f64,
        terms: &Terms,
    ) -> Result<Self> {
        let Terms {
            lag_known_s,
            lag_fitted,
            clock_fitted,
            eps,
        } = *terms;
        let n = crossings.len() - 1;
        let p = terms.unknowns();
        let mut y = DVector::zeros(n);
        let mut x = DMatrix::zeros(n, p);
        let mut diag = vec![0.0; n];
        let mut off = vec![0.0; n.saturating_sub(1)];
        let s2: Vec<f64> = crossings
            .iter()
            .zip(ends)
            .map(|(c, e)| ((e.value_v - bias_v) * c.time_std_s).powi(2))
            .collect();
        for j in 0..n {
            let (ca, cb) = (&crossings[j], &crossings[j + 1]);
            let (ea, eb) = (&ends[j], &ends[j + 1]);
            let integral = stage_integral_v_s(ea, eb, eps);
            let dv = eb.value_v - ea.value_v;
            let dt = cb.time_s - ca.time_s;
            y[j] = integral + lag_known_s * dv;
            x[(j, 0)] = cb.level_rad - ca.level_rad;
            x[(j, 1)] = dt;
            let mut k = 2;
            if lag_fitted {
                x[(j, k)] = -dv;
                k += 1;
            }
            if clock_fitted {
                // ∂/∂ε of F((1+ε)t)/(1+ε) is (t V − F-difference/(1+ε))/(1+ε),
                // per ppm.
                let d = (cb.time_s * eb.value_v - ca.time_s * ea.value_v - integral) / (1.0 + eps);
                x[(j, k)] = -d * 1e-6;
            }
            diag[j] = s2[j] + s2[j + 1] + gyro.noise_variance_v2_s2(dt);
            if j + 1 < n {
                off[j] = -s2[j + 1];
            }
        }
        Ok(Self { y, x, diag, off })
    }

    /// Whitens by the banded Cholesky factor of `Σ` and solves by QR.
    fn solve(&self) -> Result<Solution> {
        let n = self.y.len();
        let p = self.x.ncols();
        // Σ = L Lᵀ with L lower bidiagonal: l_j on the diagonal, m_j below it.
        let mut l = vec![0.0; n];
        let mut m = vec![0.0; n.saturating_sub(1)];
        for j in 0..n {
            let d = self.diag[j] - if j > 0 { m[j - 1] * m[j - 1] } else { 0.0 };
            if !(d > 0.0 && d.is_finite()) {
                return Err(EstimationError::NotPositiveSemiDefinite {
                    what: "interval covariance (no time error and no gyro noise?)",
                });
            }
            l[j] = d.sqrt();
            if j + 1 < n {
                m[j] = self.off[j] / l[j];
            }
        }
        let whiten = |v: &mut [f64]| {
            for j in 0..n {
                let prev = if j > 0 { m[j - 1] * v[j - 1] } else { 0.0 };
                v[j] = (v[j] - prev) / l[j];
            }
        };
        let mut yw = self.y.clone();
        whiten(yw.as_mut_slice());
        let mut xw = self.x.clone();
        let mut scale = vec![0.0; p];
        for (k, s) in scale.iter_mut().enumerate() {
            let mut col = xw.column_mut(k);
            whiten(col.as_mut_slice());
            *s = col.norm();
            if !(*s > 0.0 && s.is_finite()) {
                return Err(EstimationError::SingularDesign {
                    what: "interval calibration",
                    reason: format!("column {k} is zero"),
                });
            }
            col /= *s;
        }
        let qr = xw.clone().qr();
        let r = qr.r();
        let rmax = (0..p).map(|k| r[(k, k)].abs()).fold(0.0, f64::max);
        if let Some(k) = (0..p).find(|&k| {
            let rkk = r[(k, k)].abs();
            !rkk.is_finite() || rkk <= 1e-10 * rmax
        }) {
            return Err(EstimationError::SingularDesign {
                what: "interval calibration",
                reason: format!("column {k} depends on the others (too few distinct intervals?)"),
            });
        }
        let mut qty = yw.clone();
        qr.q_tr_mul(&mut qty);
        let singular = || EstimationError::SingularDesign {
            what: "interval calibration",
            reason: "triangular solve failed".into(),
        };
        let beta_scaled = r
            .solve_upper_triangular(&qty.rows(0, p).into_owned())
            .ok_or_else(singular)?;
        let r_inv = r.clone().try_inverse().ok_or_else(singular)?;
        let cov_scaled = &r_inv * r_inv.transpose();
        let beta = DVector::from_fn(p, |k, _| beta_scaled[k] / scale[k]);
        let covariance = DMatrix::from_fn(p, p, |i, k| cov_scaled[(i, k)] / (scale[i] * scale[k]));
        let chi2 = (yw - &xw * beta_scaled).norm_squared();
        if !(beta.iter().chain(covariance.iter()).all(|v| v.is_finite()) && chi2.is_finite()) {
            return Err(EstimationError::NonFinite {
                what: "interval calibration",
            });
        }
        Ok(Solution {
            beta,
            covariance,
            chi2,
        })
    }
}

#[derive(Debug)]
struct Solution {
    beta: DVector<f64>,
    covariance: DMatrix<f64>,
    chi2: f64,
}

impl Solution {
    fn into_fit(
        self,
        sys: &System,
        crossings: &[Crossing],
        terms: &Terms,
        iterations: usize,
    ) -> IntervalFit {
        let p = self.beta.len();
        let fitted = &sys.x * &self.beta;
        let residuals = (0..sys.y.len())
            .map(|j| IntervalResidual {
                start_s: crossings[j].time_s,
                end_s: crossings[j + 1].time_s,
                residual_v_s: sys.y[j] - fitted[j],
                std_v_s: sys.diag[j].sqrt(),
            })
            .collect();
        let std = |k: usize| self.covariance[(k, k)].max(0.0).sqrt();
        let lag_index = terms.lag_fitted.then_some(2);
        IntervalFit {
            gain_v_per_rad_s: self.beta[0],
            bias_v: self.beta[1],
            lag_s: lag_index.map_or(terms.lag_known_s, |k| self.beta[k]),
            clock_error_ppm: terms.eps * 1e6,
            gain_std_v_per_rad_s: std(0),
            bias_std_v: std(1),
            lag_std_s: lag_index.map(std),
            clock_std_ppm: terms.clock_fitted.then(|| std(p - 1)),
            residuals,
            chi2: self.chi2,
            dof: sys.y.len() - p,
            iterations,
            covariance: self.covariance,
        }
    }
}
