//! A gyro record and the quadratures that integrate it exactly for its
//! sampling model.
//!
//! Everything is expressed through the antiderivative `F(t) = ∫_{t₀}^{t} V dt`
//! of the gyro output: an interval's integral is `F(t_b) − F(t_a)` and the
//! output at a crossing is `V(t) = F'(t)`, so the partial samples at each end of
//! an interval are handled by the same model as the whole ones.

use crate::{EstimationError, Result};

/// How the samples of a [`GyroRecord`] relate to the continuous output `V(t)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SamplingModel {
    /// Sample `i` is the point value `V(tᵢ)`, and `V` is linear between
    /// samples. Integrated by the trapezoid rule, partial samples by the
    /// trapezoid of the interpolated end value. Exact when `V` is piecewise
    /// linear with its kinks at the sample times; otherwise the error per
    /// sample is `−h³ V''/12`.
    PointLinear,
    /// Sample `i` is the point value `V(tᵢ)`; on `[tᵢ, tᵢ₊₁]`, `V` is the cubic
    /// through samples `i−1 … i+2` (shifted inwards at the record's ends).
    /// Each piece is integrated by two-point Gauss–Legendre, which is exact for
    /// cubics, so the quadrature is exact whenever `V` is a cubic polynomial
    /// over each four-sample stencil; otherwise its error is `O(h⁵ V⁽⁴⁾)` per
    /// sample. Do not use it across kinks of `V` (a held input seen by a
    /// wide-band gyro): there a phase-locked sample rate aliases into a fixed
    /// bias.
    PointCubic,
    /// An integrating ADC: sample `i ≥ 1` is the mean of `V` over its window
    /// `(tᵢ₋₁, tᵢ]` (its time stamp is the window's end); the value of sample 0
    /// is not used, its time starts the record. `F` at every window boundary
    /// is then exact for any `V`, so whole samples are integrated exactly. For
    /// the partial samples at an interval's ends, `F` on `[tᵢ, tᵢ₊₁]` is the
    /// cubic through `F` at the boundaries `i−1 … i+2`: exact when `V` is a
    /// quadratic over those three windows, with an error `O(h⁴ V⁽³⁾)` per end
    /// otherwise. `V(t) = F'(t)` of that cubic.
    IntegratingAdc,
}

/// A validated gyro record with its antiderivative at the sample times.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroRecord {
    time_s: Vec<f64>,
    value_v: Vec<f64>,
    model: SamplingModel,
    noise_std_v: f64,
    /// `F(tᵢ)` [V·s], `F(t₀) = 0`.
    cumulative_v_s: Vec<f64>,
}

/// The fewest samples a record may have: one four-point stencil.
pub const MIN_SAMPLES: usize = 4;

impl GyroRecord {
    /// A record of samples `value_v` [V] at `time_s` [s] (strictly
    /// increasing, in the gyro's clock), under `model`, with a white noise of
    /// standard deviation `noise_std_v` [V] on each sample (0 for a noiseless
    /// record). Errors: mismatched lengths or fewer than [`MIN_SAMPLES`]
    /// samples (`InvalidParameter`), a non-finite value (`NonFinite`), times
    /// not strictly increasing (`NotSorted`).
    pub fn new(
        time_s: Vec<f64>,
        value_v: Vec<f64>,
        model: SamplingModel,
        noise_std_v: f64,
    ) -> Result<Self> {
        if time_s.len() != value_v.len() {
            return Err(EstimationError::InvalidParameter {
                name: "gyro samples",
                reason: format!("{} times but {} values", time_s.len(), value_v.len()),
            });
        }
        if time_s.len() < MIN_SAMPLES {
            return Err(EstimationError::InvalidParameter {
                name: "gyro samples",
                reason: format!("{} samples, at least {MIN_SAMPLES} needed", time_s.len()),
            });
        }
        if time_s.iter().chain(&value_v).any(|v| !v.is_finite()) {
            return Err(EstimationError::NonFinite {
                what: "gyro samples",
            });
        }
        if !(noise_std_v.is_finite() && noise_std_v >= 0.0) {
            return Err(EstimationError::InvalidParameter {
                name: "noise_std_v",
                reason: format!("{noise_std_v} must be finite and ≥ 0"),
            });
        }
        if let Some(index) = (1..time_s.len()).find(|&i| time_s[i] <= time_s[i - 1]) {
            return Err(EstimationError::NotSorted {
                what: "gyro sample",
                index,
            });
        }
        let mut record = Self {
            cumulative_v_s: vec![0.0; time_s.len()],
            time_s,
            value_v,
            model,
            noise_std_v,
        };
        for i in 1..record.time_s.len() {
            let (t0, t1) = (record.time_s[i - 1], record.time_s[i]);
            let piece = match model {
                SamplingModel::PointLinear => {
                    0.5 * (t1 - t0) * (record.value_v[i - 1] + record.value_v[i])
                }
                SamplingModel::PointCubic => record.cubic_integral(i - 1, t1),
                SamplingModel::IntegratingAdc => (t1 - t0) * record.value_v[i],
            };
            record.cumulative_v_s[i] = record.cumulative_v_s[i - 1] + piece;
        }
        Ok(record)
    }

    /// The sampling model.
    pub fn model(&self) -> SamplingModel {
        self.model
    }

    /// Start of the record [s]: the first sample, or for an integrating ADC
    /// the start of the first window.
    pub fn first_s(&self) -> f64 {
        self.time_s[0]
    }

    /// End of the record [s].
    pub fn last_s(&self) -> f64 {
        self.time_s[self.time_s.len() - 1]
    }

