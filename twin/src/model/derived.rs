//! Quantities derived once per scene: the reference, its nominal-model
//! feedforward, noise levels and the models the filter believes.

use nalgebra::{Complex, SMatrix};
use twin_estimation::{ContinuousModel, EstimationError};

use std::sync::Arc;

use crate::model::axis::SampledAxis;
use crate::model::stage::{Identified, StageError, StageModel};
use crate::scene::{InputScale, Scene};

/// Why a scene's constants could not be derived.
#[derive(Debug, thiserror::Error)]
pub enum DeriveError {
    /// The model, its discretisation or feedforward failed.
    #[error(transparent)]
    Estimation(#[from] EstimationError),
    /// The stage could not be built or identified.
    #[error(transparent)]
    Stage(#[from] StageError),
}

/// Per-scene constants of a run.
#[derive(Debug, Clone)]
pub struct Derived {
    /// `T_t` [s].
    pub tick_s: f64,
    /// `N`.
    pub ticks_per_sample: u64,
    /// `N_s`.
    pub samples_per_cycle: usize,
    /// Drive frequency `1 / (N_s T_s)` [Hz].
    pub drive_freq_hz: f64,
    /// Reference amplitude (half range) [rad].
    pub amplitude_rad: f64,
    /// `r(k)` at each sample of the period [rad].
    pub reference_rad: Vec<f64>,
    /// `ṙ(k)` [rad/s].
    pub reference_rate_rad_s: Vec<f64>,
    /// Nominal-model feedforward `u_ff(k)` whose sampled response is `r(k)` [V].
    pub feedforward_v: Vec<f64>,
    /// `max |u_ff|` [V]: the scale of the filter's "fraction of the input".
    pub peak_input_v: f64,
    /// The scale of the disturbance and hysteresis fractions [V]:
    /// `peak_input_v` or the AC drive amplitude (`disturbance.fraction_of`).
    pub disturbance_scale_v: f64,
    /// The analog noise σ the filter assumes [rad] (`filter.analog_noise_scale`
    /// times the true `analog_noise_std_rad`).
    pub filter_analog_noise_std_rad: f64,
    /// The filter's initial error `[angle rad, rate rad/s]` (`filter.initial_*_error_fraction`).
    pub initial_error: [f64; 2],
    /// Analog noise std [rad].
    pub analog_noise_std_rad: f64,
    /// True random-disturbance PSD [V²·s].
    pub true_input_psd_v2_s: f64,
    /// The model the filter believes (its `Q` from `filter.input_noise_fraction`).
    pub filter_model: ContinuousModel<2, 1>,
    /// Filter input-noise PSD [V²·s].
    pub filter_input_psd_v2_s: f64,
    /// Initial filter covariance.
    pub initial_cov: SMatrix<f64, 2, 2>,
    /// Peak reference rate [rad/s].
    pub peak_rate_rad_s: f64,
    /// The six-axis stage the run loop steps (`None`: the modal plant).
    pub stage: Option<Arc<StageModel>>,
    /// The rx model identified from the stage (used instead of `[plant]`).
    pub identified: Option<Identified>,
}

impl Derived {
    /// Derive from a validated scene. For a stage plant (`[stage].plant` =
    /// `"rapier"` or `"linearised"`) the stage is built and its rx axis
    /// identified from the twin ([`crate::model::stage::identify`]); the filter
    /// model and feedforward then use the identified `f_n, ζ, g` instead of
    /// `[plant]`'s (still times `1 + filter.model_*_error_fraction`).
    ///
    /// # Errors
    /// [`DeriveError`] if the model or the stage fails.
    pub fn new(s: &Scene) -> Result<Self, DeriveError> {
        let ts = s.timing.sample_period_s;
        let ns = s.reference.samples_per_cycle as usize;
        let amp = 0.5 * (s.reference.max_rad - s.reference.min_rad);
        let centre = 0.5 * (s.reference.max_rad + s.reference.min_rad);
        let theta = 2.0 * std::f64::consts::PI / ns as f64;
        let w_drive = theta / ts;
        let reference_rad: Vec<f64> = (0..ns)
            .map(|k| centre - amp * (theta * k as f64).cos())
            .collect();
        let reference_rate_rad_s: Vec<f64> = (0..ns)
            .map(|k| amp * w_drive * (theta * k as f64).sin())
            .collect();
        let p = &s.plant;
        let stage = StageModel::from_scene(s)?;
        let identified = match &stage {
            Some(m) => Some(crate::model::stage::identify(
                m,
                ts,
                u64::from(s.timing.ticks_per_sample),
                amp,
            )?),
            None => None,
        };
        let (p_fn, p_zeta, p_gain) = match &identified {
            Some(i) => (i.natural_freq_hz, i.damping_ratio, i.gain_rad_per_v),
            None => (p.natural_freq_hz, p.damping_ratio, p.gain_rad_per_v),
        };
        // The model the lab believes (identified, e.g. by a circle fit): the
        // plant's parameters times (1 + error). Feedforward and filter use it.
        let f = &s.filter;
        let (fn_hz, zeta, gain) = (
            p_fn * (1.0 + f.model_freq_error_fraction),
            p_zeta * (1.0 + f.model_damping_error_fraction),
            p_gain * (1.0 + f.model_gain_error_fraction),
        );
        let sampled = SampledAxis::new(fn_hz, zeta, gain, ts)?;
        let dc = sampled.response(Complex::from(1.0)).re;
        let feedforward_v: Vec<f64> = sampled
            .cosine_feedforward_v(amp, ns)
            .into_iter()
            .map(|u| centre / dc + u)
            .collect();
        let peak_input_v = feedforward_v.iter().fold(0.0_f64, |m, u| m.max(u.abs()));
        let disturbance_scale_v = disturbance_scale_v(s, &feedforward_v);
        let true_psd = (s.disturbance.random_fraction * disturbance_scale_v).powi(2) * ts;
        let filter_psd = (s.filter.input_noise_fraction * peak_input_v).powi(2) * ts;
        let filter_model = ContinuousModel::second_order(fn_hz, zeta, gain, filter_psd)?;
        let peak_rate = amp * w_drive;
        let initial_cov = SMatrix::<f64, 2, 2>::new(
            (s.filter.initial_angle_std_fraction * amp).powi(2),
            0.0,
            0.0,
            (s.filter.initial_rate_std_fraction * peak_rate).powi(2),
        );
        Ok(Self {
            tick_s: s.timing.tick_s(),
            ticks_per_sample: u64::from(s.timing.ticks_per_sample),
            samples_per_cycle: ns,
            drive_freq_hz: 1.0 / (ns as f64 * ts),
            amplitude_rad: amp,
            reference_rad,
            reference_rate_rad_s,
            feedforward_v,
            peak_input_v,
            analog_noise_std_rad: s.analog.noise_fraction * amp,
            filter_analog_noise_std_rad: s.analog.noise_fraction * amp * f.analog_noise_scale,
            initial_error: [
                f.initial_angle_error_fraction * amp,
                f.initial_rate_error_fraction * peak_rate,
            ],
            disturbance_scale_v,
            true_input_psd_v2_s: true_psd,
            filter_model,
            filter_input_psd_v2_s: filter_psd,
            initial_cov,
            peak_rate_rad_s: peak_rate,
            stage: stage.map(Arc::new),
            identified,
        })
    }
}

impl Derived {
    /// The axis the filter and feedforward believe, `(f_n [Hz], ζ, g [rad/V])`:
    /// the identified rx model of a stage plant (else `[plant]`), times
    /// `1 + filter.model_*_error_fraction` (what [`Derived::new`] builds
    /// `filter_model` from; `model.json` and the lab export show it).
    pub fn believed_axis(&self, s: &Scene) -> (f64, f64, f64) {
        let p = &s.plant;
        let (f_n, zeta, gain) = match &self.identified {
            Some(i) => (i.natural_freq_hz, i.damping_ratio, i.gain_rad_per_v),
            None => (p.natural_freq_hz, p.damping_ratio, p.gain_rad_per_v),
        };
        let f = &s.filter;
        (
            f_n * (1.0 + f.model_freq_error_fraction),
            zeta * (1.0 + f.model_damping_error_fraction),
            gain * (1.0 + f.model_gain_error_fraction),
        )
    }
}

/// The scale of a disturbance or hysteresis "fraction of the input" [V]
/// (`disturbance.fraction_of`): `max |u_ff|`, or half the peak-to-peak of
/// `u_ff` (the AC drive amplitude); 0 for an undriven axis (no feedforward).
pub fn disturbance_scale_v(s: &Scene, feedforward_v: &[f64]) -> f64 {
    match s.disturbance.fraction_of {
        InputScale::PeakInput => feedforward_v.iter().fold(0.0_f64, |m, u| m.max(u.abs())),
        InputScale::DriveAmplitude if feedforward_v.is_empty() => 0.0,
        InputScale::DriveAmplitude => {
            let (lo, hi) = feedforward_v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), u| {
                    (lo.min(*u), hi.max(*u))
                });
            0.5 * (hi - lo)
        }
    }
}
