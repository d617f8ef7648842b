//! A single-axis view of a six-axis stage: [`AxisDrive`] implements the
//! single-axis [`Plant`] for the x-rotation (rx) axis of any
//! [`MultiAxisPlant`], so the one-axis run loop can drive the full stage.
//!
//! # Input scaling
//! The scalar input `u` \[V\] is applied to the four legs through the rx
//! voltage pattern `p` ([`rx_pattern`]): leg `k` gets `p_k · u` with
//! `p_k = sign(B_rx,k) = ±1` (the sign of the leg's rx torque per volt in
//! the actuation matrix). So `u` is the per-leg drive amplitude, and the
//! static rx gain per volt of `u` is `g = Σ_k (K⁻¹B)_rx,k p_k` \[rad/V\]
//! ([`axis_static_gain`]). For the symmetric stage `p` excites rx only (the
//! other axes' responses cancel by symmetry, see the module docs of
//! [`super`]); an asymmetric stage leaks into the other axes.
//!
//! # Input disturbances
//! Like [`crate::ModalPlant`], the drive adds to the input held over tick
//! `n`: the periodic disturbance `d(n T_t)` and, when `random_psd_v2_s = q`
//! is non-zero, a white sample of variance `q / T_t` (the ZOH of continuous
//! white noise of PSD `q`); one standard normal is drawn per tick whatever
//! `q` is. Hysteresis (paper eq. 2) is applied by the caller once per
//! control update through [`AxisDrive::apply_hysteresis`].

use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};

use super::MultiAxisPlant;
use super::linear::Linearisation;
use crate::disturbance::{Hysteresis, PeriodicDisturbance};
use crate::plant::Plant;
use crate::{MechanicsError, Result, require_non_negative, require_positive};

/// Index of the rx axis in the platform DOF `[x, y, z, θx, θy, θz]`.
pub const RX: usize = 3;

/// The rx voltage pattern `p_k = sign(B_rx,k)` (module docs).
///
/// # Errors
/// [`MechanicsError::InvalidParameter`] if a leg has no rx torque (a zero
/// or non-finite entry of the actuation matrix).
pub fn rx_pattern(lin: &Linearisation) -> Result<[f64; 4]> {
    let mut p = [0.0; 4];
    for (k, pk) in p.iter_mut().enumerate() {
        let b = lin.actuation[(RX, k)];
        if !(b.is_finite() && b != 0.0) {
            return Err(MechanicsError::InvalidParameter {
                name: "actuation[rx]",
                value: b,
                requirement: "finite and non-zero for every leg",
            });
        }
        *pk = b.signum();
    }
    Ok(p)
}

/// Static displacement of each axis per volt of `u` along `pattern`,
/// `K⁻¹ B p` \[m/V, rad/V\]; its rx entry is the axis's static gain.
///
/// # Errors
/// [`MechanicsError::Singular`] if `K` is singular.
pub fn axis_static_gain(lin: &Linearisation, pattern: &[f64; 4]) -> Result<[f64; 6]> {
    let g = lin.static_gain()?;
    let mut out = [0.0; 6];
    for (i, o) in out.iter_mut().enumerate() {
        *o = (0..4).map(|k| g[(i, k)] * pattern[k]).sum();
    }
    Ok(out)
}

/// Configuration of an [`AxisDrive`].
#[derive(Debug, Clone, PartialEq)]
pub struct AxisDriveConfig {
    /// Per-leg voltage per volt of input (module docs; usually
    /// [`rx_pattern`]).
    pub pattern: [f64; 4],
    /// Fast-clock tick of the wrapped plant \[s\] (finite, `> 0`).
    pub tick_s: f64,
    /// PSD q \[V²·s\] of the continuous white input disturbance (`>= 0`).
    pub random_psd_v2_s: f64,
    /// Hysteresis offset δu \[V\] (paper eq. 2, `>= 0`).
    pub hysteresis_v: f64,
    /// Periodic input disturbance, evaluated at each tick's start.
    pub periodic: PeriodicDisturbance,
}

/// The rx axis of a six-axis plant as a single-axis [`Plant`] (module docs).
#[derive(Debug, Clone)]
pub struct AxisDrive<P: MultiAxisPlant> {
    plant: P,
    config: AxisDriveConfig,
    hysteresis: Hysteresis,
    noise_std_v: f64,
}

impl<P: MultiAxisPlant> AxisDrive<P> {
    /// Wraps `plant` (in whatever state it is).
    ///
    /// # Errors
    /// [`MechanicsError::InvalidParameter`] for an invalid tick, PSD,
    /// hysteresis offset, pattern or periodic disturbance.
    pub fn new(plant: P, config: AxisDriveConfig) -> Result<Self> {
        require_positive("tick_s", config.tick_s)?;
        require_non_negative("random_psd_v2_s", config.random_psd_v2_s)?;
        config.periodic.validate()?;
        for p in config.pattern {
            if !p.is_finite() {
                return Err(MechanicsError::InvalidParameter {
                    name: "pattern",
                    value: p,
                    requirement: "finite",
                });
            }
        }
        let hysteresis = Hysteresis::new(config.hysteresis_v)?;
        let noise_std_v = (config.random_psd_v2_s / config.tick_s).sqrt();
        Ok(Self {
            plant,
            config,
            hysteresis,
            noise_std_v,
        })
    }

    /// Applies the actuator hysteresis to a nominal input \[V\]; call once
    /// per control update.
    pub fn apply_hysteresis(&mut self, u_nom_v: f64) -> f64 {
        self.hysteresis.apply(u_nom_v)
    }

    /// [`Plant::advance_tick`] with a concretely typed generator.
    #[inline]
    pub fn advance_tick_with<R: rand::Rng + ?Sized>(&mut self, input_v: f64, rng: &mut R) {
        let t_s = self.plant.tick() as f64 * self.config.tick_s;
        let n: f64 = StandardNormal.sample(rng);
        let u = input_v + self.config.periodic.value_v(t_s) + self.noise_std_v * n;
        let p = &self.config.pattern;
        self.plant
            .advance_tick(&[p[0] * u, p[1] * u, p[2] * u, p[3] * u]);
    }

    /// Platform pose, all six axes \[m, rad\].
    pub fn pose(&self) -> [f64; 6] {
        self.plant.pose()
    }

    /// Platform velocity, all six axes \[m/s, rad/s\].
    pub fn velocity(&self) -> [f64; 6] {
        self.plant.velocity()
    }

    /// The wrapped plant.
    pub fn plant(&self) -> &P {
        &self.plant
    }

    /// The configuration.
    pub fn config(&self) -> &AxisDriveConfig {
        &self.config
    }
}

impl<P: MultiAxisPlant> Plant for AxisDrive<P> {
    fn advance_tick(&mut self, input_v: f64, rng: &mut dyn RngCore) {
        self.advance_tick_with(input_v, rng);
    }

    fn angle_rad(&self) -> f64 {
        self.plant.pose()[RX]
    }

    fn rate_rad_s(&self) -> f64 {
        self.plant.velocity()[RX]
    }

    fn tick(&self) -> u64 {
        self.plant.tick()
    }
}