    /// Mean sample interval [s].
    pub fn mean_interval_s(&self) -> f64 {
        (self.last_s() - self.first_s()) / (self.time_s.len() - 1) as f64
    }

    /// Per-sample noise standard deviation [V].
    pub fn noise_std_v(&self) -> f64 {
        self.noise_std_v
    }

    /// The variance [(V·s)²] that the sample noise gives the integral over a
    /// span of `duration_s`: `σ_V² h̄ Δt`, with `h̄` the mean sample interval
    /// (`Δt/h̄` windows of weight `h̄`). Exact for whole windows of an
    /// integrating ADC and for interior trapezoids; the partial samples at the
    /// ends and the cubic stencils redistribute the weights slightly, which
    /// this neglects. Disjoint spans are treated as independent.
    pub fn noise_variance_v2_s2(&self, duration_s: f64) -> f64 {
        self.noise_std_v * self.noise_std_v * self.mean_interval_s() * duration_s
    }

    /// `F(t) = ∫_{t₀}^{t} V dt` [V·s] under the sampling model. Error
    /// `NotCovered` outside the record.
    pub fn antiderivative_v_s(&self, t_s: f64) -> Result<f64> {
        let i = self.segment(t_s)?;
        Ok(match self.model {
            SamplingModel::PointLinear => {
                let v = self.linear_value(i, t_s);
                self.cumulative_v_s[i] + 0.5 * (t_s - self.time_s[i]) * (self.value_v[i] + v)
            }
            SamplingModel::PointCubic => self.cumulative_v_s[i] + self.cubic_integral(i, t_s),
            SamplingModel::IntegratingAdc => {
                let j0 = stencil(i, self.time_s.len());
                let base = self.cumulative_v_s[j0];
                base + lagrange(
                    &self.time_s[j0..j0 + 4],
                    |k| self.cumulative_v_s[j0 + k] - base,
                    t_s,
                )
                .0
            }
        })
    }

    /// `V(t)` [V] under the sampling model. Error `NotCovered` outside the
    /// record.
    pub fn value_v(&self, t_s: f64) -> Result<f64> {
        let i = self.segment(t_s)?;
        Ok(match self.model {
            SamplingModel::PointLinear => self.linear_value(i, t_s),
            SamplingModel::PointCubic => {
                let j0 = stencil(i, self.time_s.len());
                lagrange(&self.time_s[j0..j0 + 4], |k| self.value_v[j0 + k], t_s).0
            }
            SamplingModel::IntegratingAdc => {
                let j0 = stencil(i, self.time_s.len());
                let base = self.cumulative_v_s[j0];
                lagrange(
                    &self.time_s[j0..j0 + 4],
                    |k| self.cumulative_v_s[j0 + k] - base,
                    t_s,
                )
                .1
            }
        })
    }

    /// `∫_{a}^{b} V dt` [V·s].
    pub fn integral_v_s(&self, a_s: f64, b_s: f64) -> Result<f64> {
        Ok(self.antiderivative_v_s(b_s)? - self.antiderivative_v_s(a_s)?)
    }

    /// The segment `i` with `tᵢ ≤ t ≤ tᵢ₊₁`.
    fn segment(&self, t_s: f64) -> Result<usize> {
        let (first_s, last_s) = (self.first_s(), self.last_s());
        if !(t_s >= first_s && t_s <= last_s) {
            return Err(EstimationError::NotCovered {
                what: "gyro",
                time_s: t_s,
                first_s,
                last_s,
            });
        }
        let after = self.time_s.partition_point(|&ti| ti <= t_s);
        Ok(after.saturating_sub(1).min(self.time_s.len() - 2))
    }

    fn linear_value(&self, i: usize, t_s: f64) -> f64 {
        let (t0, t1) = (self.time_s[i], self.time_s[i + 1]);
        let w = (t_s - t0) / (t1 - t0);
        self.value_v[i] + w * (self.value_v[i + 1] - self.value_v[i])
    }

    /// `∫_{tᵢ}^{t} p dt` of segment `i`'s cubic, by two-point Gauss–Legendre
    /// (exact for cubics).
    fn cubic_integral(&self, i: usize, t_s: f64) -> f64 {
        let j0 = stencil(i, self.time_s.len());
        let nodes = &self.time_s[j0..j0 + 4];
        let half = 0.5 * (t_s - self.time_s[i]);
        let mid = self.time_s[i] + half;
        let d = half / 3f64.sqrt();
        let p = |t| lagrange(nodes, |k| self.value_v[j0 + k], t).0;
        half * (p(mid - d) + p(mid + d))
    }
}

/// First node of the four-point stencil of segment `i` of `n` nodes.
fn stencil(i: usize, n: usize) -> usize {
    i.saturating_sub(1).min(n - 4)
}

/// The cubic through `(x_k, y(k))`, k = 0..4, and its derivative, at `t`.
fn lagrange(x: &[f64], y: impl Fn(usize) -> f64, t: f64) -> (f64, f64) {
    let (mut value, mut slope) = (0.0, 0.0);
    for k in 0..4 {
        let mut denom = 1.0;
        let mut prod = 1.0;
        let mut dprod = 0.0;
        for m in (0..4).filter(|&m| m != k) {
            denom *= x[k] - x[m];
            // d/dt of Π (t − x_m) by the product rule, accumulated.
            dprod = dprod * (t - x[m]) + prod;
            prod *= t - x[m];
        }
        let yk = y(k);
        value += yk * prod / denom;
        slope += yk * dprod / denom;
    }
    (value, slope)
}
