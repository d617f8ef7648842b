//! Gyroscope calibration from stage rate estimates (paper section IV-D).

/// The linear gyroscope of eq. 21: `V_out = K ω + V_b`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearGyro {
    /// Gain `K` [V/(rad/s)].
    pub gain_v_per_rad_s: f64,
    /// Bias `V_b` [V].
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
/// `V̂_b = V₁ − K̂ ω̂₁`. `None` when the two rate estimates coincide.
pub fn two_point(v1: f64, v2: f64, w1_est: f64, w2_est: f64) -> Option<LinearGyro> {
    let dw = w1_est - w2_est;
    if dw == 0.0 || !dw.is_finite() {
        return None;
    }
    let k = (v1 - v2) / dw;
    Some(LinearGyro {
        gain_v_per_rad_s: k,
        bias_v: v1 - k * w1_est,
    })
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
/// var(K) = `S/Δ`). `None` with fewer than two distinct rates or a
/// non-positive weight.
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
    Some(LineFit {
        gyro: LinearGyro {
            gain_v_per_rad_s: (s * sxy - sx * sy) / delta,
            bias_v: (sxx * sy - sx * sxy) / delta,
        },
        gain_variance: s / delta,
        points: points.len(),
    })
}
