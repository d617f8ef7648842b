//! Virtual three-axis MEMS gyro payload fixed to the platform.
//!
//! # Model
//! The gyro reads the platform's true body rate `ω(t)` \[rad/s\] (platform
//! frame). Its sensing axes are rotated from the platform's by the small
//! rotation `R = exp([m]×)` (`m` = `misalignment_rad`, axis-angle), so it
//! senses `Rᵀ ω`. Per axis `i`, with scale `K_i`, bias `V_b,i`, cross-axis
//! sensitivities `S_ij` (`S_ii = 0`):
//!
//! ```text
//! u(t)   = diag(K) (I + S) Rᵀ ω(t)                         [V]
//! τ ẏ    = u − y,   τ = 1/(2π B)                           (first-order low-pass)
//! v_out  = V_b + y(t_j) + n(t_j)                           [V], at the gyro's sample times
//! ```
//!
//! With `B = ∞` there is no filter: `y = u`. A noiseless, unfiltered,
//! aligned gyro therefore outputs exactly `K ω + V_b`.
//!
//! # Time
//! The gyro has its own clock: sample `j` is taken at stage time
//! `t_j = clock_offset_s + j / (sample_rate_hz · (1 + 10⁻⁶ clock_ppm))`
//! (derived from `j`, never accumulated). The true rate is known only at
//! stage ticks; between two ticks it is interpolated *linearly*, and the
//! filter is advanced exactly for that piecewise-linear input (first-order
//! hold):
//!
//! ```text
//! y(t+h) = a y(t) + (1 − a) u(t) + (u(t+h) − u(t)) · (1 − (1 − a)/x),   x = h/τ, a = e^{−x}
//! ```
//!
//! At the first observed tick the filter starts in steady state, `y = u`
//! (the rate is taken as constant before it); samples before that tick are
//! skipped.
//!
//! # Noise
//! Output noise of one-sided density `N_i` \[V/√Hz\], white at the input of
//! the low-pass, so band-limited by it: an Ornstein–Uhlenbeck process of
//! stationary variance `σ² = N² π B / 2` (= `N²/(4τ)`), advanced exactly
//! between samples, `n_j = e^{−Δ/τ} n_{j−1} + σ √(1 − e^{−2Δ/τ}) ξ_j`, the
//! first sample drawn from the stationary law. With `B = ∞` the noise is
//! white, band-limited by an ideal anti-aliasing filter at Nyquist:
//! `σ = N √(f_s / 2)`. Exactly three standard normals are drawn per sample,
//! whatever the parameters.
//!
//! # Integrating output
//! With `integrating = true` the gyro is an integrating (anti-aliasing) ADC:
//! sample `j ≥ 1` is the mean of `V_b + y(t)` over its window `(t_{j−1}, t_j]`
//! (integrated exactly for the piecewise-linear input, with or without the
//! low-pass), plus a noise that is the window mean of a white noise of
//! density `N`: independent between samples, `σ = N √(f_s / 2)` (the low-pass
//! is then taken to act on the signal only). The first sample has no window
//! and is the point value `V_b + y + n` (a window reader ignores it). This is
//! `twin_estimation::interval::SamplingModel::IntegratingAdc`.

use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};
use std::f64::consts::{PI, TAU};

use crate::{Result, SensorError};

