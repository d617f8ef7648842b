//! One underdamped second-order modal axis and its exact ZOH discretisation.
//!
//! Continuous model (state `x = [θ, θ̇]`, input `u` in volts):
//!
//! ```text
//! θ̈ + 2ζω θ̇ + ω² θ = g ω² u,     ω = 2π f_n
//! ẋ = A x + B u,   A = [[0, 1], [-ω², -2ζω]],   B = [0, g ω²]ᵀ
//! ```
//!
//! Over an interval τ with the input held (zero-order hold) the exact
//! discretisation is `x(τ) = Φ(τ) x(0) + Γ(τ) u` with `Φ(τ) = e^{Aτ}` and
//! `Γ(τ) = ∫₀^τ e^{Aσ} B dσ = A⁻¹ (Φ(τ) − I) B`. Both are evaluated here from
//! the textbook underdamped closed form (no generic matrix exponential), so
//! that they can cross-check a matrix-exponential implementation elsewhere.
//! This is the continuous plant behind the paper's discrete-time stage model
//! (Edamana et al. 2015).

use crate::{MechanicsError, Result, require_finite};

/// Matrix type used for 2×2 state matrices (row-major `[row][col]`).
pub type Mat2 = [[f64; 2]; 2];

/// Parameters of one underdamped second-order modal axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModalAxis {
    /// Undamped natural frequency `f_n` \[Hz\]; `ω = 2π f_n` \[rad/s\].
    /// Must be finite and `> 0`.
    pub natural_freq_hz: f64,
    /// Dimensionless damping ratio `ζ`; must satisfy `0 < ζ < 1` (underdamped).
    pub damping_ratio: f64,
    /// Static (DC) gain `g` from input voltage to angle \[rad/V\]; finite, non-zero.
    pub gain_rad_per_v: f64,
}

