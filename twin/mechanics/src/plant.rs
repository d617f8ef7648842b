//! The true plant, advanced one fast-clock tick at a time.
//!
//! Time is an integer tick of the fast clock `T_t = T_s / N`. The input is
//! held over each tick (zero-order hold). Time in seconds is always derived
//! from the tick counter as `tick as f64 * tick_s`, never accumulated.

use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use crate::disturbance::{Hysteresis, PeriodicDisturbance};
use crate::modal::{Mat2, ModalAxis, mat_vec};
use crate::{Result, require_finite, require_non_negative, require_positive};

/// A true (simulated) plant stepped on the fast clock.
pub trait Plant {
    /// Advance the true state by one fast-clock tick with the input held (ZOH).
    ///
    /// `input_v` \[V\] is the actuator input for this tick (any hysteresis
    /// already applied by the caller at the control update).
    fn advance_tick(&mut self, input_v: f64, rng: &mut dyn RngCore);
    /// True angle θ \[rad\] at the current tick.
    fn angle_rad(&self) -> f64;
    /// True angular rate θ̇ \[rad/s\] at the current tick.
    fn rate_rad_s(&self) -> f64;
    /// Number of ticks advanced so far (current fast-clock tick index).
    fn tick(&self) -> u64;
}

/// Configuration of a [`ModalPlant`].
#[derive(Debug, Clone, PartialEq)]
pub struct ModalPlantConfig {
    /// The modal axis (natural frequency, damping, static gain).
    pub axis: ModalAxis,
    /// Fast-clock tick `T_t = T_s / N` \[s\] (finite, `> 0`).
    pub tick_s: f64,
    /// Power spectral density q \[V²·s\] of the continuous white input
    /// disturbance `w` entering with the input (finite, `>= 0`; 0 = none).
    pub random_psd_v2_s: f64,
    /// Hysteresis offset δu \[V\] of paper eq. 2 (finite, `>= 0`); applied
    /// through [`ModalPlant::apply_hysteresis`] once per control update.
    pub hysteresis_v: f64,
    /// Periodic input disturbance `d(t)` \[V\], evaluated at each tick's
    /// start time and held over the tick.
    pub periodic: PeriodicDisturbance,
    /// Initial angle θ(0) \[rad\] (finite).
    pub initial_angle_rad: f64,
    /// Initial rate θ̇(0) \[rad/s\] (finite).
    pub initial_rate_rad_s: f64,
}

/// Modal plant: exact ZOH discretisation of a [`ModalAxis`] over one tick
/// plus sampled process noise:
///
/// ```text
/// x(n+1) = Φ(T_t) x(n) + Γ(T_t) (u(n) + d(n T_t)) + L ν(n),   ν ~ N(0, I₂)
/// ```
///
/// where `L Lᵀ = Q_d(T_t)` (see [`ModalAxis::process_noise_cov`]).
#[derive(Debug, Clone)]
pub struct ModalPlant {
    config: ModalPlantConfig,
    phi: Mat2,
    gamma: [f64; 2],
    noise_chol: Mat2,
    hysteresis: Hysteresis,
    tones: ToneBank,
    state: [f64; 2],
    tick: u64,
}

/// Lower Cholesky-like factor `L` with `L Lᵀ = Q` of a symmetric PSD 2×2
/// matrix, tolerating singular `Q` (e.g. all zeros): a non-positive pivot
/// yields a zero column instead of a division by zero, and the Schur
/// complement is clamped at 0 against rounding.
pub(crate) fn psd_cholesky_2x2(q: &Mat2) -> Mat2 {
    let a = q[0][0];
    let b = 0.5 * (q[0][1] + q[1][0]);
    let c = q[1][1];
    if a > 0.0 {
        let l11 = a.sqrt();
        let l21 = b / l11;
        let l22 = (c - l21 * l21).max(0.0).sqrt();
        [[l11, 0.0], [l21, l22]]
    } else {
        [[0.0, 0.0], [0.0, c.max(0.0).sqrt()]]
    }
}