/// Parameters of the virtual gyro.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gyro3 {
    /// Scale factor `K` per axis \[V/(rad/s)\] (finite, `≠ 0`). Default
    /// 0.091 (paper: ISZ-505, 91 mV/(rad/s)).
    pub scale_v_per_rad_s: [f64; 3],
    /// Zero-rate output `V_b` per axis \[V\] (finite). Default 1.35 (paper).
    pub bias_v: [f64; 3],
    /// Output noise density `N` per axis \[V/√Hz\] (finite, `≥ 0`).
    /// Default 2.2e-5 ≈ 0.014 °/s/√Hz × 91 mV/(rad/s), the order of the
    /// ISZ/IDG-500 family's datasheet value (not given by the paper).
    pub noise_density_v_per_sqrt_hz: [f64; 3],
    /// First-order bandwidth `B` \[Hz\] (`> 0`; `f64::INFINITY` = none).
    /// Default 2000: above the 1 kHz drive, as a calibration setup would
    /// choose (the family's bandwidth is set by external parts); it still
    /// lags 26.6° at 1 kHz, which a calibration must model.
    pub bandwidth_hz: f64,
    /// Cross-axis sensitivities `S_ij` \[1\]: output `i`'s response to rate
    /// about `j`, as a fraction of `K_i` (finite; diagonal must be 0).
    /// Default 0 (datasheets quote `|S_ij| ≲ 1–2 %`).
    pub cross_axis: [[f64; 3]; 3],
    /// Misalignment `m` of the sensing frame \[rad\] (axis-angle vector,
    /// finite). Default 0.
    pub misalignment_rad: [f64; 3],
    /// Nominal sample rate `f_s` on the gyro's own clock \[Hz\] (finite,
    /// `> 0`). Default 8000 (not commensurate with the 20 kHz analog rate).
    pub sample_rate_hz: f64,
    /// Stage time of the gyro's sample 0 \[s\] (finite). Default 0.
    pub clock_offset_s: f64,
    /// Gyro clock rate error \[ppm\] (finite, `> −10⁶`): positive = the gyro
    /// samples faster than nominal. Default 0.
    pub clock_ppm: f64,
    /// Integrating (window-mean) output instead of point samples (module
    /// docs, "Integrating output"). Default false.
    pub integrating: bool,
}

impl Default for Gyro3 {
    fn default() -> Self {
        Self {
            scale_v_per_rad_s: [0.091; 3],
            bias_v: [1.35; 3],
            noise_density_v_per_sqrt_hz: [2.2e-5; 3],
            bandwidth_hz: 2000.0,
            cross_axis: [[0.0; 3]; 3],
            misalignment_rad: [0.0; 3],
            sample_rate_hz: 8000.0,
            clock_offset_s: 0.0,
            clock_ppm: 0.0,
            integrating: false,
        }
    }
}

impl Gyro3 {
    /// Checks every field (see their docs).
    ///
    /// # Errors
    /// [`SensorError::InvalidParameter`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |name, value, requirement| {
            Err(SensorError::InvalidParameter {
                name,
                value,
                requirement,
            })
        };
        for i in 0..3 {
            let k = self.scale_v_per_rad_s[i];
            if !(k.is_finite() && k != 0.0) {
                return bad("scale_v_per_rad_s", k, "finite and != 0");
            }
            if !self.bias_v[i].is_finite() {
                return bad("bias_v", self.bias_v[i], "finite");
            }
            let n = self.noise_density_v_per_sqrt_hz[i];
            if !(n.is_finite() && n >= 0.0) {
                return bad("noise_density_v_per_sqrt_hz", n, "finite and >= 0");
            }
            if !self.misalignment_rad[i].is_finite() {
                return bad("misalignment_rad", self.misalignment_rad[i], "finite");
            }
            for j in 0..3 {
                let s = self.cross_axis[i][j];
                if !s.is_finite() {
                    return bad("cross_axis", s, "finite");
                }
                if i == j && s != 0.0 {
                    return bad("cross_axis", s, "0 on the diagonal");
                }
            }
        }
        if self.bandwidth_hz.is_nan() || self.bandwidth_hz <= 0.0 {
            return bad("bandwidth_hz", self.bandwidth_hz, "> 0 (infinity = none)");
        }
        if !(self.sample_rate_hz.is_finite() && self.sample_rate_hz > 0.0) {
            return bad("sample_rate_hz", self.sample_rate_hz, "finite and > 0");
        }
        if !self.clock_offset_s.is_finite() {
            return bad("clock_offset_s", self.clock_offset_s, "finite");
        }
        if !(self.clock_ppm.is_finite() && self.clock_ppm > -1.0e6) {
            return bad("clock_ppm", self.clock_ppm, "finite and > -1e6");
        }
        Ok(())
    }

    /// The matrix `diag(K) (I + S) Rᵀ` \[V/(rad/s)\] from platform rate to
    /// unfiltered, unbiased output.
    pub fn sensitivity_matrix(&self) -> Matrix3<f64> {
        let r = Rotation3::new(Vector3::from(self.misalignment_rad));
        let s = Matrix3::from_fn(|i, j| self.cross_axis[i][j]);
        let k = Matrix3::from_diagonal(&Vector3::from(self.scale_v_per_rad_s));
        k * (Matrix3::identity() + s) * r.matrix().transpose()
    }

    /// Stage time \[s\] of the gyro's sample `index`.
    pub fn sample_time_s(&self, index: u64) -> f64 {
        self.clock_offset_s + index as f64 / self.effective_rate_hz()
    }

    fn effective_rate_hz(&self) -> f64 {
        self.sample_rate_hz * (1.0 + 1.0e-6 * self.clock_ppm)
    }
}

