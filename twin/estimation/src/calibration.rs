//! Gyroscope calibration from stage rate estimates (paper section IV-D).

/// The linear gyroscope of eq. 21: `V_out = K ω + V_b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearGyro {
    /// Gain `K` [V/(rad/s)].
    pub gain_v_per_rad_s: f64,
    /// Bias `V_b` \[V\].
    pub bias_v: f64,
}

impl LinearGyro {
    /// The ISZ-505 of the paper: 91 mV/(rad/s), 1.35 V.
    pub const ISZ_505: Self = Self {
        gain_v_per_rad_s: 0.091,
        bias_v: 1.35,
    };

    /// Eq. 21.
    pub fn output_v(&self, rate_rad_s: f64) -> f64 {
        self.gain_v_per_rad_s * rate_rad_s + self.bias_v
    }
}

/// Two-point calibration (eq. 22): from outputs `v1, v2` read at true rates
/// whose estimates are `w1_est, w2_est`, `K̂ = (V₁ − V₂)/(ω̂₁ − ω̂₂)` and
/// `V̂_b = V₁ − K̂ ω̂₁`. `None` when the two rate estimates coincide or an
/// input is not finite.
pub fn two_point(v1: f64, v2: f64, w1_est: f64, w2_est: f64) -> Option<LinearGyro> {
    let dw = w1_est - w2_est;
    if dw == 0.0 || !dw.is_finite() {
        return None;
    }
    let k = (v1 - v2) / dw;
    let gyro = LinearGyro {
        gain_v_per_rad_s: k,
        bias_v: v1 - k * w1_est,
    };
    // A non-finite output or a quotient that overflowed: no calibration.
    (gyro.gain_v_per_rad_s.is_finite() && gyro.bias_v.is_finite()).then_some(gyro)
}

/// Implied relative gain error of a two-point calibration (eq. 23 corrected):
/// `√(e₁² + e₂²) / |ω₁ − ω₂|`, with `e` the cycle-averaged velocity errors at
/// the two chosen rates `ω`.
pub fn implied_scale_error(e1: f64, e2: f64, w1: f64, w2: f64) -> f64 {
    (e1 * e1 + e2 * e2).sqrt() / (w1 - w2).abs()
}

/// A weighted least-squares line `V = K ω + V_b` through many phases.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    /// The fitted gyro.
    pub gyro: LinearGyro,
    /// Formal variance of `K` from the weights, `Σw / Δ` [(V/(rad/s))²]
    /// (valid when `wᵢ = 1/σᵢ²` of the voltage residuals).
    pub gain_variance: f64,
    /// Points used.
    pub points: usize,
}

/// Weighted least squares over `(ω̂ᵢ, Vᵢ, wᵢ)`: minimises `Σ wᵢ (Vᵢ − K ω̂ᵢ − V_b)²`
/// (normal equations of a straight line, in closed form:
/// `Δ = S·Sωω − Sω²`, `K = (S·SωV − Sω·SV)/Δ`, `V_b = (Sωω·SV − Sω·SωV)/Δ`,
/// var(K) = `S/Δ`). `None` with fewer than two distinct rates, a
/// non-positive weight or a non-finite value.
pub fn weighted_line_fit(points: &[(f64, f64, f64)]) -> Option<LineFit> {
    if points.len() < 2 || points.iter().any(|p| !(p.2 > 0.0 && p.2.is_finite())) {
        return None;
    }
    let (mut s, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y, w) in points {
        s += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
    }
    let delta = s * sxx - sx * sx;
    if !(delta > 0.0 && delta.is_finite()) {
        return None;
    }
    let fit = LineFit {
        gyro: LinearGyro {
            gain_v_per_rad_s: (s * sxy - sx * sy) / delta,
            bias_v: (sxx * sy - sx * sxy) / delta,
        },
        gain_variance: s / delta,
        points: points.len(),
    };
    // A non-finite output (a NaN or infinite voltage): no fit.
    (fit.gyro.gain_v_per_rad_s.is_finite() && fit.gyro.bias_v.is_finite()).then_some(fit)
}