impl ModalPlant {
    /// Builds the plant, precomputing `Φ(T_t)`, `Γ(T_t)` and the lower
    /// Cholesky factor of `Q_d(T_t)`.
    ///
    /// # Errors
    /// [`crate::MechanicsError`] if the axis, the tick, the PSD, the
    /// hysteresis offset, the periodic disturbance or the initial state are
    /// invalid.
    pub fn new(config: ModalPlantConfig) -> Result<Self> {
        config.axis.validate()?;
        require_positive("tick_s", config.tick_s)?;
        require_non_negative("random_psd_v2_s", config.random_psd_v2_s)?;
        config.periodic.validate()?;
        require_finite("initial_angle_rad", config.initial_angle_rad)?;
        require_finite("initial_rate_rad_s", config.initial_rate_rad_s)?;
        let hysteresis = Hysteresis::new(config.hysteresis_v)?;
        let (phi, gamma) = config.axis.transition(config.tick_s);
        let q = config
            .axis
            .process_noise_cov(config.tick_s, config.random_psd_v2_s);
        let noise_chol = psd_cholesky_2x2(&q);
        let state = [config.initial_angle_rad, config.initial_rate_rad_s];
        let tones = ToneBank::new(&config.periodic, config.tick_s);
        Ok(Self {
            tones,
            config,
            phi,
            gamma,
            noise_chol,
            hysteresis,
            state,
            tick: 0,
        })
    }

    /// The configuration this plant was built from.
    pub fn config(&self) -> &ModalPlantConfig {
        &self.config
    }

    /// Applies the plant's actuator hysteresis (paper eq. 2) to a nominal
    /// input `u_nom_v` \[V\] and returns the actual input \[V\]. Call once per
    /// *control update* (not per tick) and pass the result to
    /// [`Plant::advance_tick`] for each tick of that update.
    pub fn apply_hysteresis(&mut self, u_nom_v: f64) -> f64 {
        self.hysteresis.apply(u_nom_v)
    }

    /// The hysteresis model (current sign etc.).
    pub fn hysteresis(&self) -> &Hysteresis {
        &self.hysteresis
    }

    /// True state `[θ rad, θ̇ rad/s]`.
    pub fn state(&self) -> [f64; 2] {
        self.state
    }

    /// Current time `tick · T_t` \[s\].
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.config.tick_s
    }

    /// Per-tick `(Φ(T_t), Γ(T_t))`.
    pub fn transition_per_tick(&self) -> (Mat2, [f64; 2]) {
        (self.phi, self.gamma)
    }

    /// Lower factor `L` with `L Lᵀ = Q_d(T_t)` used for the process noise.
    pub fn noise_cholesky(&self) -> Mat2 {
        self.noise_chol
    }

    /// Periodic disturbance \[V\] applied during tick `tick` (evaluated at
    /// the tick's start time `tick · T_t`).
    pub fn disturbance_v(&self, tick: u64) -> f64 {
        self.config
            .periodic
            .value_v(tick as f64 * self.config.tick_s)
    }

    /// Returns to the initial state at tick 0 and resets the hysteresis.
    pub fn reset(&mut self) {
        self.state = [
            self.config.initial_angle_rad,
            self.config.initial_rate_rad_s,
        ];
        self.tick = 0;
        self.hysteresis.reset();
    }
}

/// Ticks between exact re-anchorings of the tone phasors: the recurrence's
/// rounding error grows like `RESYNC_TICKS · ε`, about 1e-14 relative here.
const RESYNC_TICKS: u64 = 64;

/// The periodic disturbance evaluated tick by tick without a `sin` per tone
/// per tick: each tone's phasor `e^{jθ}` is rotated by `e^{jωT_t}` and
/// re-anchored from the exact angle (derived from the integer tick) every
/// [`RESYNC_TICKS`] ticks or whenever the ticks are not consecutive.
#[derive(Debug, Clone)]
struct ToneBank {
    /// `(amplitude, ω T_t, φ, cos ωT_t, sin ωT_t)` per tone.
    tones: Vec<(f64, f64, f64, f64, f64)>,
    /// Current phasors `(cos θ, sin θ)`.
    phasors: Vec<(f64, f64)>,
    /// The tick the phasors are valid for, if any.
    valid_for: Option<u64>,
}

impl ToneBank {
    fn new(periodic: &PeriodicDisturbance, tick_s: f64) -> Self {
        let tones: Vec<_> = periodic
            .tones
            .iter()
            .map(|t| {
                let step = std::f64::consts::TAU * t.freq_hz * tick_s;
                (t.amplitude_v, step, t.phase_rad, step.cos(), step.sin())
            })
            .collect();
        let phasors = vec![(1.0, 0.0); tones.len()];
        Self {
            tones,
            phasors,
            valid_for: None,
        }
    }