/// One gyro output sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GyroSample {
    /// Sample index `j` on the gyro's clock.
    pub index: u64,
    /// Stage time of the sample \[s\].
    pub time_s: f64,
    /// Last stage tick at or before the sample.
    pub last_tick: u64,
    /// Output voltages per axis \[V\].
    pub vout_v: [f64; 3],
}

/// Running state of a [`Gyro3`] watching the stage (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct GyroSampler {
    gyro: Gyro3,
    m: Matrix3<f64>,
    /// Low-pass time constant τ \[s\] (0 = no filter).
    tau_s: f64,
    /// Stationary noise std per axis \[V\].
    noise_std_v: [f64; 3],
    /// Previous tick: (tick, time \[s\], u \[V\]).
    prev: Option<(u64, f64, Vector3<f64>)>,
    /// Filter state y \[V\].
    y: Vector3<f64>,
    /// Noise state n \[V\] and time of the last sample \[s\].
    noise: Option<(Vector3<f64>, f64)>,
    next_index: u64,
    /// Integrating output: `∫y dt` [V·s] since the last sample.
    window_v_s: Vector3<f64>,
}

impl GyroSampler {
    /// A sampler for `gyro`.
    ///
    /// # Errors
    /// [`Gyro3::validate`].
    pub fn new(gyro: Gyro3) -> Result<Self> {
        gyro.validate()?;
        let tau_s = if gyro.bandwidth_hz.is_finite() {
            1.0 / (TAU * gyro.bandwidth_hz)
        } else {
            0.0
        };
        let band = if gyro.bandwidth_hz.is_finite() && !gyro.integrating {
            PI * gyro.bandwidth_hz / 2.0
        } else {
            gyro.sample_rate_hz / 2.0
        };
        Ok(Self {
            m: gyro.sensitivity_matrix(),
            noise_std_v: gyro.noise_density_v_per_sqrt_hz.map(|n| n * band.sqrt()),
            gyro,
            tau_s,
            prev: None,
            y: Vector3::zeros(),
            noise: None,
            next_index: 0,
            window_v_s: Vector3::zeros(),
        })
    }

    /// The parameters.
    pub fn gyro(&self) -> &Gyro3 {
        &self.gyro
    }

    /// Stationary standard deviation of the output noise per axis \[V\].
    pub fn noise_std_v(&self) -> [f64; 3] {
        self.noise_std_v
    }

    /// Feeds the true body rate `rate_rad_s` \[rad/s\] at stage tick `tick`,
    /// time `tick_s` \[s\], and appends the gyro samples that fall in
    /// `(previous tick_s, tick_s]` (on the first call: at `tick_s` exactly)
    /// to `out`, in time order.
    ///
    /// # Errors
    /// [`SensorError::InvalidParameter`] for a non-finite input,
    /// [`SensorError::NonMonotonicTime`] if `tick_s` or `tick` does not
    /// increase. The state is unchanged on error.
    pub fn observe_tick(
        &mut self,
        tick: u64,
        tick_s: f64,
        rate_rad_s: [f64; 3],
        rng: &mut dyn RngCore,
        out: &mut Vec<GyroSample>,
    ) -> Result<()> {
        if !tick_s.is_finite() {
            return Err(SensorError::InvalidParameter {
                name: "tick_s",
                value: tick_s,
                requirement: "finite",
            });
        }
        if let Some(&w) = rate_rad_s.iter().find(|w| !w.is_finite()) {
            return Err(SensorError::InvalidParameter {
                name: "rate_rad_s",
                value: w,
                requirement: "finite",
            });
        }
        let u1 = self.m * Vector3::from(rate_rad_s);
        let Some((tick0, t0, u0)) = self.prev else {
            self.y = u1;
            let mut j = first_index_at_or_after(&self.gyro, tick_s);
            while self.gyro.sample_time_s(j) == tick_s {
                self.emit(j, tick_s, tick, rng, out);
                j += 1;
            }
            self.next_index = j;
            self.prev = Some((tick, tick_s, u1));
            return Ok(());
        };
        if !(tick_s > t0 && tick > tick0) {
            return Err(SensorError::NonMonotonicTime {
                previous_s: t0,
                time_s: tick_s,
            });
        }
        let (mut ta, mut ua) = (t0, u0);
        loop {
            let tj = self.gyro.sample_time_s(self.next_index);
            if tj > tick_s {
                break;
            }
            if tj >= t0 {
                let uj = u0 + (u1 - u0) * ((tj - t0) / (tick_s - t0));
                self.advance(ta, ua, tj, uj);
                (ta, ua) = (tj, uj);
                let last_tick = if tj == tick_s { tick } else { tick0 };
                self.emit(self.next_index, tj, last_tick, rng, out);
            }
            self.next_index += 1;
        }
        self.advance(ta, ua, tick_s, u1);
        self.prev = Some((tick, tick_s, u1));
        Ok(())
    }