/// An ordinary least-squares fit `y = X β + e` with heteroscedasticity- and
/// autocorrelation-consistent standard errors.
#[derive(Debug, Clone, PartialEq)]
pub struct MultiFit {
    /// Coefficients `β`, one per design column.
    pub coef: Vec<f64>,
    /// Standard errors of `β` (Newey–West, Bartlett kernel).
    pub std: Vec<f64>,
    /// RMS residual.
    pub residual_rms: f64,
    /// Rows used.
    pub points: usize,
}

/// Least squares of `y` on the design columns `columns` (each as long as `y`;
/// include a column of ones for an intercept): `β = (XᵀX)⁻¹ Xᵀ y`, with the
/// Newey–West covariance `(XᵀX)⁻¹ S (XᵀX)⁻¹`,
/// `S = Σ_{|l| ≤ L} (1 − |l|/(L+1)) Σ_t (x_t e_t)(x_{t−l} e_{t−l})ᵀ`, so
/// residuals correlated over up to `lag = L` rows (a smoother's errors, a
/// band-limited gyro noise) do not make the errors look smaller than they
/// are. `None` with fewer rows than columns plus one, mismatched lengths, a
/// non-finite value, or a singular (collinear) design.
pub fn least_squares_hac(columns: &[&[f64]], y: &[f64], lag: usize) -> Option<MultiFit> {
    use nalgebra::{DMatrix, DVector};
    let p = columns.len();
    let n = y.len();
    if p == 0 || n <= p || columns.iter().any(|c| c.len() != n) {
        return None;
    }
    if y.iter()
        .chain(columns.iter().flat_map(|c| c.iter()))
        .any(|v| !v.is_finite())
    {
        return None;
    }
    let x = DMatrix::from_fn(n, p, |t, k| columns[k][t]);
    let xtx = x.transpose() * &x;
    let inv = xtx.clone().cholesky()?.inverse();
    let beta = &inv * (x.transpose() * DVector::from_column_slice(y));
    let e = DVector::from_column_slice(y) - &x * &beta;
    // Scores g_t = x_t e_t.
    let g = DMatrix::from_fn(n, p, |t, k| x[(t, k)] * e[t]);
    let mut s = g.transpose() * &g;
    for l in 1..=lag.min(n - 1) {
        let w = 1.0 - l as f64 / (lag as f64 + 1.0);
        let a = g.rows(l, n - l);
        let b = g.rows(0, n - l);
        let c = a.transpose() * b;
        s += (&c + c.transpose()) * w;
    }
    let cov = &inv * s * &inv;
    let std: Vec<f64> = (0..p).map(|k| cov[(k, k)].max(0.0).sqrt()).collect();
    let coef: Vec<f64> = beta.iter().copied().collect();
    if coef.iter().chain(&std).any(|v| !v.is_finite()) {
        return None;
    }
    Some(MultiFit {
        coef,
        std,
        residual_rms: (e.norm_squared() / n as f64).sqrt(),
        points: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_squares_recovers_an_exact_plane_and_rejects_collinear_designs() {
        let n = 200;
        let a: Vec<f64> = (0..n).map(|t| (0.3 * t as f64).sin()).collect();
        let b: Vec<f64> = (0..n).map(|t| (0.17 * t as f64).cos()).collect();
        let one = vec![1.0; n];
        let y: Vec<f64> = (0..n).map(|t| 1.35 + 0.091 * a[t] - 0.002 * b[t]).collect();
        let f = least_squares_hac(&[&one, &a, &b], &y, 5);
        let Some(f) = f else { panic!("fit failed") };
        for (c, t) in f.coef.iter().zip([1.35, 0.091, -0.002]) {
            assert!((c - t).abs() < 1e-12, "{c} vs {t}");
        }
        assert!(f.std.iter().all(|s| *s < 1e-12));
        let twice: Vec<f64> = a.iter().map(|v| 2.0 * v).collect();
        assert!(least_squares_hac(&[&one, &a, &twice], &y, 5).is_none());
    }
}
