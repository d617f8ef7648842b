//! One driven axis as both simulated paths set it up: the one-axis run
//! (`sim::run`) and every axis of the six-axis simulation (`sim::six_axis`)
//! build their periodic disturbance, PD law, divergence limit, 2-state filter
//! configuration and nominal-model feedforward here, so the two paths cannot
//! drift apart.

use nalgebra::Complex;
use rand::RngCore;
use twin_estimation::control::Pd;
use twin_estimation::discretise::{Discrete, discretise};
use twin_estimation::kalman::Row;
use twin_estimation::threshold::AxisFilterConfig;
use twin_estimation::{ContinuousModel, EstimationError, ThresholdUpdate};
use twin_mechanics::{MechanicsError, PeriodicDisturbance};

use crate::scene::Scene;

/// The periodic disturbance of an axis whose peak nominal input is
/// `peak_input_v`: `disturbance.periodic_tones` random tones in
/// `disturbance.periodic_band_hz`, `disturbance.periodic_fraction` of the
/// peak in all (draws from `rng`, see [`PeriodicDisturbance::random`]).
///
/// # Errors
/// [`MechanicsError`] for an invalid band or amplitude.
pub fn periodic_disturbance(
    s: &Scene,
    rng: &mut dyn RngCore,
    peak_input_v: f64,
) -> Result<PeriodicDisturbance, MechanicsError> {
    PeriodicDisturbance::random(
        rng,
        s.disturbance.periodic_tones as usize,
        (
            s.disturbance.periodic_band_hz[0],
            s.disturbance.periodic_band_hz[1],
        ),
        s.disturbance.periodic_fraction * peak_input_v,
    )
}

/// The PD law of section IV-C on an axis's filter:
/// `u = w u_ff + K_p (r − θ̂) + K_d (ṙ − θ̂̇)`, `w = 1` with
/// `control.pd.feedforward`, else 0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdLaw {
    pd: Pd,
    feedforward_weight: f64,
}

impl PdLaw {
    /// The law with gains `K_p` [V/rad] and `K_d` [V·s/rad] and the
    /// scene's `control.pd.feedforward`.
    pub fn new(s: &Scene, kp_v_per_rad: f64, kd_v_s_per_rad: f64) -> Self {
        Self {
            pd: Pd {
                kp_v_per_rad,
                kd_v_s_per_rad,
            },
            feedforward_weight: if s.control.pd.feedforward { 1.0 } else { 0.0 },
        }
    }

    /// The input [V] from the feedforward, the reference and its rate, and
    /// the estimate `(θ̂, θ̂̇)`.
    ///
    /// # Errors
    /// A non-finite input (see [`Pd::input_v`]).
    #[inline]
    pub fn input_v(
        &self,
        feedforward_v: f64,
        reference_rad: f64,
        reference_rate_rad_s: f64,
        angle_est_rad: f64,
        rate_est_rad_s: f64,
    ) -> Result<f64, EstimationError> {
        self.pd.input_v(
            self.feedforward_weight * feedforward_v,
            reference_rad,
            reference_rate_rad_s,
            angle_est_rad,
            rate_est_rad_s,
        )
    }
}

/// The closed loop has diverged once an angle leaves ±1e3 × the motion's
/// scale (or is not finite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DivergenceLimit {
    /// The limit [rad, or axis units].
    pub limit_rad: f64,
}

impl DivergenceLimit {
    /// The limit for motion of scale `scale_rad`.
    pub fn new(scale_rad: f64) -> Self {
        Self {
            limit_rad: 1e3 * scale_rad,
        }
    }

    /// Whether `angle_rad` is past the limit.
    #[inline]
    pub fn exceeded(&self, angle_rad: f64) -> bool {
        !angle_rad.is_finite() || angle_rad.abs() > self.limit_rad
    }
}

/// The 2-state `[θ, θ̇]` filter configuration of an axis: the analog sensor
/// and the thresholds both see the angle (`C = [1, 0]`), analog noise
/// `R = σ²` (eqs. 4–6).
pub fn axis_filter_config(
    model: ContinuousModel<2, 1>,
    tick_s: f64,
    ticks_per_sample: u32,
    analog_noise_std_rad: f64,
    update: ThresholdUpdate,
) -> AxisFilterConfig<2, 1> {
    AxisFilterConfig {
        model,
        tick_s,
        ticks_per_sample,
        c_analog: Row::<2>::new(1.0, 0.0),
        r_analog: analog_noise_std_rad.powi(2),
        c_threshold: Row::<2>::new(1.0, 0.0),
        update,
    }
}

/// A nominal second-order axis sampled every `T_s`, and its sampled
/// frequency response `H(z) = C (zI − A)⁻¹ B`, `C = [1, 0]`.
#[derive(Debug, Clone)]
pub struct SampledAxis {
    d: Discrete<2, 1>,
}

impl SampledAxis {
    /// The axis `(f_n [Hz], ζ, g [rad/V])` without noise, sampled every
    /// `sample_period_s`.
    ///
    /// # Errors
    /// [`EstimationError`] for an invalid model or sample period.
    pub fn new(
        natural_freq_hz: f64,
        damping_ratio: f64,
        gain_rad_per_v: f64,
        sample_period_s: f64,
    ) -> Result<Self, EstimationError> {
        let nominal =
            ContinuousModel::second_order(natural_freq_hz, damping_ratio, gain_rad_per_v, 0.0)?;
        Ok(Self {
            d: discretise(&nominal, sample_period_s)?,
        })
    }

    /// `H(z)`.
    pub fn response(&self, z: Complex<f64>) -> Complex<f64> {
        let d = &self.d;
        let m11 = z - d.a[(0, 0)];
        let m12 = Complex::from(-d.a[(0, 1)]);
        let m21 = Complex::from(-d.a[(1, 0)]);
        let m22 = z - d.a[(1, 1)];
        let det = m11 * m22 - m12 * m21;
        (m22 * d.b[(0, 0)] - m12 * d.b[(1, 0)]) / det
    }

    /// The feedforward per sample of the period whose sampled response is
    /// `−a cos(2πk/N_s)`: `Re(u₁ e^{i 2πk/N_s})`, `u₁ = −a / H(e^{i 2π/N_s})`
    /// [V].
    pub fn cosine_feedforward_v(&self, amplitude_rad: f64, samples_per_cycle: usize) -> Vec<f64> {
        let theta = std::f64::consts::TAU / samples_per_cycle as f64;
        let z1 = Complex::from_polar(1.0, theta);
        let u1 = Complex::from(-amplitude_rad) / self.response(z1);
        (0..samples_per_cycle)
            .map(|k| (u1 * Complex::from_polar(1.0, theta * k as f64)).re)
            .collect()
    }
}