/// 8-point Gauss–Legendre nodes on `[-1, 1]` (positive half; symmetric).
const GL_NODES: [f64; 4] = [
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
/// 8-point Gauss–Legendre weights matching [`GL_NODES`].
const GL_WEIGHTS: [f64; 4] = [
    0.362_683_783_378_362,
    0.313_706_645_877_887_27,
    0.222_381_034_453_374_48,
    0.101_228_536_290_376_26,
];
/// Minimum number of quadrature panels for [`ModalAxis::process_noise_cov`].
const MIN_PANELS: usize = 8;
/// Maximum number of quadrature panels (bounds the cost for huge `τ`).
const MAX_PANELS: usize = 65_536;

impl ModalAxis {
    /// Checks the parameters: `f_n > 0` finite, `0 < ζ < 1`, `g` finite and
    /// non-zero.
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        if !(self.natural_freq_hz.is_finite() && self.natural_freq_hz > 0.0) {
            return Err(MechanicsError::InvalidParameter {
                name: "natural_freq_hz",
                value: self.natural_freq_hz,
                requirement: "finite and > 0",
            });
        }
        if !(self.damping_ratio > 0.0 && self.damping_ratio < 1.0) {
            return Err(MechanicsError::InvalidParameter {
                name: "damping_ratio",
                value: self.damping_ratio,
                requirement: "in the open interval (0, 1) (underdamped)",
            });
        }
        require_finite("gain_rad_per_v", self.gain_rad_per_v)?;
        if self.gain_rad_per_v == 0.0 {
            return Err(MechanicsError::InvalidParameter {
                name: "gain_rad_per_v",
                value: self.gain_rad_per_v,
                requirement: "non-zero",
            });
        }
        Ok(())
    }

    /// Undamped natural angular frequency `ω = 2π f_n` \[rad/s\].
    pub fn natural_freq_rad_s(&self) -> f64 {
        std::f64::consts::TAU * self.natural_freq_hz
    }

    /// Damped angular frequency `ω_d = ω √(1 − ζ²)` \[rad/s\].
    pub fn damped_freq_rad_s(&self) -> f64 {
        self.natural_freq_rad_s() * (1.0 - self.damping_ratio * self.damping_ratio).sqrt()
    }

    /// Continuous state matrix `A = [[0, 1], [-ω², -2ζω]]`, mapping
    /// `x` \[rad, rad/s\] to `ẋ` \[rad/s, rad/s²\].
    pub fn state_matrix(&self) -> Mat2 {
        let w = self.natural_freq_rad_s();
        [[0.0, 1.0], [-w * w, -2.0 * self.damping_ratio * w]]
    }

    /// Continuous input vector `B = [0, g ω²]` \[rad/(V·s²)\] in its second entry.
    pub fn input_vector(&self) -> [f64; 2] {
        let w = self.natural_freq_rad_s();
        [0.0, self.gain_rad_per_v * w * w]
    }

    /// State transition matrix `Φ(τ) = e^{Aτ}` in closed form:
    ///
    /// ```text
    /// Φ(τ) = e^{-ζωτ} [[c + (ζω/ω_d) s,  s/ω_d          ],
    ///                  [-(ω²/ω_d) s,     c − (ζω/ω_d) s ]],
    /// c = cos(ω_d τ), s = sin(ω_d τ)
    /// ```
    ///
    /// `tau_s` in seconds. Parameters are assumed valid (see [`Self::validate`]).
    pub fn phi(&self, tau_s: f64) -> Mat2 {
        let w = self.natural_freq_rad_s();
        let wd = self.damped_freq_rad_s();
        let sigma = self.damping_ratio * w;
        let e = (-sigma * tau_s).exp();
        let (s, c) = (wd * tau_s).sin_cos();
        [
            [e * (c + sigma / wd * s), e * s / wd],
            [-e * w * w / wd * s, e * (c - sigma / wd * s)],
        ]
    }

    /// Exact ZOH discretisation over an interval `tau_s` \[s\]:
    /// returns `(Φ(τ), Γ(τ))` with `Φ(τ) = e^{Aτ}` (see [`Self::phi`]) and
    ///
    /// ```text
    /// Γ(τ) = A⁻¹ (Φ(τ) − I) B = g · [1 − Φ₁₁(τ),  ω² Φ₁₂(τ)]
    /// ```
    ///
    /// (`Γ` in \[rad/V, rad/(V·s)\]). As `τ → ∞`, `Γ → g·[1, 0]` (static gain).
    /// Parameters are assumed valid (see [`Self::validate`]).
    pub fn transition(&self, tau_s: f64) -> (Mat2, [f64; 2]) {
        let phi = self.phi(tau_s);
        let w = self.natural_freq_rad_s();
        let g = self.gain_rad_per_v;
        let gamma = [g * (1.0 - phi[0][0]), g * w * w * phi[0][1]];
        (phi, gamma)
    }

    /// Covariance \[rad², rad²/s, rad²/s²\] of the state increment over
    /// `tau_s` \[s\] produced by continuous white input noise `w` of power
    /// spectral density `psd_v2_s` = q \[V²·s\] (`E[w(t) w(s)] = q δ(t − s)`)
    /// entering through `B`:
    ///
    /// ```text
    /// Q_d(τ) = ∫₀^τ Φ(σ) B q Bᵀ Φ(σ)ᵀ dσ
    ///        = q g² ω⁴ ∫₀^τ [Φ₁₂², Φ₁₂Φ₂₂; Φ₁₂Φ₂₂, Φ₂₂²](σ) dσ
    /// ```
    ///
    /// evaluated by composite 8-point Gauss–Legendre quadrature of the
    /// closed-form `Φ`, with at least 8 panels and enough panels that each
    /// spans at most `π / (2ω)` seconds (the integrand's fastest component is
    /// `e^{±2iω_d σ}` with modulus growth rate `2ω`), capped at 65 536 panels.
    /// The result is symmetric by construction. Parameters are assumed valid.
    pub fn process_noise_cov(&self, tau_s: f64, psd_v2_s: f64) -> Mat2 {
        let w = self.natural_freq_rad_s();
        let g = self.gain_rad_per_v;
        let scale = psd_v2_s * g * g * w * w * w * w;
        // Number of panels: width ≤ π/(2ω). `as usize` saturates (NaN → 0).
        let wanted = (tau_s.abs() * w * 2.0 / std::f64::consts::PI).ceil();
        let panels = (wanted as usize).clamp(MIN_PANELS, MAX_PANELS);
        let h = tau_s / panels as f64;
        let half = 0.5 * h;
        let (mut s11, mut s12, mut s22) = (0.0, 0.0, 0.0);
        for p in 0..panels {
            let mid = (p as f64 + 0.5) * h;
            let (mut p11, mut p12, mut p22) = (0.0, 0.0, 0.0);
            for (&x, &wt) in GL_NODES.iter().zip(GL_WEIGHTS.iter()) {
                for sigma in [mid - half * x, mid + half * x] {
                    let phi = self.phi(sigma);
                    let (a, b) = (phi[0][1], phi[1][1]);
                    p11 += wt * a * a;
                    p12 += wt * a * b;
                    p22 += wt * b * b;
                }
            }
            s11 += p11 * half;
            s12 += p12 * half;
            s22 += p22 * half;
        }
        [[scale * s11, scale * s12], [scale * s12, scale * s22]]
    }
}