    /// `d(tick · T_t)` [V]; advances the phasors to `tick + 1`.
    #[inline]
    fn value_v(&mut self, tick: u64) -> f64 {
        if self.valid_for != Some(tick) || tick.is_multiple_of(RESYNC_TICKS) {
            for (z, t) in self.phasors.iter_mut().zip(&self.tones) {
                // θ = 2π f · (tick · T_t) + φ, from the integer tick.
                let theta = t.1 * tick as f64 + t.2;
                *z = (theta.cos(), theta.sin());
            }
        }
        let mut d = 0.0;
        for (z, t) in self.phasors.iter_mut().zip(&self.tones) {
            d += t.0 * z.1;
            *z = (z.0 * t.3 - z.1 * t.4, z.1 * t.3 + z.0 * t.4);
        }
        self.valid_for = Some(tick + 1);
        d
    }
}

impl ModalPlant {
    /// [`Plant::advance_tick`] with a concretely typed generator (no dynamic
    /// dispatch per normal draw; the same stream of draws).
    #[inline]
    pub fn advance_tick_with<R: rand::Rng + ?Sized>(&mut self, input_v: f64, rng: &mut R) {
        let u = input_v + self.tones.value_v(self.tick);
        // Always draw both normals, in this order, regardless of the PSD.
        let n0: f64 = StandardNormal.sample(rng);
        let n1: f64 = StandardNormal.sample(rng);
        let free = mat_vec(&self.phi, &self.state);
        let noise = mat_vec(&self.noise_chol, &[n0, n1]);
        self.state = [
            free[0] + self.gamma[0] * u + noise[0],
            free[1] + self.gamma[1] * u + noise[1],
        ];
        self.tick += 1;
    }
}

impl Plant for ModalPlant {
    fn advance_tick(&mut self, input_v: f64, rng: &mut dyn RngCore) {
        self.advance_tick_with(input_v, rng);
    }

    fn angle_rad(&self) -> f64 {
        self.state[0]
    }

    fn rate_rad_s(&self) -> f64 {
        self.state[1]
    }