    /// Advances the filter from `(ta, ua)` to `(tb, ub)`, linear input.
    fn advance(&mut self, ta: f64, ua: Vector3<f64>, tb: f64, ub: Vector3<f64>) {
        let h = tb - ta;
        if self.tau_s == 0.0 {
            if h > 0.0 {
                self.window_v_s += (ua + ub) * (0.5 * h);
            }
            self.y = ub;
            return;
        }
        if h <= 0.0 {
            return;
        }
        let x = h / self.tau_s;
        let one_minus_a = -(-x).exp_m1();
        let a = 1.0 - one_minus_a;
        // 1 − (1 − e^{−x})/x, by its series where the difference cancels.
        let ramp = if x < 1.0e-3 {
            x / 2.0 - x * x / 6.0 + x * x * x / 24.0
        } else {
            1.0 - one_minus_a / x
        };
        if self.gyro.integrating {
            // ∫₀ʰ y = ua h + r h²/2 − r τ h + (y₀ − ua + r τ) τ (1 − e^{−x}),
            // r = (ub − ua)/h: the exact response to the linear input.
            let tau = self.tau_s;
            let r = (ub - ua) / h;
            self.window_v_s += ua * h
                + r * (0.5 * h * h - tau * h)
                + (self.y - ua + r * tau) * (tau * one_minus_a);
        }
        self.y = self.y * a + ua * one_minus_a + (ub - ua) * ramp;
    }

    fn emit(
        &mut self,
        index: u64,
        time_s: f64,
        last_tick: u64,
        rng: &mut dyn RngCore,
        out: &mut Vec<GyroSample>,
    ) {
        let xi = Vector3::from_fn(|_, _| StandardNormal.sample(rng));
        let sigma = Vector3::from(self.noise_std_v);
        let window = self.noise.map(|(_, t_prev)| time_s - t_prev);
        let n = match self.noise {
            Some((n_prev, t_prev)) if self.tau_s > 0.0 && !self.gyro.integrating => {
                let a = (-(time_s - t_prev) / self.tau_s).exp();
                n_prev * a + sigma.component_mul(&xi) * (1.0 - a * a).max(0.0).sqrt()
            }
            _ => sigma.component_mul(&xi),
        };
        self.noise = Some((n, time_s));
        let signal = match window {
            Some(h) if self.gyro.integrating && h > 0.0 => self.window_v_s / h,
            _ => self.y,
        };
        self.window_v_s = Vector3::zeros();
        let v = Vector3::from(self.gyro.bias_v) + signal + n;
        out.push(GyroSample {
            index,
            time_s,
            last_tick,
            vout_v: [v[0], v[1], v[2]],
        });
    }
}

/// Smallest sample index whose time is `≥ time_s` (0 if the clock starts
/// later).
fn first_index_at_or_after(gyro: &Gyro3, time_s: f64) -> u64 {
    let x = ((time_s - gyro.clock_offset_s) * gyro.effective_rate_hz()).ceil();
    let mut j = if x > 0.0 { x as u64 } else { 0 };
    // Guard the rounding of the product in both directions.
    while j > 0 && gyro.sample_time_s(j - 1) >= time_s {
        j -= 1;
    }
    while gyro.sample_time_s(j) < time_s {
        j += 1;
    }
    j
}