/// 2×2 matrix product `a · b` (test helper).
#[cfg(test)]
pub(crate) fn mat_mul(a: &Mat2, b: &Mat2) -> Mat2 {
    let mut r = [[0.0; 2]; 2];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j];
        }
    }
    r
}

/// 2×2 transpose (test helper).
#[cfg(test)]
pub(crate) fn transpose(a: &Mat2) -> Mat2 {
    [[a[0][0], a[1][0]], [a[0][1], a[1][1]]]
}

/// 2×2 matrix–vector product `a · v`.
pub(crate) fn mat_vec(a: &Mat2, v: &[f64; 2]) -> [f64; 2] {
    [
        a[0][0] * v[0] + a[0][1] * v[1],
        a[1][0] * v[0] + a[1][1] * v[1],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn axis() -> ModalAxis {
        ModalAxis {
            natural_freq_hz: 120.0,
            damping_ratio: 0.05,
            gain_rad_per_v: 2.0e-3,
        }
    }

    fn max_abs(m: &Mat2) -> f64 {
        m.iter().flatten().fold(0.0_f64, |a, &b| a.max(b.abs()))
    }

    /// Independent RK4 integration of `ẋ = A x + B u` (u constant).
    fn rk4(ax: &ModalAxis, x0: [f64; 2], u_v: f64, tau_s: f64, steps: usize) -> [f64; 2] {
        let w = ax.natural_freq_rad_s();
        let z = ax.damping_ratio;
        let g = ax.gain_rad_per_v;
        let f = |x: [f64; 2]| [x[1], -w * w * x[0] - 2.0 * z * w * x[1] + g * w * w * u_v];
        let h = tau_s / steps as f64;
        let mut x = x0;
        for _ in 0..steps {
            let k1 = f(x);
            let k2 = f([x[0] + 0.5 * h * k1[0], x[1] + 0.5 * h * k1[1]]);
            let k3 = f([x[0] + 0.5 * h * k2[0], x[1] + 0.5 * h * k2[1]]);
            let k4 = f([x[0] + h * k3[0], x[1] + h * k3[1]]);
            for i in 0..2 {
                x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
        }
        x
    }

    #[test]
    fn validate_rejects_bad_parameters() {
        assert!(axis().validate().is_ok());
        for bad in [
            ModalAxis {
                natural_freq_hz: 0.0,
                ..axis()
            },
            ModalAxis {
                natural_freq_hz: f64::INFINITY,
                ..axis()
            },
            ModalAxis {
                natural_freq_hz: f64::NAN,
                ..axis()
            },
            ModalAxis {
                damping_ratio: 0.0,
                ..axis()
            },
            ModalAxis {
                damping_ratio: 1.0,
                ..axis()
            },
            ModalAxis {
                damping_ratio: f64::NAN,
                ..axis()
            },
            ModalAxis {
                gain_rad_per_v: 0.0,
                ..axis()
            },
            ModalAxis {
                gain_rad_per_v: f64::NAN,
                ..axis()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?} should be rejected");
        }
        // A negative gain (reversed actuator) is allowed.
        assert!(
            ModalAxis {
                gain_rad_per_v: -1.0,
                ..axis()
            }
            .validate()
            .is_ok()
        );
    }

    #[test]
    fn phi_and_gamma_match_rk4() {
        let ax = axis();
        for tau_s in [1.0e-5, 1.3e-3, 0.02] {
            let (phi, gamma) = ax.transition(tau_s);
            let steps = 20_000;
            let col0 = rk4(&ax, [1.0, 0.0], 0.0, tau_s, steps);
            let col1 = rk4(&ax, [0.0, 1.0], 0.0, tau_s, steps);
            let forced = rk4(&ax, [0.0, 0.0], 1.0, tau_s, steps);
            let w = ax.natural_freq_rad_s();
            // Compare in consistent units: rates scaled by 1/ω.
            let tol = 1e-10;
            assert!((phi[0][0] - col0[0]).abs() < tol, "Φ11 τ={tau_s}");
            assert!((phi[1][0] - col0[1]).abs() / w < tol, "Φ21 τ={tau_s}");
            assert!((phi[0][1] - col1[0]).abs() * w < tol, "Φ12 τ={tau_s}");
            assert!((phi[1][1] - col1[1]).abs() < tol, "Φ22 τ={tau_s}");
            let g = ax.gain_rad_per_v;
            assert!((gamma[0] - forced[0]).abs() / g < tol, "Γ1 τ={tau_s}");
            assert!((gamma[1] - forced[1]).abs() / (g * w) < tol, "Γ2 τ={tau_s}");
        }
    }

    #[test]
    fn phi_at_zero_is_identity_and_gamma_zero() {
        let (phi, gamma) = axis().transition(0.0);
        assert_eq!(phi, [[1.0, 0.0], [0.0, 1.0]]);
        assert_eq!(gamma, [0.0, 0.0]);
    }

    #[test]
    fn gamma_tends_to_static_gain() {
        let ax = axis();
        let w = ax.natural_freq_rad_s();
        // e^{-ζωτ} = e^{-60} ≈ 1e-26: fully settled.
        let tau_s = 60.0 / (ax.damping_ratio * w);
        let (phi, gamma) = ax.transition(tau_s);
        let g = ax.gain_rad_per_v;
        assert!((gamma[0] - g).abs() <= 1e-14 * g.abs(), "Γ1 = {}", gamma[0]);
        assert!(gamma[1].abs() <= 1e-14 * g.abs() * w, "Γ2 = {}", gamma[1]);
        assert!(max_abs(&phi) < 1e-20);
    }

    #[test]
    fn phi_semigroup() {
        let ax = axis();
        let (a, b) = (1.7e-3, 4.1e-3);
        let ab = mat_mul(&ax.phi(a), &ax.phi(b));
        let direct = ax.phi(a + b);
        let err = (0..2)
            .flat_map(|i| (0..2).map(move |j| (i, j)))
            .map(|(i, j)| (ab[i][j] - direct[i][j]).abs())
            .fold(0.0_f64, f64::max);
        assert!(err < 1e-12 * max_abs(&direct).max(1.0));
    }

    #[test]
    fn process_noise_cov_symmetric_psd() {
        let ax = axis();
        for tau_s in [1.0e-5, 1.0e-3, 0.05, 1.0] {
            let q = ax.process_noise_cov(tau_s, 3.0e-4);
            assert_eq!(q[0][1], q[1][0]);
            assert!(q[0][0] > 0.0 && q[1][1] > 0.0, "τ={tau_s}: {q:?}");
            let det = q[0][0] * q[1][1] - q[0][1] * q[1][0];
            assert!(det >= -1e-12 * q[0][0] * q[1][1], "τ={tau_s}: det {det}");
        }
        assert_eq!(ax.process_noise_cov(1e-3, 0.0), [[0.0; 2]; 2]);
    }

    #[test]
    fn process_noise_cov_semigroup() {
        // Q_d(2τ) = Φ(τ) Q_d(τ) Φ(τ)ᵀ + Q_d(τ).
        let ax = axis();
        for tau_s in [2.0e-6, 1.0e-4, 3.3e-3, 0.04, 0.5] {
            let q1 = ax.process_noise_cov(tau_s, 1.0e-3);
            let q2 = ax.process_noise_cov(2.0 * tau_s, 1.0e-3);
            let phi = ax.phi(tau_s);
            let prop = mat_mul(&mat_mul(&phi, &q1), &transpose(&phi));
            let w = ax.natural_freq_rad_s();
            // Compare in units where angle and rate/ω are commensurate.
            let s = [1.0, 1.0 / w];
            let mut err = 0.0_f64;
            let mut mag = 0.0_f64;
            for i in 0..2 {
                for j in 0..2 {
                    let sc = s[i] * s[j];
                    err = err.max(((prop[i][j] + q1[i][j]) - q2[i][j]).abs() * sc);
                    mag = mag.max(q2[i][j].abs() * sc);
                }
            }
            assert!(err <= 1e-12 * mag, "τ={tau_s}: err {err:e} vs {mag:e}");
        }
    }

    #[test]
    fn process_noise_cov_matches_lyapunov_closed_form() {
        // Independent check: with the stationary covariance
        // P∞ = q g² ω⁴ diag(1/(4ζω³), 1/(4ζω)) (solution of A P + P Aᵀ + B q Bᵀ = 0),
        // Q_d(τ) = P∞ − Φ(τ) P∞ Φ(τ)ᵀ.
        let ax = axis();
        let q = 2.0e-4;
        let w = ax.natural_freq_rad_s();
        let z = ax.damping_ratio;
        let g = ax.gain_rad_per_v;
        let s = q * g * g * w.powi(4);
        let p_inf = [[s / (4.0 * z * w.powi(3)), 0.0], [0.0, s / (4.0 * z * w)]];
        for tau_s in [1.0e-3, 0.01, 0.2] {
            let phi = ax.phi(tau_s);
            let pp = mat_mul(&mat_mul(&phi, &p_inf), &transpose(&phi));
            let qd = ax.process_noise_cov(tau_s, q);
            let sc = [1.0, 1.0 / w];
            for i in 0..2 {
                for j in 0..2 {
                    let expected = p_inf[i][j] - pp[i][j];
                    let err = (qd[i][j] - expected).abs() * sc[i] * sc[j];
                    let mag = p_inf[0][0];
                    assert!(err <= 1e-10 * mag, "τ={tau_s} ({i},{j}): {err:e}");
                }
            }
        }
    }

    #[test]
    fn process_noise_cov_short_interval_leading_term() {
        // For ωτ ≪ 1: Q_d ≈ q g² ω⁴ [[τ³/3, τ²/2], [τ²/2, τ]].
        let ax = axis();
        let w = ax.natural_freq_rad_s();
        let tau_s = 1.0e-4 / w;
        let q = 1.0;
        let s = q * ax.gain_rad_per_v.powi(2) * w.powi(4);
        let qd = ax.process_noise_cov(tau_s, q);
        let expected = [
            [s * tau_s.powi(3) / 3.0, s * tau_s.powi(2) / 2.0],
            [s * tau_s.powi(2) / 2.0, s * tau_s],
        ];
        for i in 0..2 {
            for j in 0..2 {
                let rel = (qd[i][j] - expected[i][j]).abs() / expected[i][j];
                assert!(rel < 1e-3, "({i},{j}) rel {rel}");
            }
        }
    }
}
