//! Exact discretisation of a continuous linear model with ZOH input and
//! continuous white process noise (Van Loan), cached by tick count so an event
//! step costs no matrix exponential at run time.

use nalgebra::{DMatrix, SMatrix};

use crate::{EstimationError, Result};

/// A continuous-time linear model `ẋ = A_c x + B_c u + w`, with `w` white of
/// power spectral density `Q_c` (state space, units of state²/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContinuousModel<const NX: usize, const NU: usize> {
    /// State matrix `A_c` [1/s].
    pub a: SMatrix<f64, NX, NX>,
    /// Input matrix `B_c` [state/(s·input)].
    pub b: SMatrix<f64, NX, NU>,
    /// Process-noise PSD `Q_c = B_w q B_w'` in state space.
    pub q_psd: SMatrix<f64, NX, NX>,
}

impl ContinuousModel<2, 1> {
    /// The paper's single-axis model (section II): an underdamped second-order
    /// axis `θ̈ + 2ζω θ̇ + ω² θ = g ω² (u + w)`, state `[θ, θ̇]` in rad, rad/s,
    /// input in volts; `w` is an input-referred white disturbance of PSD
    /// `input_noise_psd_v2_s` [V²·s], entering through `B_w = B_p` (eq. 1).
    pub fn second_order(
        natural_freq_hz: f64,
        damping_ratio: f64,
        gain_rad_per_v: f64,
        input_noise_psd_v2_s: f64,
    ) -> Result<Self> {
        if !(natural_freq_hz.is_finite() && natural_freq_hz > 0.0) {
            return Err(invalid("natural_freq_hz", "must be finite and > 0"));
        }
        if !(damping_ratio.is_finite() && damping_ratio >= 0.0) {
            return Err(invalid("damping_ratio", "must be finite and >= 0"));
        }
        if !(gain_rad_per_v.is_finite() && gain_rad_per_v != 0.0) {
            return Err(invalid("gain_rad_per_v", "must be finite and non-zero"));
        }
        if !(input_noise_psd_v2_s.is_finite() && input_noise_psd_v2_s >= 0.0) {
            return Err(invalid("input_noise_psd_v2_s", "must be finite and >= 0"));
        }
        let w = 2.0 * std::f64::consts::PI * natural_freq_hz;
        let a = SMatrix::<f64, 2, 2>::new(0.0, 1.0, -w * w, -2.0 * damping_ratio * w);
        let b = SMatrix::<f64, 2, 1>::new(0.0, gain_rad_per_v * w * w);
        let q_psd = b * b.transpose() * input_noise_psd_v2_s;
        Ok(Self { a, b, q_psd })
    }
}

impl ContinuousModel<3, 1> {
    /// The single-axis model of [`ContinuousModel::second_order`] with an
    /// input bias `b` as a third state (docs/design.md, "An input-bias state"):
    /// `θ̈ + 2ζω θ̇ + ω² θ = g ω² (u + b + w)`, `ḃ = w_b`, state `[θ, θ̇, b]`
    /// in rad, rad/s, V. `b` absorbs an input-referred disturbance that is
    /// constant over the filter's memory, such as eq. 1's slow periodic tones
    /// `d`; its random walk has PSD `bias_walk_psd_v2_per_s` [V²/s].
    ///
    /// # Errors
    /// As [`ContinuousModel::second_order`], or a negative or non-finite walk PSD.
    pub fn second_order_with_input_bias(
        natural_freq_hz: f64,
        damping_ratio: f64,
        gain_rad_per_v: f64,
        input_noise_psd_v2_s: f64,
        bias_walk_psd_v2_per_s: f64,
    ) -> Result<Self> {
        let two = ContinuousModel::<2, 1>::second_order(
            natural_freq_hz,
            damping_ratio,
            gain_rad_per_v,
            input_noise_psd_v2_s,
        )?;
        Self::with_input_bias(&two, bias_walk_psd_v2_per_s)
    }