    fn tick(&self) -> u64 {
        self.tick
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::Tone;
    use crate::modal::{mat_mul, transpose};
    use crate::test_rng::SplitMix64;

    fn axis() -> ModalAxis {
        ModalAxis {
            natural_freq_hz: 120.0,
            damping_ratio: 0.05,
            gain_rad_per_v: 2.0e-3,
        }
    }

    fn config() -> ModalPlantConfig {
        ModalPlantConfig {
            axis: axis(),
            tick_s: 1.0e-4,
            random_psd_v2_s: 0.0,
            hysteresis_v: 0.0,
            periodic: PeriodicDisturbance::none(),
            initial_angle_rad: 0.0,
            initial_rate_rad_s: 0.0,
        }
    }

    #[test]
    fn rejects_invalid_config() {
        let bad = [
            ModalPlantConfig {
                tick_s: 0.0,
                ..config()
            },
            ModalPlantConfig {
                tick_s: f64::NAN,
                ..config()
            },
            ModalPlantConfig {
                random_psd_v2_s: -1.0,
                ..config()
            },
            ModalPlantConfig {
                hysteresis_v: -1.0,
                ..config()
            },
            ModalPlantConfig {
                initial_angle_rad: f64::INFINITY,
                ..config()
            },
            ModalPlantConfig {
                initial_rate_rad_s: f64::NAN,
                ..config()
            },
            ModalPlantConfig {
                axis: ModalAxis {
                    damping_ratio: 1.5,
                    ..axis()
                },
                ..config()
            },
            ModalPlantConfig {
                periodic: PeriodicDisturbance {
                    tones: vec![Tone {
                        freq_hz: -1.0,
                        amplitude_v: 1.0,
                        phase_rad: 0.0,
                    }],
                },
                ..config()
            },
        ];
        for c in bad {
            assert!(ModalPlant::new(c.clone()).is_err(), "{c:?}");
        }
        assert!(ModalPlant::new(config()).is_ok());
    }

    #[test]
    fn settles_to_static_gain() {
        let mut plant = ModalPlant::new(config()).expect("valid");
        let mut rng = SplitMix64::new(1);
        let u_v = 2.5;
        // 1 s ≫ 1/(ζω) ≈ 27 ms.
        for _ in 0..10_000 {
            plant.advance_tick(u_v, &mut rng);
        }
        let g = axis().gain_rad_per_v;
        assert!((plant.angle_rad() - g * u_v).abs() < 1e-12 * g * u_v);
        assert!(plant.rate_rad_s().abs() < 1e-9 * g * u_v * axis().natural_freq_rad_s());
        assert_eq!(plant.tick(), 10_000);
        assert!((plant.time_s() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn ticks_compose_to_closed_form_transition() {
        let cfg = ModalPlantConfig {
            initial_angle_rad: 1.0e-3,
            initial_rate_rad_s: -0.4,
            ..config()
        };
        let mut plant = ModalPlant::new(cfg.clone()).expect("valid");
        let mut rng = SplitMix64::new(2);
        let n = 137;
        let u_v = -1.3;
        for _ in 0..n {
            plant.advance_tick(u_v, &mut rng);
        }
        let (phi, gamma) = cfg.axis.transition(n as f64 * cfg.tick_s);
        let x0 = [cfg.initial_angle_rad, cfg.initial_rate_rad_s];
        let free = mat_vec(&phi, &x0);
        let expected = [free[0] + gamma[0] * u_v, free[1] + gamma[1] * u_v];
        let w = cfg.axis.natural_freq_rad_s();
        let scale = x0[0]
            .abs()
            .max(x0[1].abs() / w)
            .max(gamma[0].abs() * u_v.abs());
        assert!((plant.angle_rad() - expected[0]).abs() <= 1e-12 * scale);
        assert!((plant.rate_rad_s() - expected[1]).abs() / w <= 1e-12 * scale);
    }

    #[test]
    fn periodic_disturbance_held_from_tick_start() {
        let periodic = PeriodicDisturbance::new(vec![Tone {
            freq_hz: 37.0,
            amplitude_v: 0.8,
            phase_rad: 0.3,
        }])
        .expect("valid");
        let cfg = ModalPlantConfig {
            periodic: periodic.clone(),
            ..config()
        };
        let mut plant = ModalPlant::new(cfg.clone()).expect("valid");
        let mut rng = SplitMix64::new(3);
        let (phi, gamma) = cfg.axis.transition(cfg.tick_s);
        let mut x = [0.0, 0.0];
        for k in 0..500_u64 {
            let u = 0.1 + periodic.value_v(k as f64 * cfg.tick_s);
            let f = mat_vec(&phi, &x);
            x = [f[0] + gamma[0] * u, f[1] + gamma[1] * u];
            plant.advance_tick(0.1, &mut rng);
        }
        // The plant evaluates the tones by a phasor recurrence re-anchored
        // every 64 ticks: agreement to ~1e-13 of the response scale, not bits.
        let scale = x[0].abs().max(1e-300);
        assert!(
            (plant.state()[0] - x[0]).abs() <= 1e-12 * scale,
            "angle {} vs {}: the tone recurrence should match sin() to 1e-12",
            plant.state()[0],
            x[0]
        );
        let vscale = x[1].abs().max(1e-300);
        assert!((plant.state()[1] - x[1]).abs() <= 1e-12 * vscale);
    }

    #[test]
    fn random_stream_independent_of_psd() {
        let mut rng_a = SplitMix64::new(11);
        let mut rng_b = SplitMix64::new(11);
        let mut a = ModalPlant::new(config()).expect("valid");
        let mut b = ModalPlant::new(ModalPlantConfig {
            random_psd_v2_s: 1.0,
            ..config()
        })
        .expect("valid");
        for _ in 0..25 {
            a.advance_tick(0.0, &mut rng_a);
            b.advance_tick(0.0, &mut rng_b);
        }
        assert_eq!(rng_a.next_u64(), rng_b.next_u64());
        assert_eq!(a.state(), [0.0, 0.0]);
        assert_ne!(b.state(), [0.0, 0.0]);
    }

    #[test]
    fn hysteresis_exposed_per_control_update() {
        let mut plant = ModalPlant::new(ModalPlantConfig {
            hysteresis_v: 0.2,
            ..config()
        })
        .expect("valid");
        assert_eq!(plant.apply_hysteresis(1.0), 1.0);
        assert_eq!(plant.apply_hysteresis(2.0), 2.2);
        assert_eq!(plant.hysteresis().sign(), 1.0);
        plant.reset();
        assert_eq!(plant.hysteresis().sign(), 0.0);
        assert_eq!(plant.tick(), 0);
    }

    #[test]
    fn cholesky_handles_singular_covariance() {
        assert_eq!(psd_cholesky_2x2(&[[0.0; 2]; 2]), [[0.0; 2]; 2]);
        assert_eq!(
            psd_cholesky_2x2(&[[0.0, 0.0], [0.0, 4.0]]),
            [[0.0, 0.0], [0.0, 2.0]]
        );
        // Rank-one: [1 2; 2 4] = v vᵀ with v = [1, 2].
        let l = psd_cholesky_2x2(&[[1.0, 2.0], [2.0, 4.0]]);
        assert_eq!(l, [[1.0, 0.0], [2.0, 0.0]]);
        let q = axis().process_noise_cov(1.0e-4, 0.3);
        let l = psd_cholesky_2x2(&q);
        let llt = mat_mul(&l, &transpose(&l));
        for i in 0..2 {
            for j in 0..2 {
                assert!((llt[i][j] - q[i][j]).abs() <= 1e-12 * q[i][i].max(q[j][j]));
            }
        }
    }

    #[test]
    fn monte_carlo_covariance_matches_qd() {
        let cfg = ModalPlantConfig {
            random_psd_v2_s: 1.0e-2,
            initial_angle_rad: 1.0e-3,
            initial_rate_rad_s: 0.2,
            ..config()
        };
        let n_ticks = 60_u64;
        let samples = 2000_usize;
        let mut rng = SplitMix64::new(0xC0FFEE);
        let mut xs = Vec::with_capacity(samples);
        let mut plant = ModalPlant::new(cfg.clone()).expect("valid");
        for _ in 0..samples {
            plant.reset();
            for _ in 0..n_ticks {
                plant.advance_tick(0.0, &mut rng);
            }
            xs.push(plant.state());
        }
        let tau_s = n_ticks as f64 * cfg.tick_s;
        let qd = cfg.axis.process_noise_cov(tau_s, cfg.random_psd_v2_s);
        let mean_expected = mat_vec(
            &cfg.axis.phi(tau_s),
            &[cfg.initial_angle_rad, cfg.initial_rate_rad_s],
        );
        let m = samples as f64;
        let mean = [
            xs.iter().map(|x| x[0]).sum::<f64>() / m,
            xs.iter().map(|x| x[1]).sum::<f64>() / m,
        ];
        let mut cov = [[0.0; 2]; 2];
        for x in &xs {
            let d = [x[0] - mean[0], x[1] - mean[1]];
            for i in 0..2 {
                for j in 0..2 {
                    cov[i][j] += d[i] * d[j] / (m - 1.0);
                }
            }
        }
        // Mean: standard error sqrt(Q_ii / M); allow 5 standard errors.
        for i in 0..2 {
            let se = (qd[i][i] / m).sqrt();
            assert!(
                (mean[i] - mean_expected[i]).abs() < 5.0 * se,
                "mean[{i}] = {} vs {} (5 s.e. = {})",
                mean[i],
                mean_expected[i],
                5.0 * se
            );
        }
        // Gaussian sample covariance: Var(S_ij) ≈ (Q_ii Q_jj + Q_ij²) / (M − 1).
        // Allow 5 standard errors (≈ 16 % relative on the diagonal for M = 2000),
        // so a false failure has probability ~1e-6 per entry.
        for i in 0..2 {
            for j in 0..2 {
                let se = ((qd[i][i] * qd[j][j] + qd[i][j] * qd[i][j]) / (m - 1.0)).sqrt();
                assert!(
                    (cov[i][j] - qd[i][j]).abs() < 5.0 * se,
                    "cov[{i}][{j}] = {:e} vs Q_d = {:e}: beyond 5 standard errors ({:e}) \
                     of a {samples}-sample Gaussian covariance estimate",
                    cov[i][j],
                    qd[i][j],
                    5.0 * se
                );
            }
        }
    }
}
