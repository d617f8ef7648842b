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