    /// Any 2-state axis `[θ, θ̇]` with one input, its input bias appended as
    /// a third state entering where the input does (`A₁₃ = B`), with a random
    /// walk of PSD `bias_walk_psd_v2_per_s` [input²/s].
    ///
    /// # Errors
    /// A negative or non-finite walk PSD.
    pub fn with_input_bias(
        two: &ContinuousModel<2, 1>,
        bias_walk_psd_v2_per_s: f64,
    ) -> Result<Self> {
        if !(bias_walk_psd_v2_per_s.is_finite() && bias_walk_psd_v2_per_s >= 0.0) {
            return Err(invalid("bias_walk_psd_v2_per_s", "must be finite and >= 0"));
        }
        let mut a = SMatrix::<f64, 3, 3>::zeros();
        a.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.a);
        // The bias enters where the input does.
        a.fixed_view_mut::<2, 1>(0, 2).copy_from(&two.b);
        let mut b = SMatrix::<f64, 3, 1>::zeros();
        b.fixed_view_mut::<2, 1>(0, 0).copy_from(&two.b);
        let mut q_psd = SMatrix::<f64, 3, 3>::zeros();
        q_psd.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.q_psd);
        q_psd[(2, 2)] = bias_walk_psd_v2_per_s;
        Ok(Self { a, b, q_psd })
    }
}

impl ContinuousModel<4, 1> {
    /// Any 2-state axis `[θ, θ̇]` with one input, with two input-referred
    /// offsets appended, both entering where the input does (`A₁₃ = A₁₄ =
    /// B`): the input bias `b` (a random walk of PSD `bias_walk_psd_v2_per_s`,
    /// as in [`ContinuousModel::<3, 1>::with_input_bias`]) and eq. 2's
    /// hysteresis offset `z = s δu` (docs/design.md, "A hysteresis-amplitude
    /// state"; a random walk of PSD `hysteresis_walk_psd_v2_per_s`, 0 for a
    /// constant amplitude). State `[θ, θ̇, b, z]` in rad, rad/s, V, V. `z`
    /// changes sign where the input changes direction; that jump is not part
    /// of this model ([`crate::hysteresis::HysteresisKalman`] applies it).
    ///
    /// # Errors
    /// A negative or non-finite walk PSD.
    pub fn with_input_bias_and_hysteresis(
        two: &ContinuousModel<2, 1>,
        bias_walk_psd_v2_per_s: f64,
        hysteresis_walk_psd_v2_per_s: f64,
    ) -> Result<Self> {
        for (v, name) in [
            (bias_walk_psd_v2_per_s, "bias_walk_psd_v2_per_s"),
            (hysteresis_walk_psd_v2_per_s, "hysteresis_walk_psd_v2_per_s"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(name, "must be finite and >= 0"));
            }
        }
        let mut a = SMatrix::<f64, 4, 4>::zeros();
        a.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.a);
        a.fixed_view_mut::<2, 1>(0, 2).copy_from(&two.b);
        a.fixed_view_mut::<2, 1>(0, 3).copy_from(&two.b);
        let mut b = SMatrix::<f64, 4, 1>::zeros();
        b.fixed_view_mut::<2, 1>(0, 0).copy_from(&two.b);
        let mut q_psd = SMatrix::<f64, 4, 4>::zeros();
        q_psd.fixed_view_mut::<2, 2>(0, 0).copy_from(&two.q_psd);
        q_psd[(2, 2)] = bias_walk_psd_v2_per_s;
        q_psd[(3, 3)] = hysteresis_walk_psd_v2_per_s;
        Ok(Self { a, b, q_psd })
    }
}

fn invalid(name: &'static str, reason: &str) -> EstimationError {
    EstimationError::InvalidParameter {
        name,
        reason: reason.to_owned(),
    }
}

/// A model discretised over one interval `τ`: `x⁺ = A x + B u + w_d`, `cov(w_d) = Q`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Discrete<const NX: usize, const NU: usize> {
    /// `A = e^{A_c τ}`.
    pub a: SMatrix<f64, NX, NX>,
    /// `B = ∫₀^τ e^{A_c σ} dσ B_c` (zero-order hold).
    pub b: SMatrix<f64, NX, NU>,
    /// `Q = ∫₀^τ e^{A_c σ} Q_c e^{A_c' σ} dσ`.
    pub q: SMatrix<f64, NX, NX>,
}

impl<const NX: usize, const NU: usize> Discrete<NX, NU> {
    /// The zero-length interval: `A = I`, `B = 0`, `Q = 0`.
    pub fn identity() -> Self {
        Self {
            a: SMatrix::identity(),
            b: SMatrix::zeros(),
            q: SMatrix::zeros(),
        }
    }
}

/// Discretise `model` exactly over `dt_s` seconds (Van Loan's block exponentials).
pub fn discretise<const NX: usize, const NU: usize>(
    model: &ContinuousModel<NX, NU>,
    dt_s: f64,
) -> Result<Discrete<NX, NU>> {
    if !(dt_s.is_finite() && dt_s >= 0.0) {
        return Err(invalid("dt_s", "must be finite and >= 0"));
    }
    // Checked before the exponentials, which are not defined on NaN.
    crate::kalman::check_finite(
        model
            .a
            .iter()
            .chain(model.b.iter())
            .chain(model.q_psd.iter()),
        "continuous model",
    )?;
    if dt_s == 0.0 {
        return Ok(Discrete::identity());
    }
    // exp([[A, B], [0, 0]] τ) = [[A_d, B_d], [0, I]].
    let n = NX + NU;
    let mut m = DMatrix::<f64>::zeros(n, n);
    m.view_mut((0, 0), (NX, NX)).copy_from(&(model.a * dt_s));
    m.view_mut((0, NX), (NX, NU)).copy_from(&(model.b * dt_s));
    let e = m.exp();
    let a_d: SMatrix<f64, NX, NX> = e.fixed_view::<NX, NX>(0, 0).into_owned();
    let b_d: SMatrix<f64, NX, NU> = e.fixed_view::<NX, NU>(0, NX).into_owned();
    // exp([[-A, Q_c], [0, A']] τ) = [[·, F12], [0, F22]]: A_d = F22', Q_d = A_d F12.
    let mut v = DMatrix::<f64>::zeros(2 * NX, 2 * NX);
    v.view_mut((0, 0), (NX, NX)).copy_from(&(-model.a * dt_s));
    v.view_mut((0, NX), (NX, NX))
        .copy_from(&(model.q_psd * dt_s));
    v.view_mut((NX, NX), (NX, NX))
        .copy_from(&(model.a.transpose() * dt_s));
    let f = v.exp();
    let f12: SMatrix<f64, NX, NX> = f.fixed_view::<NX, NX>(0, NX).into_owned();
    let q = a_d * f12;
    let q = (q + q.transpose()) * 0.5;
    let out = Discrete { a: a_d, b: b_d, q };
    if out
        .a
        .iter()
        .chain(out.b.iter())
        .chain(out.q.iter())
        .any(|v| !v.is_finite())
    {
        return Err(EstimationError::NonFinite {
            what: "discretisation",
        });
    }
    Ok(out)
}

/// Discretisations over `0..=max_ticks` whole ticks, computed once.
#[derive(Debug, Clone)]
pub struct TickCache<const NX: usize, const NU: usize> {
    tick_s: f64,
    steps: Vec<Discrete<NX, NU>>,
}

impl<const NX: usize, const NU: usize> TickCache<NX, NU> {
    /// Precompute `A, B, Q` for every whole number of ticks up to `max_ticks`.
    pub fn new(model: &ContinuousModel<NX, NU>, tick_s: f64, max_ticks: usize) -> Result<Self> {
        if !(tick_s.is_finite() && tick_s > 0.0) {
            return Err(invalid("tick_s", "must be finite and > 0"));
        }
        let steps = (0..=max_ticks)
            .map(|n| discretise(model, n as f64 * tick_s))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { tick_s, steps })
    }

    /// The discretisation over `ticks` ticks.
    #[inline]
    pub fn get(&self, ticks: u64) -> Result<&Discrete<NX, NU>> {
        usize::try_from(ticks)
            .ok()
            .and_then(|i| self.steps.get(i))
            .ok_or(EstimationError::IntervalTooLong {
                ticks,
                max: self.steps.len().saturating_sub(1),
            })
    }

    /// The tick length `T_t` \[s\].
    pub fn tick_s(&self) -> f64 {
        self.tick_s
    }

    /// The longest cached interval in ticks.
    pub fn max_ticks(&self) -> usize {
        self.steps.len().saturating_sub(1)
    }
}
